"""Accuracy between the samples, in time: held-out poses predicted at their timestamps.

    python benchmarks/bench_accuracy.py                 # TUM strides 1, 2, 5, 10, 20; synthetic h = 0.1 ... 0.025
    python benchmarks/bench_accuracy.py --quick         # a 401-pose TUM excerpt, strides 1 and 5; h = 0.1, 0.05
    python benchmarks/bench_accuracy.py --out acc.json

Protocol (the same for every method, in one run): take every k-th pose (stride k), build on
the even-indexed ones (an odd count), predict the odd-indexed ones at their timestamps.
Errors are position (distance, in the data's units) and rotation (angle, rad), each as
median / p95 / max. Methods:

- ``scipy``: ``CubicSpline(times, positions)`` and ``RotationSpline(times, rotations)``;
- ``lerp+slerp``: piecewise linear positions and spherical linear rotations;
- ``interpolate+retime``: ``jm.retime(jm.interpolate(C, Q), times)``;
- ``tune+retime``: ``jm.retime(jm.tune(C, Q, times=times), times)``.

For jaxmotion's motions the benchmark also gives the path distance: how far a held-out pose
is from the motion's path (the nearest point of its segment), which tells the shape apart
from the timing along it. Synthetic motions (tests/helpers.py's smooth curves, known truth,
uniform times) give the same errors at the time midpoints and their order as h halves.

Prints one table per data set and writes ``bench_accuracy.json``. Its one time,
``seconds_ours`` per data set, is one first call of both of ours (compile included,
``timer.call_timed`` beside this script); no peer is timed, so it is not a comparison.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402
from scipy.interpolate import CubicSpline  # noqa: E402
from scipy.spatial.transform import Rotation, RotationSpline, Slerp  # noqa: E402

import jaxmotion as jm  # noqa: E402
from jaxmotion._examples import load_example  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from helpers import SmoothMotion  # noqa: E402
from timer import call_timed  # noqa: E402  (beside this script)

RESULTS = Path(__file__).resolve().parent / "results"  # the JSON that docs/results.md is made from

def angle(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rotation angle between quaternions (either sign, any norm), rad."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    c = np.abs(np.sum(q * r, axis=-1))
    s = np.linalg.norm(q[..., None, :] * r[..., :, None] - r[..., None, :] * q[..., :, None], axis=(-2, -1))
    return 2.0 * np.arctan2(s / np.sqrt(2.0), c)  # accurate for small angles, unlike arccos


def summary(e: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "max": float(np.max(e))}


def split(times, positions, quaternions, stride: int):
    """(build, held out): every stride-th pose, the even-indexed ones to build on (an odd
    count) and the odd-indexed ones between them."""
    t, c, q = times[::stride], positions[::stride], quaternions[::stride]
    n = len(t) - (len(t) - 1) % 4  # n = 4k + 1 samples: 2k + 1 to build on, 2k held out
    build = (t[0:n:2], c[0:n:2], q[0:n:2])
    held = (t[1:n:2], c[1:n:2], q[1:n:2])
    return build, held


def peers(build, at) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    tb, cb, qb = build
    rot = Rotation.from_quat(qb[:, [1, 2, 3, 0]])  # scipy is scalar last
    scipy_q = RotationSpline(tb, rot)(at).as_quat()[:, [3, 0, 1, 2]]
    j = np.clip(np.searchsorted(tb, at, side="right") - 1, 0, len(tb) - 2)
    u = ((at - tb[j]) / (tb[j + 1] - tb[j]))[:, None]
    lerp = cb[j] + u * (cb[j + 1] - cb[j])
    slerp = Slerp(tb, rot)(at).as_quat()[:, [3, 0, 1, 2]]
    return {"scipy": (CubicSpline(tb, cb)(at), scipy_q), "lerp+slerp": (lerp, slerp)}


def path_distance(timed: jm.TimedMotion, at, positions, quaternions, rounds: int = 4, samples: int = 65):
    """Distance of each held-out pose from its segment's path: position and angle, each
    minimised over the knot parameter in the segment (a grid refined ``rounds`` times)."""
    motion, tb = timed.motion, np.asarray(timed.times)
    seg = np.clip(np.searchsorted(tb, at, side="right") - 1, 0, len(tb) - 2).astype(float)
    out = []
    for f, target, dist in ((motion.position, positions, lambda a, b: np.linalg.norm(a - b, axis=-1)),
                            (motion.quaternion, quaternions, angle)):
        lo, hi = np.zeros_like(seg), np.ones_like(seg)
        for _ in range(rounds):
            s = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, samples)[None]
            d = dist(np.asarray(f(seg[:, None] + s)), target[:, None])
            k = np.argmin(d, axis=1)
            best, width = s[np.arange(len(seg)), k], (hi - lo) / (samples - 1)
            lo, hi = np.clip(best - 2 * width, 0, 1), np.clip(best + 2 * width, 0, 1)
        out.append(d[np.arange(len(seg)), k])
    return out


def ours(build, times_known: bool = True) -> dict[str, jm.TimedMotion]:
    tb, cb, qb = build
    rel = tb - tb[0]  # relative times: exact in the motion's dtype
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # C0 knots are counted in the table instead
        return {
            "interpolate+retime": jm.retime(jm.interpolate(cb, qb), rel),
            "tune+retime": jm.retime(jm.tune(cb, qb, times=rel), rel),
        }


def evaluate(name: str, build, held) -> dict:
    tb, cb, qb = build
    th, ch, qh = held
    rows = {}
    for key, (p, q) in peers(build, th).items():
        rows[key] = {"position": summary(np.linalg.norm(p - ch, axis=-1)), "rotation": summary(angle(q, qh))}
    timed, elapsed = call_timed(lambda: ours(build))  # one first call (compile included); no peer is timed
    for key, tm in timed.items():
        p, q = (np.asarray(x) for x in tm.pose(th - tb[0]))
        dp, dr = path_distance(tm, th - tb[0], ch, qh)
        adm = np.asarray(tm.motion.admissible)
        seg_adm = np.repeat(adm, 2)
        between = seg_adm[1:] & seg_adm[:-1]
        rows[key] = {
            "position": summary(np.linalg.norm(p - ch, axis=-1)), "rotation": summary(angle(q, qh)),
            "path_position": summary(dp), "path_rotation": summary(dr),
            "admissible": float(adm.mean()), "c1_between_admissible": float(np.asarray(tm.c1)[between].mean())
            if between.any() else float("nan"),
        }
    return {"name": name, "poses": int(len(tb)), "held_out": int(len(th)),
            "step": float(np.median(np.diff(tb))), "seconds_ours": elapsed, "methods": rows}


def print_table(result: dict) -> None:
    print(f"\n{result['name']}: built on {result['poses']} poses (median step {result['step']:.4g} s), "
          f"{result['held_out']} held out")
    print(f"  {'method':20s} {'position median / p95 / max':>32s} {'rotation median / p95 / max (rad)':>36s}"
          f" {'path: position / rotation (median)':>36s}")
    for key, row in result["methods"].items():
        p, r = row["position"], row["rotation"]
        path = (f"{row['path_position']['median']:.2e} / {row['path_rotation']['median']:.2e}"
                if "path_position" in row else "")
        extra = (f"  admissible {100 * row['admissible']:.1f}%, C1 {100 * row['c1_between_admissible']:.1f}%"
                 if "admissible" in row else "")
        print(f"  {key:20s} {p['median']:10.2e} {p['p95']:10.2e} {p['max']:10.2e} "
              f"{r['median']:11.2e} {r['p95']:11.2e} {r['max']:11.2e}   {path:>34s}{extra}")


def synthetic(hs, seeds, span: float = 4.0) -> dict:
    """Smooth motions with known truth, uniform times; errors at the time midpoints."""
    rows = {}
    for h in hs:
        n = int(round(span / h))
        n += 1 - n % 2
        per = {}
        for seed in seeds:
            curve = SmoothMotion(np.random.default_rng(seed))
            pos, quat, _, _ = curve.samples(h / 2, 2 * n - 1)  # knots h apart, and the midpoints between them
            times = 0.5 * h * np.arange(2 * n - 1)
            build = (times[::2], pos[::2], quat[::2])
            held = (times[1::2], pos[1::2], quat[1::2])
            r = evaluate(f"h={h}", build, held)
            for key, row in r["methods"].items():
                per.setdefault(key, []).append((row["position"]["median"], row["rotation"]["median"]))
        rows[str(h)] = {k: {"position": float(np.median([a for a, _ in v])),
                            "rotation": float(np.median([b for _, b in v]))} for k, v in per.items()}
    return rows


def print_orders(rows: dict) -> None:
    hs = list(rows)
    methods = list(rows[hs[0]])
    print("\nsynthetic smooth motions, errors at the time midpoints (median over seeds), order per halving of h:")
    for key in methods:
        pos = [rows[h][key]["position"] for h in hs]
        rot = [rows[h][key]["rotation"] for h in hs]
        orders = lambda e: " ".join(f"{np.log2(a / b):.2f}" for a, b in zip(e[:-1], e[1:]))  # noqa: E731
        print(f"  {key:20s} position " + " ".join(f"{e:.2e}" for e in pos) + f"  (orders {orders(pos)})")
        print(f"  {'':20s} rotation " + " ".join(f"{e:.2e}" for e in rot) + f"  (orders {orders(rot)})")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="a 201-pose excerpt at stride 5; two step sizes, one curve")
    parser.add_argument("--strides", type=int, nargs="*", default=None)
    parser.add_argument("--out", default=str(RESULTS / "bench_accuracy.json"))
    args = parser.parse_args(argv)
    poses = load_example()
    times, positions, quaternions = poses.times, poses.positions, poses.quaternions
    if args.quick:
        times, positions, quaternions = times[:201], positions[:201], quaternions[:201]
    strides = args.strides if args.strides is not None else ([5] if args.quick else [1, 2, 5, 10, 20])
    print(f"device: {jax.devices()[0].platform}; float64; jaxmotion {jm.__version__}")
    out = {"data": {}, "synthetic": {}}
    for k in strides:
        build, held = split(times, positions, quaternions, k)
        result = evaluate(f"TUM freiburg1_xyz, stride {k}", build, held)
        print_table(result)
        out["data"][str(k)] = result
    hs = [0.1, 0.05] if args.quick else [0.1, 0.05, 0.025]
    out["synthetic"] = synthetic(hs, seeds=range(1 if args.quick else 5))
    print_orders(out["synthetic"])
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"\nwrote {args.out}")
    return out


if __name__ == "__main__":
    main()
