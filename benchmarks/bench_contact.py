"""Speed of the collision query: 10^5 body points x 10^2 fixed planes on the demo's cube motion.

    python benchmarks/bench_contact.py            # 10^5 points x 10^2 planes
    python benchmarks/bench_contact.py --quick    # 10^4 points x 10 planes

``jm.first_contact`` is vmapped over planes (the points' Bezier form does not depend on the
plane, so it is computed once) and run in chunks of planes with ``lax.map`` to bound memory.
Side by side in the same run, on a slice of the same queries (all points, 2 planes):

- NumPy companion-matrix roots: ``np.linalg.eigvals`` on the batched 4x4 companion matrices of
  the same quartics (power basis), real roots in [0, 1] kept — the textbook exact route, all
  NumPy inside its timed region: it is given the points' Bézier control points and the
  Bernstein-to-power matrix as NumPy arrays, computed before;
- dense sampling of the signed distance (jitted, 64 samples per segment, sign changes
  located to the sample spacing) — cheaper per sample but inexact and blind to crossings
  between samples.

Ours computes the points' Bézier form inside its timed region (the NumPy route is given
it); that part is timed apart too (``point_bezier_s``), and ``speedup_vs_numpy_with_bezier``
charges it to NumPy as well. All of them, ours, NumPy's and the dense sampling, are timed
with ``timer.compare`` (beside this script): one warm-up call each, then the same number of
calls, interleaved, JAX results waited for. All float64 (``dtype`` fields); ours and the
dense sampling on every CPU (XLA's thread pool), NumPy on one thread (``threads``; what each
kept busy in ``cores_busy``, CPU seconds per wall second).

Prints a table and writes ``bench_contact.json``. Compile time is reported apart. Nothing
here is asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from timer import call_timed, compare, cpu_count, time_calls  # noqa: E402  (beside this script)

import jaxmotion as jm  # noqa: E402
from jaxmotion._examples import cube_poses  # noqa: E402
from jaxmotion._roots import bernstein_to_power  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"  # the JSON that docs/results.md is made from

def queries(n_points: int, n_planes: int, motion: jm.Motion):
    """Points uniformly in the unit cube of the body; planes with random normals whose
    offsets cut the region the motion sweeps (so most points do cross)."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.5, 0.5, size=(n_points, 3))
    normals = rng.normal(size=(n_planes, 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    centres = np.asarray(motion.position(jnp.linspace(0.0, motion.num_segments, 64)))
    lo, hi = (normals @ centres.T).min(-1), (normals @ centres.T).max(-1)
    offsets = rng.uniform(lo, hi)
    return jnp.asarray(points), jnp.asarray(normals), jnp.asarray(offsets)


def numpy_companion(bez_xyzw: np.ndarray, normals: np.ndarray, offsets: np.ndarray,
                    to_power: np.ndarray) -> np.ndarray:
    """First root per point and plane by eigenvalues of companion matrices, in NumPy only
    (``to_power`` (5, 5): Bernstein to power coefficients, ``a = c @ to_power``)."""
    firsts = []
    for n, d in zip(normals, offsets):
        c = bez_xyzw[..., :3] @ n - d * bez_xyzw[..., 3]  # (P, 2m, 5) Bernstein
        a = c @ to_power  # (P, 2m, 5) power
        lead = np.where(a[..., 4:5] == 0, 1e-300, a[..., 4:5])
        comp = np.zeros(a.shape[:-1] + (4, 4))
        comp[..., 1:, :3] = np.eye(3)
        comp[..., :, 3] = -a[..., :4] / lead
        roots = np.linalg.eigvals(comp)
        ok = (np.abs(roots.imag) < 1e-9) & (roots.real >= 0) & (roots.real <= 1)
        t = np.where(ok, roots.real + np.arange(a.shape[-2])[:, None], np.inf)
        firsts.append(t.min(axis=(-1, -2)))
    return np.stack(firsts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10^4 points x 10 planes")
    parser.add_argument("--chunk", type=int, default=5, help="planes per vmapped chunk")
    parser.add_argument("--json", default=str(RESULTS / "bench_contact.json"))
    args = parser.parse_args()
    n_points, n_planes = (10**4, 10) if args.quick else (10**5, 100)

    motion = jm.interpolate(*(jnp.asarray(x) for x in cube_poses(2)[1:]))
    points, normals, offsets = queries(n_points, n_planes, motion)

    one = jax.vmap(jm.first_contact, in_axes=(None, None, 0, 0))

    @jax.jit
    def all_planes(points, normals, offsets):
        return jax.lax.map(lambda no: one(motion, points, no[0], no[1]),
                           (normals.reshape(-1, args.chunk, 3), offsets.reshape(-1, args.chunk)))

    compiled, compile_s = call_timed(lambda: all_planes.lower(points, normals, offsets).compile())
    # the warm-up call, whose answers are kept
    first = np.asarray(compiled(points, normals, offsets)).reshape(n_planes, n_points)
    full = time_calls(compiled, points, normals, offsets, repeat=3 if args.quick else 1, warmup=0)
    full = dataclasses.replace(full, warmup=1)  # (the call above)
    full_s = full.median

    # Side by side on 2 planes, all points. Every input is made before the timed calls: for
    # NumPy the points' Bezier form and the Bernstein-to-power matrix as NumPy arrays.
    sl = slice(0, 2)
    n2, d2 = normals[sl], offsets[sl]
    n2_np, d2_np = np.asarray(n2), np.asarray(d2)
    ours_small = jax.jit(lambda p, n, d: one(motion, p, n, d))
    bezier = jax.jit(lambda p: motion.point_bezier(p))  # the part of ours NumPy is given
    bez = np.asarray(bezier(points))  # (P, 2m, 5, 4)
    to_power = np.asarray(bernstein_to_power(jnp.eye(5)))  # a = c @ to_power

    samples = 64
    s = jnp.linspace(0.0, motion.num_segments, motion.num_segments * samples + 1)

    @jax.jit
    def dense(points, normals, offsets):
        path = motion.points(s, points)  # (S, P, 3)
        dist = jnp.einsum("spk,nk->nsp", path, normals) - offsets[:, None, None]
        change = jnp.sign(dist[:, 1:]) != jnp.sign(dist[:, :-1])
        idx = jnp.argmax(change, axis=1)
        return jnp.where(change.any(axis=1), s[idx + 1], jnp.inf)

    side = compare({"ours": lambda: ours_small(points, n2, d2),
                    "numpy": lambda: numpy_companion(bez, n2_np, d2_np, to_power),
                    "dense": lambda: dense(points, n2, d2),
                    "bezier": lambda: bezier(points)}, rounds=3, repeat=1)
    ours_s, numpy_s, dense_s, bezier_s = (side[k].median for k in ("ours", "numpy", "dense", "bezier"))
    ref = numpy_companion(bez, n2_np, d2_np, to_power)
    agree = np.isfinite(ref) == np.isfinite(first[sl])
    both = np.isfinite(ref) & np.isfinite(first[sl])
    max_diff = float(np.max(np.abs(ref[both] - first[sl][both]))) if both.any() else 0.0

    count = n_points * n_planes
    pairs_small = n_points * 2
    result = {
        "device": f"{jax.devices()[0].device_kind} ({jax.devices()[0].platform})",
        "machine": platform.processor() or platform.machine(),
        "motion": f"cube, {motion.num_segments} segments",
        "points": n_points, "planes": n_planes, "chunk": args.chunk,
        "compile_s": compile_s, "full_s": full_s,
        "point_plane_queries_per_s": count / full_s,
        "dtype": "float64", "numpy_dtype": "float64", "dense64_dtype": "float64",
        "threads": {"ours": cpu_count(), "numpy": 1, "dense64": cpu_count()},
        "cores_busy": {k: t.cores_busy for k, t in side.items()} | {"full": full.cores_busy},
        "timings": {k: t.as_dict() for k, t in side.items()} | {"full": full.as_dict()},
        "ours_2planes_s": ours_s, "numpy_companion_2planes_s": numpy_s, "dense64_2planes_s": dense_s,
        "point_bezier_s": bezier_s, "ours_includes_point_bezier": True,
        "speedup_vs_numpy": numpy_s / ours_s, "speedup_vs_numpy_with_bezier": (numpy_s + bezier_s) / ours_s,
        "ratio_vs_dense64": ours_s / dense_s,
        "contact_share": float(np.isfinite(first).mean()),
        "agree_with_numpy": float(agree.mean()), "max_diff_vs_numpy": max_diff,
    }
    print(f"device: {result['device']}; motion: {result['motion']}")
    print(f"{n_points} points x {n_planes} planes: {full_s:.2f} s  ({count / full_s / 1e6:.2f} M point-plane "
          f"queries/s; {count * motion.num_segments / full_s / 1e6:.1f} M quartics/s), compile {compile_s:.1f} s, "
          f"{100 * result['contact_share']:.1f}% of queries touch")
    busy = result["cores_busy"]
    print(f"side by side, {n_points} points x 2 planes ({pairs_small} queries), float64, "
          f"1 warm-up + {side['ours'].repeat} interleaved calls each (median):")
    print(f"  ours (exact roots)             {ours_s * 1e3:9.1f} ms   {cpu_count()} CPU(s), {busy['ours']:.2f} busy; "
          f"includes the points' Bezier form, {bezier_s * 1e3:.1f} ms of it")
    print(f"  NumPy companion eigvals        {numpy_s * 1e3:9.1f} ms   1 thread, {busy['numpy']:.2f} busy; "
          f"ours is {numpy_s / ours_s:.1f}x faster ({(numpy_s + bezier_s) / ours_s:.1f}x with the Bezier form "
          f"charged to NumPy too); same contact/no contact in {100 * result['agree_with_numpy']:.3f}%, "
          f"max |dt| {max_diff:.1e}")
    print(f"  dense sampling, {samples}/segment     {dense_s * 1e3:9.1f} ms   {cpu_count()} CPU(s), "
          f"{busy['dense']:.2f} busy; ours / dense = {ours_s / dense_s:.2f}")
    with open(args.json, "w") as fh:
        json.dump(result, fh, indent=1)


if __name__ == "__main__":
    main()
