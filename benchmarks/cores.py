"""Our construction on every core against the same pinned to one core, and scipy's
``RotationSpline``, in turns: what the per-key ratio owes to the second core.

    python benchmarks/cores.py                              # 10^5 pairs, 20 turns of 3 calls
    python benchmarks/cores.py --pairs 10000 --turns 5 --calls 5 --json cores.json

Two worker processes build the same motion of 2N+1 poses (``bench_speed.poses``, default
estimates, float64, ``throw=False``): one on every CPU of this machine, one pinned to one
CPU before JAX starts (so XLA's thread pool has one thread). Each turn times ``--calls``
calls in each worker after one warm-up call (the median, ``timer.time_calls``), then as
many ``RotationSpline`` constructions on the same 2N+1 key rotations (float64, its only
dtype), after one warm-up too, in the all-CPU worker: every side gets the same warm-up and
the same number of timed calls. scipy runs on one thread (NumPy's loops), so ``x/key, one
core`` compares equal thread counts; the JSON says how many threads each side had
(``threads``) and what each kept busy (``cores_busy``, CPU seconds per wall second). The
turns are short, so a slow spell of the machine hits both workers of a turn. Prints each
turn and the min / median / max over turns, and ``2nd core``, the one-core time over the
all-core time (2.0 where two cores give twice one; 1.0 where the second gives nothing).
Nothing here is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from timer import block, time_calls  # beside this script, which runs as one

RESULTS = Path(__file__).resolve().parent / "results"  # the JSON that docs/results.md is made from

def worker(pairs: int, pin: bool, calls: int) -> None:
    """Answer each line on stdin, ``build`` or ``scipy``, with the median ms of ``calls``
    calls after one warm-up and the CPU seconds per wall second of a call."""
    if pin:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from bench_speed import poses  # beside this script
    from scipy.spatial.transform import Rotation, RotationSpline

    import jaxmotion as jm

    pos_np, quat_np = poses(pairs, np.float64)
    pos, quat = jnp.asarray(pos_np), jnp.asarray(quat_np)
    knots = np.arange(2 * pairs + 1, dtype=np.float64)
    rot = Rotation.from_quat(np.roll(quat_np, -1, axis=-1))  # scipy is scalar last

    fns = {"build": lambda: jm.interpolate(pos, quat, throw=False), "scipy": lambda: RotationSpline(knots, rot)}
    for fn in (*fns.values(), fns["build"]):  # compiled, and scipy's first-call costs paid
        block(fn())
    print("ready", len(os.sched_getaffinity(0)), flush=True)
    for line in sys.stdin:
        t = time_calls(fns[line.strip()], repeat=calls, warmup=1)
        print(1e3 * t.median, t.cores_busy, flush=True)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=10**5)
    parser.add_argument("--turns", type=int, default=20)
    parser.add_argument("--calls", type=int, default=3, help="timed calls a turn, ours and scipy's alike")
    parser.add_argument("--json", default=str(RESULTS / "cores.json"), help="write the turns and the summary here")
    parser.add_argument("--worker", choices=["all", "one"], help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return worker(args.pairs, pin=args.worker == "one", calls=args.calls)

    if not hasattr(os, "sched_setaffinity"):
        sys.exit("cores.py pins its one-core worker with os.sched_setaffinity, which this platform lacks (Linux only)")
    cpus = len(os.sched_getaffinity(0))
    print(f"{args.pairs} pairs, float64 (scipy too); {cpus} CPUs; {args.turns} turns of 1 warm-up + {args.calls} "
          f"calls a worker and of as many scipy calls (1 thread)")
    names = ("all", "one")
    procs = {name: subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker", name,
                                     "--pairs", str(args.pairs), "--calls", str(args.calls)],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True) for name in names}

    busy: dict = {"all": [], "one": [], "scipy": []}

    def ask(name: str, what: str, key: str) -> float:
        procs[name].stdin.write(what + "\n")
        procs[name].stdin.flush()
        ms, cores = (float(x) for x in procs[name].stdout.readline().split())
        busy[key].append(cores)
        return ms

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
            t = {name: ask(name, "build", name) for name in order}
            t["scipy"] = ask("all", "scipy", "scipy")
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
    print("\nover the turns: min / median / max; cores busy a call (median): "
          + ", ".join(f"{k} {np.median(v):.2f}" for k, v in busy.items()))
    for k, s in summary.items():
        print(f"  {k:>17}: {s['min']:.2f} / {s['median']:.2f} / {s['max']:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"pairs": args.pairs, "cpus": cpus, "worker_cpus": worker_cpus, "calls": args.calls,
                       "warmup": 1, "dtype": {"ours": "float64", "scipy": "float64"},
                       "threads": {"all": worker_cpus["all"], "one": worker_cpus["one"], "scipy": 1},
                       "cores_busy": {k: float(np.median(v)) for k, v in busy.items()},
                       "turns": turns, "summary": summary}, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
