"""Our construction on every core against the same pinned to one core, and scipy's
``RotationSpline``, in turns: what the per-key ratio owes to the second core.

    python benchmarks/cores.py                              # 10^5 pairs, 20 turns
    python benchmarks/cores.py --pairs 10000 --turns 5 --json cores.json

Two worker processes build the same motion of 2N+1 poses (``bench_speed.poses``, default
estimates, float64, ``throw=False``): one on every CPU of this machine, one pinned to one
CPU before JAX starts (so XLA's thread pool has one thread). Each turn times 10 calls in
each worker (the median), then one ``RotationSpline`` construction on the same 2N+1 key
rotations. The turns are short (a fraction of a second), so a slow spell of the machine
hits both workers of a turn. Prints each turn and the min / median / max over turns, and
``2nd core``, the one-core time over the all-core time (2.0 where two cores give twice one;
1.0 where the second gives nothing). Nothing here is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def worker(pairs: int, pin: bool) -> None:
    """Answer each line on stdin: ``build`` times 10 calls after one more (median, ms),
    ``scipy`` one RotationSpline construction (ms)."""
    if pin:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from bench_speed import median_time, poses  # beside this script, which runs as one
    from scipy.spatial.transform import Rotation, RotationSpline

    import jaxmotion as jm

    pos_np, quat_np = poses(pairs, np.float64)
    pos, quat = jnp.asarray(pos_np), jnp.asarray(quat_np)
    knots = np.arange(2 * pairs + 1, dtype=np.float64)
    rot = Rotation.from_quat(np.roll(quat_np, -1, axis=-1))  # scipy is scalar last

    def build():
        return jax.block_until_ready(jm.interpolate(pos, quat, throw=False))

    build(), build(), RotationSpline(knots, rot)  # compiled, and scipy's first-call costs paid
    print("ready", len(os.sched_getaffinity(0)), flush=True)
    for line in sys.stdin:
        if line.strip() == "scipy":
            t0 = time.perf_counter()
            RotationSpline(knots, rot)
            print(1e3 * (time.perf_counter() - t0), flush=True)
            continue
        print(1e3 * median_time(build, repeat=10), flush=True)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=10**5)
    parser.add_argument("--turns", type=int, default=20)
    parser.add_argument("--json", default=None, help="write the turns and the summary here")
    parser.add_argument("--worker", choices=["all", "one"], help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return worker(args.pairs, pin=args.worker == "one")

    if not hasattr(os, "sched_setaffinity"):
        sys.exit("cores.py pins its one-core worker with os.sched_setaffinity, which this platform lacks (Linux only)")
    cpus = len(os.sched_getaffinity(0))
    print(f"{args.pairs} pairs, float64; {cpus} CPUs; {args.turns} turns of 10 calls a worker")
    names = ("all", "one")
    procs = {name: subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", name,
                                     "--pairs", str(args.pairs)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                    text=True) for name in names}

    def ask(name: str, what: str) -> float:
        procs[name].stdin.write(what + "\n")
        procs[name].stdin.flush()
        return float(procs[name].stdout.readline())

    try:
        worker_cpus = {}
        for name, proc in procs.items():
            word, _, count = proc.stdout.readline().partition(" ")
            if word != "ready":
                raise RuntimeError(f"worker {name!r} did not start")
            worker_cpus[name] = int(count)
        print(f"{'turn':>4} {'all ms':>7} {'1 core ms':>9} {'scipy ms':>8} {'x/key':>6} {'1 core':>6} {'2nd core':>8}")
        turns = []
        for k in range(args.turns):
            order = names if k % 2 == 0 else names[::-1]
            t = {name: ask(name, "build") for name in order}
            t["scipy"] = ask("all", "scipy")
            turns.append(t)
            print(f"{k:>4} {t['all']:>7.2f} {t['one']:>9.2f} {t['scipy']:>8.0f} {t['scipy'] / t['all']:>6.1f} "
                  f"{t['scipy'] / t['one']:>6.1f} {t['one'] / t['all']:>8.2f}")
    finally:
        for proc in procs.values():
            proc.stdin.close()
            proc.wait()
    cols = {"all cores ms": [t["all"] for t in turns], "one core ms": [t["one"] for t in turns],
            "scipy ms": [t["scipy"] for t in turns], "x/key, all cores": [t["scipy"] / t["all"] for t in turns],
            "x/key, one core": [t["scipy"] / t["one"] for t in turns],
            "2nd core": [t["one"] / t["all"] for t in turns]}
    summary = {k: {"min": float(np.min(v)), "median": float(np.median(v)), "max": float(np.max(v))}
               for k, v in cols.items()}
    print("\nover the turns: min / median / max")
    for k, s in summary.items():
        print(f"  {k:>17}: {s['min']:.2f} / {s['median']:.2f} / {s['max']:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"pairs": args.pairs, "cpus": cpus, "worker_cpus": worker_cpus, "turns": turns,
                       "summary": summary}, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
