"""Tuning on real and smooth data: admissible shares, energy, held-out deviation, timings.

    python benchmarks/bench_tune.py            # everything (about 15 minutes on 2 cores)
    python benchmarks/bench_tune.py --quick    # strides 10 and 50, smaller batches

Prints the tables of docs/guides/tuning.md and docs/results.md and writes ``benchmarks/results/bench_tune.json``.
All figures come from this one run: ``interpolate`` (default estimates) and ``tune``
(default options) on the same data.

- TUM freiburg1_xyz (motion capture, 100 Hz, bundled): admissible share before/after at
  strides 1, 10, 50; interpolation error; G1 defect at knots between admissible pairs.
- Held-out poses: the motion is built from every second sample and evaluated halfway
  between knots, where the left-out samples are (position error, rotation angle).
- Smooth noise-free motions (tests/helpers.py) where the estimates are admissible:
  acceleration energy before/after.
- Compile: the first ``tune`` call of the process (the solver's stage, which every shape
  shares, and the shape's own stages), a second shape, and the same call jitted as one
  program, side by side.
- Timings (compile apart): 1000 motions of 21 poses in one batched call; one motion of
  2001 poses.
- Speed targets, with times: one motion of 2001 poses in a fresh process (first call,
  compile included, and again) and 100 motions of 201 poses (after compile), each beside
  ``interpolate`` of the same data.

Every time here is one call of ours, its result waited for (``timer.call_timed``, beside
this script): the first call of a shape (compile included; the compile figures are the
first call less the second) or the second (the run). No peer is timed here. The TUM
table's ``time s`` is the first call at that stride (a new shape: compile included).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from timer import call_timed  # noqa: E402  (beside this script)

import jaxmotion as jm  # noqa: E402
from jaxmotion._examples import load_example  # noqa: E402
from jaxmotion._quaternion import multiply  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from helpers import SmoothMotion  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"  # the JSON that docs/results.md is made from

def g1_defect_between_admissible(motion: jm.Motion) -> float:
    d = np.asarray(jm.g1_check(motion).defect)
    adm = np.asarray(motion.admissible)
    seg = np.repeat(adm, 2, axis=-1)
    ok = seg[..., 1:] & seg[..., :-1]
    return float(d[ok].max()) if ok.any() else float("nan")


def held_out(motion: jm.Motion, positions: np.ndarray, quaternions: np.ndarray) -> tuple[float, float]:
    """Median position error and rotation angle at the left-out samples 1, 3, 5, ..."""
    t = jnp.arange(motion.num_segments) + 0.5
    pe = np.linalg.norm(np.asarray(motion.position(t)) - positions[..., 1::2, :], axis=-1)
    q = np.asarray(motion.quaternion(t))
    qt = quaternions[..., 1::2, :] / np.linalg.norm(quaternions[..., 1::2, :], axis=-1, keepdims=True)
    rel = np.asarray(multiply(jnp.asarray(q), jnp.asarray(qt * np.array([1, -1, -1, -1]))))
    ang = 2 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))
    return float(np.median(pe)), float(np.median(ang))


_FRESH = """
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxmotion as jm
from jaxmotion._examples import load_example
sys.path.insert(0, sys.argv[4])
from timer import call_timed
n, count, poses = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
full = load_example(1)
times = np.asarray(full.times) - float(full.times[0])
out = {}
timed = lambda f: call_timed(f)[1]
p, q, t = np.asarray(full.positions)[:n], np.asarray(full.quaternions)[:n], times[:n]
out["long_first_s"] = timed(lambda: jm.tune(p, q, times=t).quat_control)
out["long_again_s"] = timed(lambda: jm.tune(p, q, times=t).quat_control)
jm.interpolate(p, q)
out["long_interpolate_s"] = timed(lambda: jm.interpolate(p, q).quat_control)
idx = 10 * np.arange(count)[:, None] + np.arange(poses)[None]
bp, bq, bt = (np.asarray(x)[idx] for x in (full.positions, full.quaternions, times))
bt = bt - bt[:, :1]
out["batch_first_s"] = timed(lambda: jm.tune(bp, bq, times=bt).quat_control)
out["batch_run_s"] = timed(lambda: jm.tune(bp, bq, times=bt).quat_control)
jm.interpolate(bp, bq)
out["batch_interpolate_s"] = timed(lambda: jm.interpolate(bp, bq).quat_control)
print(json.dumps(out))
"""


def speed_targets(quick: bool) -> dict:
    """The tuning speed targets, measured in a fresh Python process (the first call
    compiles everything): one motion of 2001 poses with times, first call and again; a
    batch of 100 motions of 201 poses with times, after compile; and ``interpolate`` on
    the same data, in the same process."""
    import subprocess

    n, count, poses = (401, 20, 201) if quick else (2001, 100, 201)
    run = subprocess.run([sys.executable, "-c", _FRESH, str(n), str(count), str(poses),
                          str(Path(__file__).resolve().parent)], capture_output=True,
                         text=True, check=True)
    out = json.loads(run.stdout.strip().splitlines()[-1])
    return dict(long_poses=n, batch_motions=count, batch_poses=poses, quick=quick, **out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=str(RESULTS / "bench_tune.json"))
    args = ap.parse_args()
    results: dict = {"device": str(jax.devices()[0]), "tum": [], "held_out": [], "smooth": {}, "timing": {}}

    print("Compile (first calls; TUM stride 10, 41 poses, then 21 poses)")
    excerpt = load_example(10)
    p41, q41 = np.asarray(excerpt.positions[:41]), np.asarray(excerpt.quaternions[:41])
    _, first = call_timed(lambda: jm.tune(p41, q41).quat_control)
    _, again = call_timed(lambda: jm.tune(p41, q41).quat_control)
    _, other = call_timed(lambda: jm.tune(p41[:21], q41[:21]).quat_control)
    _, other_again = call_timed(lambda: jm.tune(p41[:21], q41[:21]).quat_control)
    _, whole = call_timed(lambda: jax.jit(lambda p, q: jm.tune(p, q, throw=False))(p41, q41).quat_control)
    results["compile"] = dict(first_s=first - again, new_shape_s=other - other_again, one_program_s=whole - again,
                              run_41_s=again, run_21_s=other_again)
    print(f"  first tune in the process: {first - again:.1f} s (solver stage + this shape's stages; run {again:.2f} s)")
    print(f"  a new shape (21 poses): {other - other_again:.1f} s (its own stages; the solver stage reused)")
    print(f"  the same call as one jitted program: {whole - again:.1f} s "
          f"({(whole - again) / (first - again):.2f}x the first staged call)\n")

    print("TUM freiburg1_xyz: admissible pairs, default estimates -> tuned")
    print(f"{'stride':>6} {'pairs':>6} {'before':>8} {'after':>8} {'interp err':>11} {'G1 defect':>10} {'time s':>7}")
    for stride in (10, 50) if args.quick else (1, 10, 50):
        poses = load_example(stride)
        p, q = poses.positions, poses.quaternions
        before = float(np.mean(np.asarray(jm.interpolate(p, q).admissible)))
        mo, secs = call_timed(lambda: jm.tune(p, q))
        err = max(float(jnp.max(e)) for e in jm.interpolation_error(mo, p, q))
        row = dict(stride=stride, pairs=mo.num_pairs, before=before, after=float(np.mean(np.asarray(mo.admissible))),
                   interpolation_error=err, g1_defect=g1_defect_between_admissible(mo), seconds=secs,
                   status=np.bincount(np.asarray(mo.status), minlength=9).tolist())
        results["tum"].append(row)
        print(f"{stride:>6} {row['pairs']:>6} {100 * before:>7.1f}% {100 * row['after']:>7.2f}% "
              f"{err:>11.1e} {row['g1_defect']:>10.1e} {secs:>7.1f}")

    print("\nHeld-out poses (motion from every second sample; median error at the others)")
    print(f"{'data':>22} {'adm. before':>12} {'adm. after':>11} {'pos before':>11} {'pos after':>10} "
          f"{'rot before':>11} {'rot after':>10}")
    cases = []
    for stride in (10, 50) if args.quick else (1, 10, 50):
        poses = load_example(stride)
        n = (len(poses.times) - 1) // 4 * 4 + 1
        cases.append((f"TUM stride {stride}", poses.positions[:n], poses.quaternions[:n]))
    rng = np.random.default_rng(7)
    motions = [SmoothMotion(rng) for _ in range(20)]
    smooth = [m.samples(0.05, 41) for m in motions]
    cases.append(("smooth h=0.05 (20x)", np.stack([s[0] for s in smooth]), np.stack([s[1] for s in smooth])))
    for name, p, q in cases:
        pe, qe = p[..., ::2, :], q[..., ::2, :]
        base = jm.interpolate(pe, qe)
        tuned = jm.tune(pe, qe)
        hb, ht = held_out(base, p, q), held_out(tuned, p, q)
        row = dict(data=name, admissible_before=float(np.mean(np.asarray(base.admissible))),
                   admissible_after=float(np.mean(np.asarray(tuned.admissible))),
                   position_before=hb[0], position_after=ht[0], rotation_before=hb[1], rotation_after=ht[1])
        results["held_out"].append(row)
        print(f"{name:>22} {100 * row['admissible_before']:>11.1f}% {100 * row['admissible_after']:>10.1f}% "
              f"{hb[0]:>11.2e} {ht[0]:>10.2e} {hb[1]:>11.2e} {ht[1]:>10.2e}")

    print("\nSmooth motions where the estimates are admissible: acceleration energy")
    rng = np.random.default_rng(8)
    data = [SmoothMotion(rng).samples(0.2, 21) for _ in range(50)]
    p = np.stack([d[0] for d in data])
    q = np.stack([d[1] for d in data])
    keep = np.all(np.asarray(jm.interpolate(p, q).admissible), axis=-1)
    p, q = p[keep], q[keep]
    energy = jm.AccelerationEnergy()
    tuned = jm.tune(p, q, objectives=(energy, jm.AdmissibilityBarrier(), jm.TangentCloseness()))
    e0, e1 = np.asarray(tuned.tuning.objective_initial), np.asarray(tuned.tuning.objective_final)
    ratio = e1 / e0
    results["smooth"] = dict(motions=int(keep.sum()), objective_ratio_median=float(np.median(ratio)),
                             objective_ratio_max=float(np.max(ratio)),
                             all_admissible=bool(np.all(np.asarray(tuned.admissible))))
    print(f"  {int(keep.sum())} motions of 21 poses, h = 0.2: objective after/before median {np.median(ratio):.3f}, "
          f"max {np.max(ratio):.3f}; all pairs admissible after: {results['smooth']['all_admissible']}")

    print("\nTiming (default options; compile reported apart)")
    full = load_example(1)
    count = 100 if args.quick else 1000
    starts = 2 * np.arange(count)
    idx = starts[:, None] + np.arange(21)[None]
    bp, bq = np.asarray(full.positions)[idx], np.asarray(full.quaternions)[idx]
    _, first = call_timed(lambda: jm.tune(bp, bq).quat_control)
    _, second = call_timed(lambda: jm.tune(bp, bq).quat_control)
    pairs = count * 10
    results["timing"]["batch"] = dict(motions=count, poses=21, first_call_s=first, run_s=second,
                                      compile_s=first - second, per_motion_ms=1e3 * second / count,
                                      per_pair_ms=1e3 * second / pairs)
    print(f"  {count} motions x 21 poses: run {second:.2f} s ({1e3 * second / count:.2f} ms/motion, "
          f"{1e3 * second / pairs:.3f} ms/pair), compile {first - second:.1f} s")
    n = 2001
    lp, lq = np.asarray(full.positions)[:n], np.asarray(full.quaternions)[:n]
    _, first = call_timed(lambda: jm.tune(lp, lq).quat_control)
    _, second = call_timed(lambda: jm.tune(lp, lq).quat_control)
    results["timing"]["long"] = dict(poses=n, first_call_s=first, run_s=second, compile_s=first - second,
                                     per_pair_ms=1e3 * second / (n // 2))
    print(f"  1 motion x {n} poses: run {second:.2f} s ({1e3 * second / (n // 2):.2f} ms/pair), "
          f"compile {first - second:.1f} s")

    print("\nSpeed targets (times given, default options; the construction of the same data beside it)")
    results["targets"] = speed_targets(quick=args.quick)
    t = results["targets"]
    print(f"  1 motion x {t['long_poses']} poses, fresh process: first call {t['long_first_s']:.1f} s "
          f"(target <= 20), again {t['long_again_s']:.2f} s (target <= 1); interpolate {t['long_interpolate_s']:.3f} s")
    print(f"  {t['batch_motions']} motions x {t['batch_poses']} poses: run {t['batch_run_s']:.2f} s (target <= 2), "
          f"compile {t['batch_first_s'] - t['batch_run_s']:.1f} s; interpolate {t['batch_interpolate_s']:.3f} s")

    Path(args.json).write_text(json.dumps(results, indent=1))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
