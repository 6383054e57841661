"""Batched calls on inputs sharded over a mesh of 4 forced host devices (in a subprocess,
since the device count is fixed when JAX starts)."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

SCRIPT = textwrap.dedent(
    """
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import jax.numpy as jnp
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
    import jaxmotion as jm
    from helpers import SmoothMotion

    assert len(jax.devices()) == 4, jax.devices()
    rng = np.random.default_rng(0)
    data = [SmoothMotion(rng).samples(0.2, 21) for _ in range(8)]
    pos = np.stack([d[0] for d in data]); quat = np.stack([d[1] for d in data])
    mesh = Mesh(np.array(jax.devices()), ("motions",))
    shard = NamedSharding(mesh, P("motions"))
    pos_s, quat_s = jax.device_put(pos, shard), jax.device_put(quat, shard)

    # under jit (one program) and eagerly (compiled stages), each against itself on one device;
    # eagerly on one device interpolate would use the compiled CPU kernel, which sharded
    # inputs do not (README, "Sharding"), so the one-device reference runs the stages too
    import os
    build = jax.jit(jm.interpolate)
    os.environ["JAXMOTION_NATIVE"] = "0"
    eager_single = jm.interpolate(pos, quat)
    del os.environ["JAXMOTION_NATIVE"]
    runs = ((build(pos_s, quat_s), build(pos, quat)), (jm.interpolate(pos_s, quat_s), eager_single))
    for sharded, single in runs:
        for name in ("quat_control", "numerator_control", "rho1", "sigma0", "sigma2", "lam1", "status"):
            a, b = getattr(sharded, name), getattr(single, name)
            assert a.sharding.is_equivalent_to(shard, a.ndim), (name, a.sharding)
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=1e-15, err_msg=name)
    kernel = jm.interpolate(pos, quat)  # the compiled kernel: the same motion, to rounding
    np.testing.assert_array_equal(np.asarray(kernel.status), np.asarray(sharded.status))
    for name in ("quat_control", "numerator_control", "rho1", "sigma0", "sigma2", "lam1"):
        np.testing.assert_allclose(np.asarray(getattr(kernel, name)), np.asarray(getattr(sharded, name)),
                                   rtol=1e-9, atol=1e-12, err_msg=name)

    t = jnp.linspace(0.0, 20.0, 64)
    ev = jax.jit(lambda m: (m.position(t), m.quaternion(t)))(sharded)
    ref = (single.position(t), single.quaternion(t))
    for a, b in zip(ev, ref):
        assert a.sharding.is_equivalent_to(shard, a.ndim), a.sharding
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=1e-15)
    print("OK", len(jax.devices()))
    """
)


def test_batched_calls_keep_the_sharding_and_match_one_device():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
    env["JAX_PLATFORMS"] = "cpu"
    tests = Path(__file__).resolve().parent
    env["PYTHONPATH"] = os.pathsep.join([str(tests), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert proc.stdout.strip().endswith("OK 4"), proc.stdout
