"""Construction throughput of ``interpolate`` vs a memory copy of its own bytes (first cut).

    python benchmarks/bench_construction.py [--dtype float64|float32]

One motion of 2N+1 poses (N pairs, default estimates), jit-compiled; the baseline is a
jitted copy of an array as large as the inputs plus the outputs, timed in the same run.
Prints medians of 7 runs and the ratio; compile time apart. Figures are never asserted.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np


def _median_time(fn, *args, repeat=7):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dtype", default="float64", choices=["float64", "float32"])
    args = parser.parse_args()
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jaxmotion as jm

    dtype = jnp.dtype(args.dtype)
    build = jax.jit(jm.interpolate)
    copy = jax.jit(lambda x: x * 1)
    print(f"device: {jax.devices()[0].device_kind}, dtype {dtype}")
    print(f"{'pairs N':>9} {'compile s':>10} {'build ms':>10} {'copy ms':>9} {'ratio':>7} {'Mpairs/s':>9}")
    rng = np.random.default_rng(0)
    for n in (10**3, 10**4, 10**5, 10**6):
        poses = 2 * n + 1
        s = np.linspace(0, 0.05 * poses, poses)
        pos = jnp.asarray(np.stack([np.sin(s), np.cos(s), s], -1), dtype)
        half = np.stack([0.3 * s, 0.2 * np.sin(s), 0.1 * s], -1)
        q = np.concatenate([np.cos(np.linalg.norm(half, axis=-1, keepdims=True)), np.sin(half)], -1)
        quat = jnp.asarray(q + 1e-9 * rng.normal(size=q.shape), dtype)
        t0 = time.perf_counter()
        build.lower(pos, quat).compile()
        compile_s = time.perf_counter() - t0
        out = build(pos, quat)
        nbytes = pos.nbytes + quat.nbytes + sum(x.nbytes for x in jax.tree_util.tree_leaves(out))
        buf = jnp.zeros(nbytes // dtype.itemsize, dtype)
        t_build = _median_time(build, pos, quat)
        t_copy = _median_time(copy, buf)
        print(f"{n:>9} {compile_s:>10.2f} {1e3 * t_build:>10.2f} {1e3 * t_copy:>9.2f} {t_build / t_copy:>7.1f} "
              f"{n / t_build / 1e6:>9.2f}")


if __name__ == "__main__":
    main()
