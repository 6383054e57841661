"""tune: admissible, smooth motions on real data by refining the free tangent data.

Two phases, both inside one jit-compiled function per input shape:

1. **Feasibility** (:mod:`._feasibility`): a forward sweep of per-pair closed forms makes
   every repairable pair admissible, changing an end tangent only where its pair is not.
2. **Smoothness**: the tangents t_j (every pose) and u_j (even poses, all four components:
   the kinematic tangent and the radial μ_j) are refined by an optimistix solver,
   differentiating through the whole construction, against a sum of
   :class:`~jaxmotion.Objective` terms (default: acceleration energy, an admissibility
   barrier and closeness to the estimates). Long motions are cut into windows of
   ``window`` pairs whose boundary tangents stay fixed; the windows of one motion and the
   motions of a batch are solved together under ``vmap``, and a second pass with windows
   shifted by half a window frees the boundaries of the first.

Interpolation of the poses is built in. A final check keeps every pair that was
admissible after phase 1 admissible: if the solver's step lost one, the step is shortened
(halved up to four times, else dropped).
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ._estimate import BesselPositions, PositionEstimator, ProjectedBessel, QuaternionEstimator, _ghosts
from ._feasibility import sweep_quat_tangents
from ._interpolate import align_quat_tangents, assemble
from ._motion import Motion
from ._objectives import (
    AccelerationEnergy,
    AdmissibilityBarrier,
    Objective,
    TangentCloseness,
    TuningState,
)
from ._quaternion import align_quaternions
from ._small import scaled_norm
from ._status import PairStatus
from ._validate import QUAT_NORM_TOLERANCE, prepare_inputs


class TuningReport(eqx.Module):
    """What :func:`jaxmotion.tune` did, per motion (leading axes = the batch shape).

    - ``successful``: every solver call of the motion returned ``optx.RESULTS.successful``
      (False also when it stopped at ``max_steps``; the motion is still valid);
    - ``steps``: solver steps, summed over passes (the most over the windows of a pass);
    - ``objective_initial``, ``objective_final``: the tuning objective (unnormalised, over
      the whole motion) at the feasible start and at the end;
    - ``admissible_estimates``: share of admissible pairs with the initial estimates;
    - ``step_fraction``: 1 when the solver's result was kept, less when it was shortened
      to keep admissible pairs admissible (0: tuning step dropped, phase 1 kept);
    - ``tangents (m+1, 3)``, ``mid_tangents (m, 3)``, ``quat_tangents (m+1, 4)``: the tuned
      derivative data in :func:`jaxmotion.interpolate`'s convention (for the quaternions
      as passed in), so ``interpolate(..., tangents=..., quat_tangents=...,
      mid_tangents=...)`` rebuilds the tuned motion.
    """

    successful: Bool[Array, "*batch"]
    steps: Int[Array, "*batch"]
    objective_initial: Float[Array, "*batch"]
    objective_final: Float[Array, "*batch"]
    admissible_estimates: Float[Array, "*batch"]
    step_fraction: Float[Array, "*batch"]
    tangents: Float[Array, "*batch m+1 3"]
    mid_tangents: Float[Array, "*batch m 3"]
    quat_tangents: Float[Array, "*batch m+1 4"]


def default_solver() -> optx.LevenbergMarquardt:
    """Levenberg–Marquardt (rtol 1e-4, atol 1e-8) on the normal equations by Cholesky:
    measured 2x faster than the QR default of optimistix on 10-pair windows (the QR forms
    Q of a ~1100 x 107 matrix every step), same result to 1e-12."""
    return optx.LevenbergMarquardt(rtol=1e-4, atol=1e-8, linear_solver=lx.Normal(lx.Cholesky()))


def default_objectives() -> tuple[Objective, ...]:
    """Acceleration energy (weight 1, normalised), barrier (1e-2), closeness (1e-2)."""
    return (AccelerationEnergy(), AdmissibilityBarrier(), TangentCloseness())


def tune(
    positions: Float[ArrayLike, "*batch n 3"],
    quaternions: Float[ArrayLike, "*batch n 4"],
    *,
    objectives: Sequence[Objective] | None = None,
    solver: optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser | None = None,
    max_steps: int = 20,
    window: int = 10,
    passes: int = 2,
    tangents: Float[ArrayLike, "*batch m+1 3"] | None = None,
    quat_tangents: Float[ArrayLike, "*batch m+1 4"] | None = None,
    mid_tangents: Float[ArrayLike, "*batch m 3"] | None = None,
    position_estimator: PositionEstimator = BesselPositions(),
    quaternion_estimator: QuaternionEstimator = ProjectedBessel(),
    bound: float = 10.0,
    lengths: Int[ArrayLike, "*batch"] | None = None,
    chunk: int = 64,
    throw: bool = True,
    quat_norm_tolerance: float | None = QUAT_NORM_TOLERANCE,
) -> Motion:
    """A G1 quartic rational spline motion through 2m+1 poses with tuned tangent data.

    Same inputs and output as :func:`jaxmotion.interpolate` (the motion passes through
    every pose exactly), plus:

    - ``objectives``: :class:`~jaxmotion.Objective` terms to minimise (default
      :func:`default_objectives`); keep an :class:`~jaxmotion.AdmissibilityBarrier` among
      them, or the solver may leave the admissible set (the final check then shortens its
      step).
    - ``solver``: any optimistix least-squares solver or minimiser (default
      :func:`default_solver`); ``max_steps`` per window and pass.
    - ``window``: pairs per window (boundary tangents fixed within a pass); ``passes``:
      1 or more, alternate passes shift the windows by ``window // 2``.
    - ``tangents``, ``quat_tangents``, ``mid_tangents``: derivative data the user fixes;
      what is given is kept as is, what is missing is estimated and tuned.
    - ``bound``: phase 1 clamps the parameters of a repaired pair to [1/bound, bound].
    - ``lengths (*batch)``: for ragged batches, the number of poses of each motion (odd,
      >= 3, <= n); poses past it are padding, ignored (any values, NaN included). Pairs past
      it get ``status == PairStatus.PADDING``. Each motion is tuned as it would be alone
      (same windows, same result) with the default estimators.
    - ``chunk``: at most this many windows are solved at once (vectorised); the rest run
      in sequence. Bounds the memory (~30 MB per window of 10 pairs in float64).

    **Returns:** a :class:`Motion` whose ``tuning`` field is a :class:`TuningReport`.
    Pairs that stay inadmissible keep a status that says why (non-finite data, a degenerate
    subspace that the sweep could not leave).
    """
    if lengths is not None:
        lengths, positions, quaternions = _pad_ragged(lengths, positions, quaternions)
    pos, quat, t_even, u_even, t_mid = prepare_inputs(
        positions, quaternions, tangents, quat_tangents, mid_tangents, throw=throw,
        quat_norm_tolerance=quat_norm_tolerance, lengths=lengths,
    )
    if objectives is None:
        objectives = default_objectives()
    objectives = tuple(objectives)
    if not objectives or not all(isinstance(o, Objective) for o in objectives):
        raise TypeError(f"objectives must be a non-empty sequence of jaxmotion.Objective, got {objectives!r}")
    if solver is None:
        solver = default_solver()
    if not isinstance(solver, (optx.AbstractLeastSquaresSolver, optx.AbstractMinimiser)):
        raise TypeError(f"solver must be an optimistix least-squares solver or minimiser, got {solver!r}")
    if int(window) < 1 or int(passes) < 0 or int(max_steps) < 1 or int(chunk) < 1:
        raise ValueError(
            f"need window >= 1, passes >= 0, max_steps >= 1, chunk >= 1; got {window}, {passes}, {max_steps}, {chunk}"
        )
    batch = pos.shape[:-2]
    bshape = lambda x, tail: None if x is None else jnp.broadcast_to(x, batch + x.shape[-tail:])  # noqa: E731
    t_even, u_even, t_mid = bshape(t_even, 2), bshape(u_even, 2), bshape(t_mid, 2)
    config = _Config(
        objectives=objectives,
        solver=solver,
        max_steps=int(max_steps),
        window=int(window),
        passes=int(passes),
        bound=float(bound),
        chunk=int(chunk),
        position_estimator=position_estimator,
        quaternion_estimator=quaternion_estimator,
    )
    n = pos.shape[-2]
    lengths = jnp.full(batch, n, jnp.int32) if lengths is None else jnp.broadcast_to(lengths, batch)
    return _tune_batch(pos, quat, t_even, u_even, t_mid, lengths, config)


def _pad_ragged(lengths, positions, quaternions):
    """Check ``lengths`` and overwrite the padding with the last valid pose (so that
    validation sees finite data)."""
    positions = jnp.asarray(positions)
    quaternions = jnp.asarray(quaternions)
    n = positions.shape[-2]
    lengths = jnp.asarray(lengths)
    if not jnp.issubdtype(lengths.dtype, jnp.integer):
        raise TypeError(f"lengths must be integers (poses per motion), got dtype {lengths.dtype}")
    if lengths.shape != positions.shape[:-2]:
        raise ValueError(f"lengths must have the batch shape {positions.shape[:-2]}, got {lengths.shape}")
    if not isinstance(lengths, jax.core.Tracer):
        bad = np.flatnonzero((np.asarray(lengths) < 3) | (np.asarray(lengths) > n) | (np.asarray(lengths) % 2 == 0))
        if bad.size:
            i = np.unravel_index(bad[0], lengths.shape)
            raise ValueError(
                f"lengths{[int(k) for k in i]} = {int(np.asarray(lengths)[i])}: each motion needs an odd "
                f"number of poses between 3 and {n} (the padded length)"
            )
    idx = jnp.arange(n).reshape((1,) * lengths.ndim + (n,))
    last = jnp.clip(lengths - 1, 0, n - 1)[..., None]
    src = jnp.minimum(idx, last)
    take = lambda x: jnp.take_along_axis(x, jnp.broadcast_to(src[..., None], x.shape[:-1] + (1,)), axis=-2)  # noqa: E731
    return lengths.astype(jnp.int32), take(positions), take(quaternions)


def _extend_past(x: Array, last: Array) -> Array:
    """Rows past index ``last`` of x (n, d): row last+1 is the ghost the estimators use at an
    end (cubic through the last four rows; quadratic through three), the rest mirror the
    motion about ``last``."""
    n = x.shape[0]
    idx = jnp.arange(n)
    tail = x[jnp.clip(last + jnp.arange(-3, 1), 0, n - 1)]  # rows last-3 .. last
    ghost = jnp.where(last >= 3, _ghosts(tail)[1][0], _ghosts(tail[1:])[1][0])
    mirror = x[jnp.clip(2 * last - idx, 0, n - 1)]
    out = jnp.where((idx > last)[:, None], mirror, x)
    return jnp.where((idx == last + 1)[:, None], ghost[None], out)


class _Config(eqx.Module):
    objectives: tuple[Objective, ...]
    solver: optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser
    max_steps: int = eqx.field(static=True)
    window: int = eqx.field(static=True)
    passes: int = eqx.field(static=True)
    bound: float = eqx.field(static=True)
    chunk: int = eqx.field(static=True)
    position_estimator: PositionEstimator
    quaternion_estimator: QuaternionEstimator


@eqx.filter_jit
def _tune_batch(pos, quat, t_even, u_even, t_mid, lengths, config: _Config) -> Motion:
    batch = pos.shape[:-2]
    flat = lambda x: None if x is None else x.reshape((-1,) + x.shape[len(batch) :])  # noqa: E731
    fn = lambda a: _tune_one(*a, config)  # noqa: E731
    _, windows = _pass_layouts(pos.shape[-2], config)
    args = (flat(pos), flat(quat), flat(t_even), flat(u_even), flat(t_mid), lengths.reshape(-1))
    out = jax.lax.map(fn, args, batch_size=max(1, config.chunk // windows))
    return jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), out)


def _interleave(even: Array, odd: Array) -> Array:
    n = even.shape[0] + odd.shape[0]
    out = jnp.zeros((n,) + even.shape[1:], even.dtype)
    return out.at[::2].set(even).at[1::2].set(odd)


def _typical(x: Array, valid: Array) -> Array:
    """Median norm of the valid rows of x (their mean if the median is 0; 1 if all are 0)."""
    size = jnp.where(valid, scaled_norm(x, axis=-1), jnp.nan)
    med = jnp.nanmedian(size)
    mean = jnp.nanmean(size)
    return jnp.where(med > 0, med, jnp.where(mean > 0, mean, 1.0))


def _tune_one(pos, quat, t_even_fixed, u_even_fixed, t_mid_fixed, length, config: _Config) -> Motion:
    """Tune one motion: pos (n, 3), quat (n, 4) as given, the first ``length`` poses valid."""
    n = pos.shape[0]
    m = n // 2
    last = length - 1
    valid_pairs = last // 2
    pair_mask = jnp.arange(m) < valid_pairs
    pose_valid = jnp.arange(n) <= last
    quat, signs, norm = align_quaternions(quat)
    # Past the end: the estimators' own end ghost, then a mirror image (finite, non-degenerate).
    pos = _extend_past(pos, last)
    quat_ext = _extend_past(quat, last)
    t_est = config.position_estimator(pos)
    u_est = config.quaternion_estimator(quat_ext)
    quat = quat_ext / jnp.linalg.norm(quat_ext, axis=-1, keepdims=True)
    if u_even_fixed is not None:
        u_ref = align_quat_tangents(u_even_fixed, signs, norm)
    else:
        u_ref = u_est[::2]
    t_ref_even = t_est[::2] if t_even_fixed is None else t_even_fixed

    motion_est, t_mid_est = assemble(pos, quat, t_ref_even, u_ref, t_mid_fixed, t_est[1::2], u_est[1::2])
    if u_even_fixed is None:
        u_start, _ = sweep_quat_tangents(quat, u_ref, bound=config.bound, pair_mask=pair_mask)
        motion_start, t_mid_start = assemble(pos, quat, t_ref_even, u_start, t_mid_fixed, t_est[1::2], u_est[1::2])
    else:  # nothing for the sweep to change
        u_start, motion_start, t_mid_start = u_ref, motion_est, t_mid_est
    t_ref = _interleave(t_ref_even, t_est[1::2] if t_mid_fixed is None else t_mid_fixed)
    t_start = _interleave(t_ref_even, t_mid_start)

    fixed_t = jnp.zeros((n,), bool)
    if t_even_fixed is not None:
        fixed_t = fixed_t.at[::2].set(True)
    if t_mid_fixed is not None:
        fixed_t = fixed_t.at[1::2].set(True)
    fixed_u = jnp.full((m + 1,), u_even_fixed is not None)

    u_kin = u_est - jnp.sum(u_est * quat, -1, keepdims=True) * quat
    scales = (_typical(t_est, pose_valid), _typical(u_kin, pose_valid))

    def total(t: Array, u: Array) -> Array:
        state = _state(pos, quat, t, u, t_ref, u_ref, scales, pair_mask)
        return sum(o.value(state) for o in config.objectives)

    width = min(config.window, m)
    layouts, _ = _pass_layouts(n, config)
    passes = config.passes if m > width else min(config.passes, 1)

    def one_pass(carry, p):
        t, u, steps, ok = carry
        layout = {k: jnp.asarray(v)[p % len(v)] for k, v in layouts.items()}
        # When one window holds the whole motion, a shifted pass would only add a boundary.
        active = (p == 0) | (valid_pairs > width)
        t, u, st, good = _window_pass(
            pos, quat, t, u, t_ref, u_ref, fixed_t, fixed_u, scales, layout, valid_pairs, active, config
        )
        return (t, u, steps + st.astype(steps.dtype), ok & good), None

    init = (t_start, u_start, jnp.zeros((), jnp.int32), jnp.ones((), bool))
    (t, u, steps, ok), _ = jax.lax.scan(one_pass, init, jnp.arange(passes))

    # Keep every pair admissible that was admissible at the start.
    fractions = jnp.asarray([1.0, 0.5, 0.25, 0.125, 0.0625, 0.0], pos.dtype)

    def build(f: Array) -> Motion:
        tt = t_start + f * (t - t_start)
        uu = u_start + f * (u - u_start)
        return assemble(pos, quat, tt[::2], uu, tt[1::2])[0]

    trial = jax.vmap(build)(fractions)
    keeps = jnp.all(trial.admissible | ~motion_start.admissible[None] | ~pair_mask[None], axis=-1)
    pick = jnp.argmax(keeps)
    frac = fractions[pick]
    t, u = t_start + frac * (t - t_start), u_start + frac * (u - u_start)
    motion = jax.tree_util.tree_map(lambda x: x[pick], trial)
    status = jnp.where(pair_mask, motion.status, jnp.int8(PairStatus.PADDING))
    motion = eqx.tree_at(lambda mo: (mo.status, mo.admissible), motion, (status, motion.admissible & pair_mask))
    share = jnp.sum(motion_est.admissible & pair_mask) / jnp.maximum(valid_pairs, 1)

    report = TuningReport(
        successful=ok,
        steps=steps,
        objective_initial=total(t_start, u_start),
        objective_final=total(t, u),
        admissible_estimates=share.astype(pos.dtype),
        step_fraction=frac,
        tangents=t[::2],
        mid_tangents=t[1::2],
        quat_tangents=u * (signs[::2] * norm[::2, 0])[:, None],
    )
    return eqx.tree_at(lambda mo: mo.tuning, motion, report, is_leaf=lambda x: x is None)


def _pass_layouts(n: int, config: _Config) -> tuple[dict[str, np.ndarray], int]:
    """The window layouts of the passes (one, or two with the second shifted by half a
    window), padded to a common window count and stacked on a leading axis; and that count."""
    m = n // 2
    width = min(config.window, m)
    layouts = [_window_layout(n, width, 0)]
    if config.passes > 1 and m > width:
        layouts.append(_window_layout(n, width, width // 2 if width > 1 else 0))
    count = max(len(lay["start"]) for lay in layouts)
    layouts = [_pad_layout(lay, count) for lay in layouts]
    return {k: np.stack([lay[k] for lay in layouts]) for k in layouts[0]}, count


def _window_layout(n: int, width: int, offset: int) -> dict[str, np.ndarray]:
    """Static index arrays of one pass: windows of ``width`` pairs starting at ``offset``
    (plus a head window before it); poses past the end are read mirrored."""
    m = n // 2
    starts = list(range(offset, m, width))
    if offset > 0:
        starts = [0] + starts
    starts = np.asarray(starts)
    ends = np.append(starts[1:], m)
    pose_idx = 2 * starts[:, None] + np.arange(2 * width + 1)[None]  # (w, 2W+1)
    mirrored = pose_idx > n - 1
    return {
        "start": starts,
        "end": ends,
        "pose_idx": pose_idx,
        "pose_src": np.where(mirrored, 2 * (n - 1) - pose_idx, pose_idx),
        "sign": np.where(mirrored, -1.0, 1.0),
    }


def _pad_layout(layout: dict[str, np.ndarray], count: int) -> dict[str, np.ndarray]:
    """Append empty windows (start = end: no free tangent, no counted pair)."""
    extra = count - len(layout["start"])
    if extra == 0:
        return layout
    out = {k: np.concatenate([v, v[-1:].repeat(extra, axis=0)]) for k, v in layout.items()}
    out["start"][-extra:] = out["end"][-extra:]
    return out


def _window_pass(pos, quat, t, u, t_ref, u_ref, fixed_t, fixed_u, scales, layout, valid_pairs, active, config):
    """One pass over the windows of ``layout`` for a motion of ``valid_pairs`` pairs;
    nothing moves unless ``active``."""
    n = pos.shape[0]
    m = n // 2
    pose_src, pose_idx = layout["pose_src"], layout["pose_idx"]
    start = layout["start"][:, None]
    end = jnp.minimum(layout["end"], valid_pairs)[:, None]
    nonempty = active & (start < end)
    boundary = (pose_idx == 2 * start) | (pose_idx == 2 * end)
    motion_end = (pose_idx == 0) | (pose_idx == 2 * valid_pairs)
    free_pose = nonempty & (pose_idx <= 2 * end) & (~boundary | motion_end)
    pair_valid = nonempty & (start + jnp.arange(pose_idx.shape[1] // 2)[None] < end)
    sign = layout["sign"].astype(pos.dtype)[..., None]
    even_src = pose_src[:, ::2] // 2

    gather = lambda x, idx: jnp.take(x, idx, axis=0)  # noqa: E731
    w_pos = gather(pos, pose_src)
    w_quat = gather(quat, pose_src)
    w_t = gather(t, pose_src) * sign
    w_u = gather(u, even_src) * sign[:, ::2]
    w_tref = gather(t_ref, pose_src) * sign
    w_uref = gather(u_ref, even_src) * sign[:, ::2]
    free_t = free_pose & ~gather(fixed_t, pose_src)
    free_u = free_pose[:, ::2] & ~gather(fixed_u, even_src)

    solve = lambda *a: _solve_window(*a, scales=scales, config=config)  # noqa: E731
    args = (w_pos, w_quat, w_t, w_u, w_tref, w_uref, free_t, free_u, pair_valid)
    new_t, new_u, steps, good = jax.lax.map(lambda a: solve(*a), args, batch_size=config.chunk)

    # Scatter the free entries back (each belongs to exactly one window).
    dest_t = jnp.where(free_t, pose_src, n).reshape(-1)
    dest_u = jnp.where(free_u, even_src, m + 1).reshape(-1)
    t = t.at[dest_t].set((new_t * sign).reshape(-1, 3), mode="drop")
    u = u.at[dest_u].set((new_u * sign[:, ::2]).reshape(-1, 4), mode="drop")
    steps = jnp.max(jnp.where(nonempty[:, 0], steps, 0))
    return t, u, steps, jnp.all(good | ~nonempty[:, 0])


def _state(pos, quat, t, u, t_ref, u_ref, scales, pair_mask) -> TuningState:
    """The motion built from tangents t (n, 3), u (m+1, 4), with what objectives compare it to."""
    motion, _ = assemble(pos, quat, t[::2], u, t[1::2])
    return TuningState(motion, quat, t, u, t_ref, u_ref, *scales, pair_mask)


def _solve_window(pos, quat, t0, u0, t_ref, u_ref, free_t, free_u, pair_mask, *, scales, config: _Config):
    s_t, s_u = scales
    ft = free_t[:, None].astype(pos.dtype)
    fu = free_u[:, None].astype(pos.dtype)

    def tangents(x):
        xt, xu = x
        return t0 + ft * s_t * xt, u0 + fu * s_u * xu

    def states(x):
        return _state(pos, quat, *tangents(x), t_ref, u_ref, scales, pair_mask)

    x0 = (jnp.zeros_like(t0), jnp.zeros_like(u0))
    state0 = states(x0)
    norms = []
    for o in config.objectives:
        if o.normalised:  # 1 / sqrt(value), the square root taken before the squares overflow
            v = jax.lax.stop_gradient(scaled_norm(o(state0)))
            norms.append(jnp.where(v > 0, 1.0 / jnp.where(v > 0, v, 1.0), 1.0))
        else:
            norms.append(jnp.ones((), pos.dtype))

    def residuals(x, _):
        state = states(x)
        return jnp.concatenate([k * o(state) for k, o in zip(norms, config.objectives)])

    sol = optx.least_squares(residuals, config.solver, x0, max_steps=config.max_steps, throw=False)
    t, u = tangents(sol.value)
    good = sol.result == optx.RESULTS.successful
    return t, u, sol.stats["num_steps"], good
