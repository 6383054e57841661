"""Accuracy in float32 and float64 against the sampling step h.

For smooth random motions sampled with step h (inputs rounded to float32 first, so that
both precisions see the same numbers), compares the pair parameters (ρ1, σ0, σ2, λ1) of
the float32 and float64 runs with a 50-digit solution of the same system (mpmath; for
float64 the pair step on the inputs stage's own numbers, so that only the step's rounding
is measured), and also, end to end, the float64 construction against the 50-digit solution
of the 50-digit default estimates of the data ("e64 data": the estimates' rounding too), and
reports what a user sees: admissibility decisions that differ from the exact ones, the G1
defect, interpolation errors and the distance between the float32 and float64 motions.
The step is measured on the data as the quaternion chord per knot, h_q = |Q_{j+1} - Q_j|
(median), the quantity whose cube the condition of the rotation step grows with (docs/theory.md, §7).

    python benchmarks/precision.py [--motions 40] [--json precision.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # a script: float64 is needed for the reference run

import jax.numpy as jnp  # noqa: E402
import mpmath  # noqa: E402
import numpy as np  # noqa: E402

import jaxmotion as jm  # noqa: E402
from jaxmotion import _interpolate  # noqa: E402
from jaxmotion._quaternion import align_quaternions  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from helpers import SmoothMotion, exact_default_inputs, exact_pair  # noqa: E402

N = 21  # poses per motion (10 pairs)


RESULTS = Path(__file__).resolve().parent / "results"  # the JSON that docs/results.md is made from

def exact_pairs(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(pairs, 4) rho1, sigma0, sigma2, lam1 in 50 digits from unit, aligned q (n, 4) and
    tangents u (n, 4) (the 4x4 form of docs/theory.md, §2: Q2 = a u0 + b u2 + c Q0 + d Q1)."""
    mpmath.mp.dps = 50
    out = []
    for k in range(0, q.shape[0] - 2, 2):
        q0, q1, q2, u0, u2 = q[k], q[k + 1], q[k + 2], u[k], u[k + 2]
        a = mpmath.matrix([[mpmath.mpf(float(u0[r])), mpmath.mpf(float(u2[r])), mpmath.mpf(float(q0[r])),
                            mpmath.mpf(float(q1[r]))] for r in range(4)])
        x = mpmath.lu_solve(a, mpmath.matrix([mpmath.mpf(float(q2[r])) for r in range(4)]))
        aa, bb, cc, dd = x
        out.append([float(dd / (1 - cc)), float(2 * aa / cc), float(2 * bb), float(-cc)])
    return np.array(out)


def study(h: float, motions: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    rows = [SmoothMotion(rng).samples(h, N, start=rng.uniform(0, 5))[:2] for _ in range(motions)]
    p32 = np.stack([r[0] for r in rows]).astype(np.float32)
    q32 = np.stack([r[1] for r in rows]).astype(np.float32)
    p64, q64 = p32.astype(np.float64), q32.astype(np.float64)
    m64 = jm.interpolate(p64, q64)
    with warnings.catch_warnings():  # the point here is to measure what float32 gives anyway
        warnings.simplefilter("ignore", jm.PrecisionWarning)
        m32 = jm.interpolate(p32, q32)
    names = ("rho1", "sigma0", "sigma2", "lam1")
    par64 = np.stack([np.asarray(getattr(m64, k)) for k in names], -1)
    par32 = np.stack([np.asarray(getattr(m32, k)) for k in names], -1).astype(np.float64)
    qa = np.asarray(align_quaternions(jnp.asarray(q64))[0])
    u = np.asarray(jm.ProjectedBessel()(jnp.asarray(qa)))
    exact = np.stack([exact_pairs(qa[i], u[i]) for i in range(motions)])
    rel = lambda a: np.abs(a - exact) / np.abs(exact)  # noqa: E731
    adm_exact = (exact > 0).all(-1)
    step = _interpolate._stage_pairs(jnp.asarray(qa), jnp.asarray(u[:, ::2]))  # the step alone, on these numbers
    par64_step = np.stack([np.asarray(step[12 + i]) for i in range(4)], -1)
    err32, err64 = rel(par32).max(-1)[adm_exact], rel(par64_step).max(-1)[adm_exact]  # worst parameter per pair
    from_data = []
    for i in range(motions):
        qe, ue = exact_default_inputs(q64[i])
        from_data.append([exact_pair(qe[k], qe[k + 1], qe[k + 2], ue[k], ue[k + 2]) for k in range(0, N - 2, 2)])
    from_data = np.array(from_data)
    err64_data = (np.abs(par64 - from_data) / np.abs(from_data)).max(-1)[adm_exact]
    hq = np.median(np.linalg.norm(np.diff(qa, axis=1), axis=-1))
    g32 = np.asarray(jm.g1_check(m32).defect)
    g64 = np.asarray(jm.g1_check(m64).defect)
    pos32, rot32 = (np.asarray(x) for x in jm.interpolation_error(m32, p32, q32))
    t = jnp.linspace(0.0, N - 1.0, 400)
    extent = np.ptp(p64, axis=1).max(-1, keepdims=True)
    dist = np.linalg.norm(np.asarray(m32.position(t.astype(jnp.float32)), np.float64) - np.asarray(m64.position(t)),
                          axis=-1) / extent
    pair_of = np.minimum((np.asarray(t) // 2).astype(int), (N - 1) // 2 - 1)
    dist = dist[adm_exact[:, pair_of]]
    fin = lambda x: x[np.isfinite(x)]  # noqa: E731
    p95 = lambda x: float(np.percentile(x, 95))  # noqa: E731
    return {
        "h": h,
        "h_q": float(hq),
        "pairs": int(adm_exact.size),
        "admissible_exact": float(adm_exact.mean()),
        "param_err_f64_median": float(np.median(err64)),
        "param_err_f64_p95": p95(err64),
        "param_err_f64_data_median": float(np.median(err64_data)),
        "param_err_f32_median": float(np.median(err32)),
        "param_err_f32_p95": p95(err32),
        "admissible_differs_f32": float((np.asarray(m32.admissible) != (exact > 0).all(-1)).mean()),
        "admissible_differs_f64": float((np.asarray(m64.admissible) != (exact > 0).all(-1)).mean()),
        "g1_defect_f32_median": float(np.median(fin(g32))) if fin(g32).size else float("nan"),
        "g1_defect_f64_median": float(np.median(fin(g64))) if fin(g64).size else float("nan"),
        "interp_pos_f32_max": float(pos32.max()),
        "interp_rot_f32_max": float(rot32.max()),
        "motion_f32_vs_f64_median": float(np.median(dist)),
        "motion_f32_vs_f64_p95": p95(dist),
        "predicted_f32": float(jm.precision_estimate(hq, np.float32)),
        "predicted_f64": float(jm.precision_estimate(hq, np.float64)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--motions", type=int, default=40)
    parser.add_argument("--json", default=str(RESULTS / "precision.json"))
    args = parser.parse_args()
    print(f"jax {jax.__version__} on {jax.devices()[0].device_kind}; {args.motions} motions x {N} poses per h")
    cols = ("h", "h_q", "admissible_exact", "param_err_f64_median", "param_err_f64_p95", "predicted_f64",
            "param_err_f64_data_median",
            "param_err_f32_median", "param_err_f32_p95", "predicted_f32", "admissible_differs_f32",
            "admissible_differs_f64", "g1_defect_f32_median", "g1_defect_f64_median", "interp_pos_f32_max",
            "interp_rot_f32_max", "motion_f32_vs_f64_median", "motion_f32_vs_f64_p95")
    short = ("h", "h_q", "adm", "e64 med", "e64 p95", "pred64", "e64 data", "e32 med", "e32 p95", "pred32", "flip32",
             "flip64", "G1 f32", "G1 f64", "pos32", "rot32", "d32 med", "d32 p95")
    print(" ".join(f"{c:>9}" for c in short))
    results = []
    for h in (0.4, 0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002):
        r = study(h, args.motions)
        results.append(r)
        print(" ".join(f"{r[c]:>9.2g}" for c in cols), flush=True)
    hq = np.array([r["h_q"] for r in results])
    for key, dt in (("param_err_f32_median", np.float32), ("param_err_f64_median", np.float64),
                    ("param_err_f32_p95", np.float32)):
        err = np.array([r[key] for r in results])
        use = err < 0.05  # past that float32 gives noise, not a trend
        slope, icept = np.polyfit(np.log(hq[use]), np.log(err[use] / float(np.finfo(dt).eps)), 1)
        print(f"fit {key} (h_q >= {hq[use].min():.2g}): err = {np.exp(icept):.3g} eps h_q^{slope:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
