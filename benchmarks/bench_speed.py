"""Speed of construction and evaluation against the physical limit and against peers.

    python benchmarks/bench_speed.py            # N = 10^3 ... 10^6 pairs, float64 and float32
    python benchmarks/bench_speed.py --quick    # N <= 10^5
    python benchmarks/bench_speed.py --sizes 1000 30000   # any pairs N

Every figure is measured in this one run, side by side (the calls of one row interleaved,
medians; compile time reported apart, never included), with ``timer.py`` beside this
script: ours and each peer get the same warm-up call and the same number of timed calls,
interleaved, JAX results waited for and NumPy ones not. Ours runs on every CPU of the
process (XLA's intra-op thread pool, which the kernel uses too), NumPy and scipy on one
thread; each row says so (``threads``) and measures it (``cores_busy``, CPU seconds per
wall second). Each row has its ``dtype`` (ours), ``numpy_qr_dtype`` (the same) and
``scipy_dtype`` (float64, the only one ``Rotation`` holds):

- construction: ``jm.interpolate(positions, quaternions, throw=False)`` called eagerly on
  one motion of 2N+1 poses (default estimates; on CPU the compiled kernel, which makes its
  own estimates), vs a jitted memory copy of as many bytes as its inputs and outputs into a
  fresh buffer (the baseline the performance issue names; on this VM it mostly costs page
  faults) and into a warm, donated one (the memory bandwidth alone). Also the same call
  with the eager input checks (``throw=True``, the default), with tangent data given (the
  inputs stage, then the kernel), with the pure-JAX stages instead of the kernel
  (``JAXMOTION_NATIVE=0``), and ``jax.jit(jm.interpolate)``, the construction as one
  program (as inside a user's jit);
- vs the paper's QR route for the pair step written straightforwardly in NumPy (batched
  ``np.linalg.qr`` / ``det``; rotation parameters only, so it does less work than ours), in
  ours' dtype, interleaved with ours (``x``; ``ratio_numpy_qr_row`` divides by our time in
  the row instead);
- vs scipy ``RotationSpline`` built on the same 2N+1 key rotations (rotations only; ours
  builds full rigid motions), the two calls interleaved with each other (``x/key``); ``row``
  divides by our time in the row above instead, where the calls between ours allocate
  gigabytes (the stages, one program) and ours then faults its outputs in afresh, and
  ``alone`` by ours called back to back (its outputs reuse the memory just freed);
- evaluation: positions + quaternions at 2N samples, ``motion.pose(t)`` called eagerly (on
  CPU the compiled evaluation kernel) and inside ``jax.jit`` (on CPU the same kernel, its
  custom call in the jitted program), and the jitted JAX program that runs elsewhere (GPU,
  several devices, ``JAXMOTION_NATIVE=0``; ``_motion._pose_at``), vs a copy
  of as many bytes as its parameters and outputs (the control points it reads come on top)
  into a fresh and into a warm buffer, and vs ``RotationSpline(t)`` (rotations only; in
  the same interleaved rounds), samples per second;
- body-point trajectories: ``motion.points(t, corners)`` for the 8 corners of a box at the
  same 2N samples, eagerly, jitted and as the JAX program, vs a copy of as many bytes (output, parameters,
  points) into a fresh and into a warm buffer, and vs scipy (a ``CubicSpline`` of the
  positions plus ``RotationSpline(t).as_matrix()`` applied with ``np.einsum``, in the same
  interleaved rounds);
- peak memory: XLA's buffer assignment (temporaries) of the largest stage and of the
  one-program construction, which should grow linearly in N;
- construction on a batch of motions (float64): B motions of n = 3, 5, 21, 201 poses
  (``--batch-poses``: other lengths), N = B·m pairs in all (10^5, and 10^6 in the full run),
  eagerly with and without the input checks and with the pure-JAX stages, vs the fresh and
  the warm copy of its bytes.

Writes ``bench_speed.json`` and ``bench_speed.png`` (throughput vs N). Says which device
ran it and whether the construction ran the compiled CPU kernel; runs unchanged on a GPU
(the pure-JAX stages there). Nothing here is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import warnings
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # float32 runs pass float32 arrays explicitly
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from timer import call_timed, compare, cpu_count, median_time, side_by_side  # noqa: E402  (beside this script)

import jaxmotion as jm  # noqa: E402
from jaxmotion import _motion, _native  # noqa: E402

_copy = jax.jit(lambda x: x * 1)
"""The memory-copy baseline into a fresh buffer."""

# writes into the donated buffer (kept as an argument so that XLA can alias the output to it)
_copy_warm = jax.jit(lambda x, into: x * 1, donate_argnums=1, keep_unused=True)


RESULTS = Path(__file__).resolve().parent / "results"  # the JSON that docs/results.md is made from

def copier_into_warm(buf):
    """A zero-argument callable that copies ``buf`` into one warm buffer, donated and
    returned by each call (the memory bandwidth alone, no fresh pages)."""
    warm = [jnp.zeros_like(buf)]

    def copy_into_warm():
        warm[0] = _copy_warm(buf, warm[0])
        return warm[0]

    return copy_into_warm


def stage_temp_bytes(pos, quat) -> int:
    """Largest XLA temporary buffer among the compiled stages of the eager construction."""
    from jaxmotion import _interpolate as stages
    from jaxmotion._estimate import BesselPositions, ProjectedBessel

    inputs = (pos, *stages._stage_inputs(pos, quat, None, None, None, BesselPositions(), ProjectedBessel()))
    fields = stages._stage_pairs(inputs[1], inputs[3])
    compiled = [
        stages._stage_inputs.lower(pos, quat, None, None, None, BesselPositions(), ProjectedBessel()).lowered.compile(),
        stages._stage_pairs.lower(inputs[1], inputs[3]).compile(),
        stages._stage_motion.lower(fields, *inputs).compile(),
    ]
    temps = [c.memory_analysis().temp_size_in_bytes for c in compiled if c.memory_analysis() is not None]
    return int(max(temps)) if temps else 0


def poses(n_pairs: int, dtype) -> tuple[np.ndarray, np.ndarray]:
    """A smooth motion of 2N+1 poses (a helix with a tumbling rotation, tiny noise)."""
    count = 2 * n_pairs + 1
    s = np.linspace(0.0, 0.05 * count, count)
    pos = np.stack([np.sin(s), np.cos(s), 0.1 * s], -1)
    half = np.stack([0.3 * s, 0.2 * np.sin(s), 0.1 * np.cos(0.7 * s)], -1)
    angle = np.linalg.norm(half, axis=-1, keepdims=True)
    quat = np.concatenate([np.cos(angle), np.sin(angle) * half / angle], -1)
    quat = quat + 1e-9 * np.random.default_rng(0).normal(size=quat.shape)
    return pos.astype(dtype), quat.astype(dtype)


def numpy_qr_pairs(q0, q1, q2, u0, u2):
    """The paper's Section 4 for a batch of pairs, as a NumPy user would write it."""
    F, _ = np.linalg.qr(np.stack([u0, q2 - q0, u2], axis=-1))  # (N, 4, 3)
    rho1 = np.linalg.det(np.concatenate([F, q0[..., None]], -1)) / np.linalg.det(np.concatenate([F, q1[..., None]], -1))
    dq0 = rho1[:, None] * q1 - q0
    dq1 = q2 - rho1[:, None] * q1
    D = np.einsum("nab,nac->nbc", F, np.stack([u0, dq0, dq1, u2], axis=-1))  # (N, 3, 4)
    dets = [np.linalg.det(np.delete(D, i, axis=-1)) for i in range(4)]
    with np.errstate(divide="ignore", invalid="ignore"):  # a baseline: degenerate pairs are not handled
        sigma0, sigma2, lam1 = 2 * dets[0] / dets[1], 2 * dets[3] / dets[2], dets[1] / dets[2]
    return rho1, sigma0, sigma2, lam1


def peak_bytes(compiled) -> dict:
    m = compiled.memory_analysis()
    if m is None:
        return {}
    return {"argument": int(m.argument_size_in_bytes), "output": int(m.output_size_in_bytes),
            "temp": int(m.temp_size_in_bytes)}


def stages_only(pos, quat):
    """``jm.interpolate(pos, quat, throw=False)`` with the pure-JAX stages (no compiled kernel)."""
    previous = os.environ.get("JAXMOTION_NATIVE")
    os.environ["JAXMOTION_NATIVE"] = "0"
    try:
        return jm.interpolate(pos, quat, throw=False)
    finally:
        if previous is None:
            del os.environ["JAXMOTION_NATIVE"]
        else:
            os.environ["JAXMOTION_NATIVE"] = previous


def kernel_use() -> str:
    """Whether the construction timed here runs the compiled CPU kernel (docs/guides/speed.md)."""
    if not _native.available():
        return "compiled CPU kernel not built: pure-JAX stages"
    if not _native.usable(jnp.zeros((3, 3))):  # an array on the default device
        return "compiled CPU kernel not used here (JAXMOTION_NATIVE=0 or not a CPU device): pure-JAX stages"
    return "compiled CPU kernel used"


THREADS = {"ours": cpu_count(), "numpy": 1, "scipy": 1}
"""Threads each side may use: ours XLA's intra-op thread pool (the compiled kernel's tasks run
on it too), one thread per CPU of this process; the peers NumPy's loops (batched ``linalg``
over 4x3 and 4x4 matrices, whose LAPACK calls are too small for OpenBLAS to thread) on the
calling thread. Each row's ``cores_busy`` (CPU seconds per wall second of a call) measures
what each side used."""

BODY = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.3, 0.3) for z in (-0.2, 0.2)])
"""The body points of the trajectory benchmark: the 8 corners of a box."""


def run(sizes, dtypes, results):
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, RotationSpline

    build = jax.jit(jm.interpolate)
    copy = _copy

    evaluate_jit = jax.jit(lambda motion, t: motion.pose(t))
    points_jit = jax.jit(lambda motion, t, body: motion.points(t, body))
    # the JAX programs, which run where the kernel does not (GPU, several devices)
    evaluate_programs = jax.jit(lambda m, t: _motion._pose_at(m.quat_control, m.numerator_control, m.origins, t))
    points_programs = jax.jit(
        lambda m, t, body: _motion._points_at(m.quat_control, m.numerator_control, m.origins, t, body))
    for dtype in dtypes:
        print(f"\n{np.dtype(dtype).name}")
        if dtype == np.float32:
            # the test motion's quaternion step (0.015) is below what float32 resolves
            # (docs/guides/precision.md): interpolate warns on every call; the timings stand
            print("(float32: the data rotate 0.015 per pose, too little for float32's accuracy; its "
                  "PrecisionWarning is silenced here, the timings stand)")
            warnings.filterwarnings("ignore", category=jm.PrecisionWarning)
        name = np.dtype(dtype).name
        print(f"dtype: ours {name} on {THREADS['ours']} CPU(s); NumPy QR route {name}, {THREADS['numpy']} thread; "
              f"scipy float64 (its only dtype), {THREADS['scipy']} thread; each peer interleaved with ours, "
              "the same warm-up and calls")
        print(f"{'pairs N':>9} {'compile s':>9} {'build ms':>9} {'copy ms':>8} {'/copy':>6} {'warm ms':>8} "
              f"{'/warm':>6} {'Mpairs/s':>8} {'checked':>7} {'tangents':>8} {'stages':>7} {'1-prog':>7} "
              f"{'numpyQR ms':>10} {'x':>6} {'scipy ms':>9} {'beside':>7} {'x/key':>6} {'row':>6} "
              f"{'alone':>7} {'x':>6} "
              f"{'temp MB':>8} {'1-prog MB':>9}")
        for n in sizes:
            pos_np, quat_np = poses(n, dtype)
            pos, quat = jnp.asarray(pos_np), jnp.asarray(quat_np)
            jax.clear_caches()
            # the first calls, which compile the stages (the kernel's and the pure-JAX ones)
            (motion, _), first_s = call_timed(lambda: (jm.interpolate(pos, quat, throw=False), stages_only(pos, quat)))
            compiled = build.lower(pos, quat).compile()
            out_bytes = sum(x.nbytes for x in jax.tree_util.tree_leaves(motion))
            nbytes = pos.nbytes + quat.nbytes + out_bytes
            buf = jnp.zeros(nbytes // np.dtype(dtype).itemsize, dtype)

            # tangent data at the even poses, as a user with measured derivatives passes them
            t_even = jnp.asarray(np.gradient(pos_np, axis=0)[::2])
            u_even = jnp.asarray(np.gradient(quat_np, axis=0)[::2])
            def ours():
                return jm.interpolate(pos, quat, throw=False)

            times = side_by_side({
                "build": ours,
                "copy": lambda: copy(buf),
                "warm": copier_into_warm(buf),
                "checked": lambda: jm.interpolate(pos, quat),
                "tangents": lambda: jm.interpolate(pos, quat, tangents=t_even, quat_tangents=u_even, throw=False),
                "stages": lambda: stages_only(pos, quat),
                "program": lambda: compiled(pos, quat),
            })
            t_build, t_copy = times["build"], times["copy"]
            # ours called back to back: its outputs reuse the memory the previous call freed
            t_alone = median_time(ours, repeat=7)
            compile_s = max(first_s - t_build, 0.0)

            rounds = 3 if n >= 10**6 else 5
            # NumPy QR route on the same pairs, in the same dtype, interleaved with ours (the
            # same warm-up and calls); tangent data of the right size and scale
            u = np.gradient(quat_np, axis=0)[::2]
            args = (quat_np[0:-2:2], quat_np[1::2], quat_np[2::2], u[:-1], u[1:])
            qr = compare({"build": ours, "numpy_qr": lambda: numpy_qr_pairs(*args)}, rounds=rounds, repeat=1)
            t_np, t_build_qr = qr["numpy_qr"].median, qr["build"].median

            q64 = np.asarray(quat_np, np.float64)  # scipy's Rotation holds float64 only
            knots = np.arange(2 * n + 1, dtype=np.float64)
            rot = Rotation.from_quat(np.roll(q64, -1, axis=-1))  # scipy is scalar last
            # scipy and ours side by side, interleaved (the row above interleaves ours with
            # calls that allocate gigabytes, whose freed memory the next call faults in again)
            pair = compare({"build": ours, "scipy": lambda: RotationSpline(knots, rot)}, rounds=rounds, repeat=1)
            t_sp, t_build_pair = pair["scipy"].median, pair["build"].median
            ts = np.linspace(0.0, 2 * n, 2 * n, endpoint=False) + 0.37
            spline = RotationSpline(knots, rot)
            ts_j = jnp.asarray(ts, dtype)
            # evaluation, eagerly (the kernel on CPU) and jitted, vs a copy of its parameters
            # and outputs (positions and quaternions), and vs scipy's spline in the same rounds
            ev_bytes = ts_j.nbytes + sum(x.nbytes for x in motion.pose(ts_j))
            ev_buf = jnp.zeros(ev_bytes // np.dtype(dtype).itemsize, dtype)
            ev_t = compare({"eager": lambda: motion.pose(ts_j), "jit": lambda: evaluate_jit(motion, ts_j),
                            "programs": lambda: evaluate_programs(motion, ts_j),
                            "copy": lambda: copy(ev_buf), "warm": copier_into_warm(ev_buf),
                            "scipy": lambda: spline(ts)}, rounds=rounds)
            ev = {k: v.median for k, v in ev_t.items()}
            t_eval, t_sp_eval = ev["eager"], ev["scipy"]
            # body-point trajectories: the box's 8 corners at the same 2N parameters, vs a
            # copy of as many bytes (output, parameters, points) and vs scipy + NumPy
            body = jnp.asarray(BODY, dtype)
            pts_bytes = motion.points(ts_j, body).nbytes + ts_j.nbytes + body.nbytes
            pts_buf = jnp.zeros(pts_bytes // np.dtype(dtype).itemsize, dtype)
            pos_spline = CubicSpline(knots, np.asarray(pos_np, np.float64))

            def scipy_points():  # what a scipy user writes: a C2 spline of positions, rotation matrices
                return pos_spline(ts)[:, None, :] + np.einsum("tij,pj->tpi", spline(ts).as_matrix(), BODY)

            pts_t = compare({"points": lambda: motion.points(ts_j, body),
                             "jit": lambda: points_jit(motion, ts_j, body), "copy": lambda: copy(pts_buf),
                             "programs": lambda: points_programs(motion, ts_j, body),
                             "warm": copier_into_warm(pts_buf), "scipy": scipy_points}, rounds=rounds)
            pts = {k: v.median for k, v in pts_t.items()}
            t_sp_pts = pts["scipy"]
            mem = peak_bytes(compiled)
            stage_temp = stage_temp_bytes(pos, quat)
            row = {
                "dtype": np.dtype(dtype).name, "pairs": n, "compile_s": compile_s, "build_s": t_build,
                "copy_s": t_copy, "bytes": int(nbytes), "ratio_copy": t_build / t_copy,
                "copy_warm_s": times["warm"], "ratio_copy_warm": t_build / times["warm"],
                "checked_s": times["checked"], "tangents_s": times["tangents"],
                "ratio_copy_tangents": times["tangents"] / t_copy, "stages_s": times["stages"],
                "ratio_copy_stages": times["stages"] / t_copy, "one_program_s": times["program"],
                "ratio_copy_one_program": times["program"] / t_copy,
                "numpy_qr_dtype": np.dtype(dtype).name, "scipy_dtype": "float64",
                "numpy_qr_s": t_np, "build_beside_numpy_qr_s": t_build_qr, "ratio_numpy_qr": t_np / t_build_qr,
                "ratio_numpy_qr_row": t_np / t_build,
                "scipy_build_s": t_sp, "build_beside_scipy_s": t_build_pair, "build_back_to_back_s": t_alone,
                "ratio_scipy_build_per_key_back_to_back": t_sp / t_alone,
                "ratio_scipy_build_per_key": t_sp / t_build_pair, "ratio_scipy_build_per_key_row": t_sp / t_build,
                "eval_samples": int(ts.size), "eval_s": t_eval, "scipy_eval_s": t_sp_eval,
                "ratio_scipy_eval": t_sp_eval / t_eval, "eval_jit_s": ev["jit"], "eval_bytes": int(ev_bytes),
                "eval_copy_s": ev["copy"], "eval_copy_warm_s": ev["warm"], "ratio_eval_copy": t_eval / ev["copy"],
                "ratio_eval_copy_warm": t_eval / ev["warm"], "ratio_eval_jit_copy": ev["jit"] / ev["copy"],
                "eval_programs_s": ev["programs"], "ratio_eval_programs_copy": ev["programs"] / ev["copy"],
                "body_points": len(BODY), "points_s": pts["points"], "points_jit_s": pts["jit"],
                "points_bytes": int(pts_bytes), "points_copy_s": pts["copy"], "points_copy_warm_s": pts["warm"],
                "ratio_points_copy": pts["points"] / pts["copy"], "ratio_points_copy_warm": pts["points"] / pts["warm"],
                "ratio_points_jit_copy": pts["jit"] / pts["copy"],
                "points_programs_s": pts["programs"], "ratio_points_programs_copy": pts["programs"] / pts["copy"],
                "scipy_points_s": t_sp_pts, "ratio_scipy_points": t_sp_pts / pts["points"],
                "stage_temp_bytes": stage_temp,
                "one_program_memory_bytes": mem,
                "threads": THREADS,
                "cores_busy": {"build_beside_numpy_qr": qr["build"].cores_busy, "numpy_qr": qr["numpy_qr"].cores_busy,
                               "build_beside_scipy": pair["build"].cores_busy, "scipy_build": pair["scipy"].cores_busy,
                               "eval": ev_t["eager"].cores_busy, "scipy_eval": ev_t["scipy"].cores_busy,
                               "points": pts_t["points"].cores_busy, "scipy_points": pts_t["scipy"].cores_busy},
                "peer_timings": {"build_beside_numpy_qr": qr["build"].as_dict(), "numpy_qr": qr["numpy_qr"].as_dict(),
                                 "build_beside_scipy": pair["build"].as_dict(), "scipy_build": pair["scipy"].as_dict(),
                                 "eval": ev_t["eager"].as_dict(), "scipy_eval": ev_t["scipy"].as_dict(),
                                 "points": pts_t["points"].as_dict(), "scipy_points": pts_t["scipy"].as_dict()},
            }
            results.append(row)
            print(f"{n:>9} {compile_s:>9.2f} {1e3 * t_build:>9.2f} {1e3 * t_copy:>8.2f} {t_build / t_copy:>6.2f} "
                  f"{1e3 * times['warm']:>8.2f} {t_build / times['warm']:>6.1f} "
                  f"{n / t_build / 1e6:>8.2f} {times['checked'] / t_copy:>7.1f} {times['tangents'] / t_copy:>8.1f} "
                  f"{times['stages'] / t_copy:>7.1f} "
                  f"{times['program'] / t_copy:>7.1f} "
                  f"{1e3 * t_np:>10.1f} {t_np / t_build_qr:>6.1f} {1e3 * t_sp:>9.1f} {1e3 * t_build_pair:>7.2f} "
                  f"{t_sp / t_build_pair:>6.1f} {t_sp / t_build:>6.1f} {1e3 * t_alone:>7.2f} {t_sp / t_alone:>6.1f} "
                  f"{stage_temp / 1e6:>8.1f} {mem.get('temp', 0) / 1e6:>9.1f}",
                  flush=True)
        rows = [r for r in results if r["dtype"] == np.dtype(dtype).name]
        print(f"\n{np.dtype(dtype).name}, evaluation: positions + quaternions (motion.pose) at 2N parameters")
        print_timed_table(rows, "eval", "MB", lambda r: r["eval_samples"], "Ms/s")
        print(f"\n{np.dtype(dtype).name}, trajectories of {len(BODY)} body points at 2N parameters")
        print_timed_table(rows, "points", "MB out", lambda r: r["eval_samples"] * r["body_points"], "Mpts/s")


BATCH_POSES = (3, 5, 21, 201)
"""Motion lengths n of the batch table: B motions of n poses, m = (n-1)/2 pairs each."""


def run_batches(totals, results, motion_poses=BATCH_POSES) -> None:
    """Construction on a batch of B motions of n poses (B·m = N pairs in all, float64): the
    eager call, with and without the input checks, and the pure-JAX stages, against a copy
    of its bytes into a fresh and into a warm buffer, interleaved."""
    copy = _copy
    print("\nfloat64, construction on a batch of motions (B motions of n poses, N = B·m pairs in all)")
    print(f"{'pairs N':>9} {'motions B':>9} {'poses n':>7} {'MB':>7} {'build ms':>9} {'copy ms':>8} {'/copy':>6} "
          f"{'warm ms':>8} {'/warm':>6} {'checked':>7} {'stages':>7} {'Mpairs/s':>8}")
    for total in totals:
        for n_poses in motion_poses:
            m = (n_poses - 1) // 2
            motions = max(total // m, 1)
            pos_np, quat_np = poses((motions * n_poses) // 2, np.float64)  # one helix, cut into motions
            pos = jnp.asarray(pos_np[: motions * n_poses].reshape(motions, n_poses, 3))
            quat = jnp.asarray(quat_np[: motions * n_poses].reshape(motions, n_poses, 4))
            motion = jax.block_until_ready(jm.interpolate(pos, quat, throw=False))
            jax.block_until_ready(stages_only(pos, quat))
            nbytes = pos.nbytes + quat.nbytes + sum(x.nbytes for x in jax.tree_util.tree_leaves(motion))
            buf = jnp.zeros(nbytes // 8)
            times = side_by_side({
                "build": lambda: jm.interpolate(pos, quat, throw=False),
                "copy": lambda: copy(buf),
                "warm": copier_into_warm(buf),
                "checked": lambda: jm.interpolate(pos, quat),
                "stages": lambda: stages_only(pos, quat),
            }, rounds=3 if total >= 10**6 else 5)
            t_build, t_copy = times["build"], times["copy"]
            row = {"dtype": "float64", "pairs": motions * m, "motions": motions, "poses": n_poses, "bytes": int(nbytes),
                   "build_s": t_build, "copy_s": t_copy, "copy_warm_s": times["warm"],
                   "checked_s": times["checked"], "stages_s": times["stages"],
                   "ratio_copy": t_build / t_copy, "ratio_copy_warm": t_build / times["warm"],
                   "ratio_copy_checked": times["checked"] / t_copy, "ratio_copy_stages": times["stages"] / t_copy}
            results.append(row)
            print(f"{row['pairs']:>9} {motions:>9} {n_poses:>7} {nbytes / 1e6:>7.1f} {1e3 * t_build:>9.2f} "
                  f"{1e3 * t_copy:>8.2f} {row['ratio_copy']:>6.2f} {1e3 * times['warm']:>8.2f} "
                  f"{row['ratio_copy_warm']:>6.2f} {row['ratio_copy_checked']:>7.2f} {row['ratio_copy_stages']:>7.2f} "
                  f"{row['pairs'] / t_build / 1e6:>8.2f}", flush=True)


def print_timed_table(rows, key, bytes_label, count, rate_label) -> None:
    """One line per row of ``rows`` for the eager and jitted call ``key`` ("eval", "points"):
    bytes, eager ms against the fresh and the warm copy, jitted ms and the JAX program's
    against the fresh copy, the eager rate (``count(row)`` results per second) and scipy's
    time and ratio."""
    print(f"{'pairs N':>9} {'samples':>9} {bytes_label:>8} {'eager ms':>9} {'copy ms':>8} {'/copy':>6} "
          f"{'warm ms':>8} {'/warm':>6} {'jit ms':>8} {'/copy':>6} {'JAX ms':>8} {'/copy':>6} "
          f"{rate_label:>8} {'scipy ms':>9} {'x':>6}")
    for r in rows:
        eager = r[f"{key}_s"]
        print(f"{r['pairs']:>9} {r['eval_samples']:>9} {r[f'{key}_bytes'] / 1e6:>8.1f} {1e3 * eager:>9.2f} "
              f"{1e3 * r[f'{key}_copy_s']:>8.2f} {r[f'ratio_{key}_copy']:>6.2f} "
              f"{1e3 * r[f'{key}_copy_warm_s']:>8.2f} {r[f'ratio_{key}_copy_warm']:>6.2f} "
              f"{1e3 * r[f'{key}_jit_s']:>8.2f} {r[f'ratio_{key}_jit_copy']:>6.2f} "
              f"{1e3 * r[f'{key}_programs_s']:>8.2f} {r[f'ratio_{key}_programs_copy']:>6.2f} "
              f"{count(r) / eager / 1e6:>8.1f} {1e3 * r[f'scipy_{key}_s']:>9.1f} {r[f'ratio_scipy_{key}']:>6.1f}",
              flush=True)


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    for dtype, style in (("float64", "-"), ("float32", "--")):
        rows = [r for r in results if r["dtype"] == dtype]
        if not rows:
            continue
        n = np.array([r["pairs"] for r in rows])
        ax.loglog(n, n / np.array([r["build_s"] for r in rows]), "o" + style, label=f"jaxmotion construction, {dtype}")
        ax.loglog(n, n / np.array([r["one_program_s"] for r in rows]), "x" + style, alpha=0.6,
                  label=f"the same as one jitted program, {dtype}")
        ax.loglog(n, n / np.array([r["copy_s"] for r in rows]), "k" + style, alpha=0.5,
                  label=f"memory copy of the same bytes, {dtype}")
        if dtype == "float64":
            ax.loglog(n, n / np.array([r["numpy_qr_s"] for r in rows]), "s:", label="NumPy QR route (pair step only)")
            ax.loglog(n, n / np.array([r["scipy_build_s"] for r in rows]), "^:",
                      label="scipy RotationSpline on 2N+1 keys (rotations only)")
    ax.set_xlabel("pairs N (one motion of 2N+1 poses)")
    ax.set_ylabel("pairs per second")
    ax.set_title(f"{jax.devices()[0].device_kind} ({jax.devices()[0].platform})")
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="N <= 10^5")
    parser.add_argument("--sizes", type=int, nargs="+", help="these pairs N instead (the test suite's smoke run)")
    parser.add_argument("--batch-poses", type=int, nargs="+", default=list(BATCH_POSES),
                        help="motion lengths n (odd) of the batch table (default: %(default)s)")
    parser.add_argument("--out", default=str(RESULTS / "bench_speed.json"))
    parser.add_argument("--plot", default="bench_speed.png")
    args = parser.parse_args()
    device, kernel = jax.devices()[0], kernel_use()
    print(f"device: {device.device_kind} ({device.platform}), {len(jax.devices())} device(s); "
          f"jax {jax.__version__}; {platform.processor() or platform.machine()}; {kernel}")
    sizes = args.sizes or [10**3, 10**4, 10**5] + ([] if args.quick else [10**6])
    results: list[dict] = []
    run(sizes, [np.float64, np.float32], results)
    batches: list[dict] = []
    if any(n < 3 or n % 2 == 0 for n in args.batch_poses):
        parser.error(f"--batch-poses: expected odd motion lengths n >= 3, got {args.batch_poses}")
    run_batches(args.sizes or [10**5] + ([] if args.quick else [10**6]), batches, args.batch_poses)
    with open(args.out, "w") as fh:
        json.dump({"device": f"{device.device_kind} ({device.platform})", "jax": jax.__version__,
                   "kernel": kernel, "results": results, "batches": batches}, fh, indent=1)
    plot(results, args.plot)
    print(f"\nwrote {args.out}, {args.plot}")


if __name__ == "__main__":
    main()
