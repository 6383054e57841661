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
    # inputs do not (docs/guides/speed.md, "Sharding over devices"), so the one-device reference runs the stages too
    import os
    build = jax.jit(jm.interpolate)
    os.environ["JAXMOTION_NATIVE"] = "0"
    eager_single = jm.interpolate(pos, quat)
    del os.environ["JAXMOTION_NATIVE"]
    runs = ((build(pos_s, quat_s), build(pos, quat)), (jm.interpolate(pos_s, quat_s), eager_single))
    for sharded, single in runs:
        for name in ("quat_control", "numerator_control", "origins", "rho1", "sigma0", "sigma2", "lam1", "status"):
            a, b = getattr(sharded, name), getattr(single, name)
            assert a.sharding.is_equivalent_to(shard, a.ndim), (name, a.sharding)
            # measured equal to the bit: each motion runs the same elementwise program
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)
    kernel = jm.interpolate(pos, quat)  # the compiled kernel: the same motion, to rounding
    np.testing.assert_array_equal(np.asarray(kernel.status), np.asarray(sharded.status))
    for name in ("quat_control", "numerator_control", "origins", "rho1", "sigma0", "sigma2", "lam1"):
        # measured: rtol 5.3e-11 needed with this atol (quat_control; the others 6e-13-3.9e-11),
        # the construction's rounding amplified (C++ against XLA)
        np.testing.assert_allclose(np.asarray(getattr(kernel, name)), np.asarray(getattr(sharded, name)),
                                   rtol=5e-10, atol=1e-12, err_msg=name)

    t = jnp.linspace(0.0, 20.0, 64)
    ev = jax.jit(lambda m: (m.position(t), m.quaternion(t)))(sharded)
    ref = (single.position(t), single.quaternion(t))  # one device, eagerly: the evaluation kernel
    for a, b in zip(ev, ref):  # the JAX programs against the kernel: measured 8.9e-16 (|position| <= 11)
        assert a.sharding.is_equivalent_to(shard, a.ndim), a.sharding
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=5e-15)
    # with several devices a traced operand may be sharded: the jitted JAX programs run
    # (XLA partitions them), not the kernel, whose custom call would gather its operands
    assert "jaxmotion_evaluate" not in jax.jit(lambda m: m.position(t)).lower(sharded).as_text()
    # eagerly: a sharded motion runs the JAX program (its output keeps the sharding); a
    # motion on one of the four devices the kernel
    from jaxmotion import _native
    calls, original = [], _native.evaluate
    _native.evaluate = lambda *a: calls.append(a[4]) or original(*a)
    eager = sharded.position(t)
    assert calls == [] and eager.sharding.is_equivalent_to(shard, eager.ndim), (calls, eager.sharding)
    np.testing.assert_allclose(np.asarray(eager), np.asarray(ref[0]), rtol=0, atol=5e-15)  # measured 8.9e-16
    # (its values are ref's, checked above against the jitted and the eager JAX programs)
    single.position(t)
    assert calls == (["position"] if _native.available() else []), calls
    _native.evaluate = original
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


WORKER = textwrap.dedent(
    """
    import os, sys, warnings
    pid, port = int(sys.argv[1]), sys.argv[2]
    import jax
    jax.config.update("jax_enable_x64", True)
    jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=2, process_id=pid)
    import numpy as np
    import jax.numpy as jnp
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
    import jaxmotion as jm
    from helpers import SmoothMotion

    assert (jax.process_count(), jax.device_count(), jax.local_device_count()) == (2, 4, 2)
    rng = np.random.default_rng(0)
    data = [SmoothMotion(rng).samples(0.2, 21) for _ in range(8)]
    pos = np.stack([d[0] for d in data]); quat = np.stack([d[1] for d in data])
    times = 100.0 + np.cumsum(rng.uniform(0.05, 0.3, size=(8, 21)), axis=-1)
    mine = slice(4 * pid, 4 * pid + 4)  # each process loads its own motions, as on several hosts
    shard = NamedSharding(Mesh(np.array(jax.devices()), ("motions",)), P("motions"))
    glob = lambda x: jax.make_array_from_process_local_data(shard, x[mine], x.shape)

    def rows(a, b, name, **tol):  # the global array a's shards here against b of this process's rows
        assert a.sharding.is_equivalent_to(shard, a.ndim), (name, a.sharding)
        for s in a.addressable_shards:
            k = s.index[0]
            want = np.asarray(b)[k.start - 4 * pid: k.stop - 4 * pid]
            np.testing.assert_allclose(np.asarray(s.data), want, err_msg=name, **tol)

    # eagerly (the input checks read this process's shards; then the compiled stages) and jitted,
    # each against the same call on this process's rows on one device
    os.environ["JAXMOTION_NATIVE"] = "0"
    runs = [(jm.interpolate(glob(pos), glob(quat)), jm.interpolate(pos[mine], quat[mine])),
            (jax.jit(jm.interpolate)(glob(pos), glob(quat)), jax.jit(jm.interpolate)(pos[mine], quat[mine]))]
    del os.environ["JAXMOTION_NATIVE"]
    t = np.linspace(0.0, 20.0, 33)
    for motion, alone in runs:  # measured equal to the bit, but for retime's rounding (2.5e-16)
        for name in ("quat_control", "numerator_control", "origins", "rho1", "lam1", "status"):
            rows(getattr(motion, name), getattr(alone, name), name, rtol=0, atol=0)
        # positions: equal to the bit on one CPU, within 4.4e-16 (|positions| <= 6.4) on another
        # (the evaluation's vector code differs with the shard's shape: O + w / r may be one
        # multiply-add or two)
        ref = alone.position(t)
        rows(motion.position(t), ref, "position", rtol=0, atol=4e-16 * float(np.abs(np.asarray(ref)).max()))
        with warnings.catch_warnings(record=True) as caught:  # C0 knots, named by their global index
            warnings.simplefilter("always")
            timed, timed_alone = jm.retime(motion, glob(times)), jm.retime(alone, times[mine], warn=False)
        c0 = [f"({b + 4 * pid}, {k + 1})" for b, k in np.argwhere(~np.asarray(timed_alone.c1))]
        assert c0 and len(caught) == 1 and f"{len(c0)} knot(s)" in str(caught[0].message), caught
        assert all(k in str(caught[0].message) for k in c0[:10]), (c0, str(caught[0].message))
        tau = np.linspace(100.5, 101.5, 17)
        rows(timed.quaternion(tau), timed_alone.quaternion(tau), "retimed", rtol=0, atol=2e-15)

    # a bad value on process 1 only: the error there names its global index; process 0 goes on
    bad = pos.copy(); bad[6, 3, 1] = np.nan
    bad_times = times.copy(); bad_times[5, 9] = bad_times[5, 8]
    rep_pos, rep_quat = pos.copy(), quat.copy(); rep_pos[5, 8], rep_quat[5, 8] = pos[5, 7], -quat[5, 7]
    cases = ((lambda: jm.interpolate(glob(bad), glob(quat)), "positions: non-finite value nan at index (6, 3, 1)"),
             (lambda: jm.retime(runs[1][0], glob(bad_times), warn=False), "(index (5, 9))"),
             (lambda: jm.interpolate(glob(rep_pos), glob(rep_quat)), "pose 8 repeats pose 7 (index (5, 8)"))
    for call, match in cases:
        try:
            call()
            assert pid == 0, "no error on process 1"
        except ValueError as err:
            assert pid == 1 and match in str(err), (pid, str(err))
    # tune's ragged batches: lengths and repeats are checked on each process's shards, with
    # global indices (bad on both processes, so that neither goes on into a compiled call alone)
    lengths = np.array([11, 21, 21, 21, 21, 21, 21, 21])
    bad_lengths = lengths.copy(); bad_lengths[1], bad_lengths[6] = 8, 23
    rep_pos, rep_quat = pos.copy(), quat.copy()
    rep_pos[0, 12], rep_quat[0, 12] = pos[0, 11], quat[0, 11]  # padding: ignored
    rep_pos[2, 4], rep_quat[2, 4] = pos[2, 3], quat[2, 3]
    rep_pos[5, 8], rep_quat[5, 8] = pos[5, 7], -quat[5, 7]
    cases = ((glob(pos), glob(quat), glob(bad_lengths), ("lengths[1] = 8", "lengths[6] = 23")),
             (glob(rep_pos), glob(rep_quat), glob(lengths), ("pose 4 repeats pose 3 (index (2, 4)",
                                                               "pose 8 repeats pose 7 (index (5, 8)")))
    for p_, q_, k_, match in cases:
        try:
            jm.tune(p_, q_, lengths=k_)
            raise AssertionError("no error for bad ragged input")
        except ValueError as err:
            assert match[pid] in str(err), (pid, str(err))
    # quaternions split along their components: a clear error on both processes, not wrong norms
    split = NamedSharding(shard.mesh, P(None, None, "motions"))
    by_component = jax.make_array_from_process_local_data(split, quat[..., 2 * pid: 2 * pid + 2], quat.shape)
    try:
        jm.interpolate(glob(pos), by_component)
        raise AssertionError("no error for quaternions split along their components")
    except ValueError as err:
        assert "quaternions: its last axis split across processes" in str(err), str(err)
    # a motion file needs the whole motion: a clear error, then the gathered motion round-trips
    path = os.path.join(sys.argv[3], "motion.npz")
    try:
        jm.write_motion(path, runs[1][0])
        raise AssertionError("no error for a motion spread over processes")
    except ValueError as err:
        assert str(err).startswith("motion: its arrays span several processes"), str(err)
    from jax.experimental import multihost_utils
    whole = multihost_utils.process_allgather(runs[1][0], tiled=True)
    if pid == 0:
        jm.write_motion(path, whole)
        np.testing.assert_array_equal(np.asarray(jm.read_motion(path).motion.rho1), np.asarray(whole.rho1))
        np.testing.assert_array_equal(np.asarray(whole.rho1)[:4], np.asarray(runs[1][1].rho1))  # measured exact
    jax.distributed.shutdown()
    print("OK", pid)
    """
)


def test_two_processes_through_jax_distributed(tmp_path):
    """The multi-host path of docs/guides/speed.md ("Several processes"), as two processes on this host (2 forced CPU
    devices each, jax.distributed on a local port): each loads its own motions into global
    arrays sharded over 4 devices; interpolate (eager, with its input checks on the
    process's shards, and jitted), evaluation and retime keep the sharding and equal the
    same calls on the process's rows alone; a bad value is an error on the process that
    holds it, naming its global index; so are tune's bad lengths and repeats within them."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = str(s.getsockname()[1])
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    env["JAX_PLATFORMS"] = "cpu"
    tests = Path(__file__).resolve().parent
    env["PYTHONPATH"] = os.pathsep.join([str(tests), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, str(pid), port, str(tmp_path)], env=env,
                              stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for pid in (0, 1)]
    try:
        outs = [p.communicate(timeout=600) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for pid, (p, (out, err)) in enumerate(zip(procs, outs)):
        assert p.returncode == 0 and out.strip().endswith(f"OK {pid}"), (pid, out, err[-4000:])
