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

With ``times``, the estimates are derivatives in time (:mod:`._spline`), only the
quaternion tangents are unknowns, and a last step (:mod:`._timing`) sets the position
tangents and the middle numerator control points from the rotation's timing, so that the
motion retimed through ``times`` moves at the data's velocity at every knot and passes the
C2 cubic spline's position halfway through every segment in time.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ._banded import Band, banded_jacobian
from ._estimate import (
    BesselPositions,
    PositionEstimator,
    ProjectedBessel,
    QuaternionEstimator,
    _ghosts,
    check_estimators,
    reference_position,
)
from ._feasibility import sweep_quat_tangents
from ._interpolate import align_quat_tangents, assemble
from ._motion import Motion, _angular_velocity
from ._objectives import (
    AccelerationEnergy,
    AdmissibilityBarrier,
    AngularAcceleration,
    Objective,
    TangentCloseness,
    TuningState,
)
from ._quaternion import align_quaternions
from ._retime import _check_time_rounding, _check_times
from ._small import scaled_norm
from ._spline import velocity_estimates
from ._status import PairStatus
from ._timing import midpoint_offsets, rotation_timing, timed_tangents
from ._validate import QUAT_NORM_TOLERANCE, as_float_array, first_hit, host_blocks, prepare_inputs


class TuningReport(eqx.Module):
    """What :func:`jaxmotion.tune` did, per motion: the ``tuning`` field of the motion it
    returns. Every field has the motion's batch shape ``*batch`` as leading axes; floats in
    the motion's dtype.

    - ``successful (*batch)`` bool: every solver call of the motion returned
      ``optx.RESULTS.successful`` (False also when it stopped at ``max_steps``; the motion
      is still valid);
    - ``steps (*batch)`` int32: solver steps, summed over passes (the most over the windows
      of a pass);
    - ``objective_initial``, ``objective_final`` ``(*batch)``: the tuning objective
      (unnormalised, over the whole motion) at the feasible start and at the end;
    - ``admissible_estimates (*batch)``: share (0 to 1) of admissible pairs with the initial
      estimates;
    - ``step_fraction (*batch)``: 1 when the solver's result was kept, less when it was
      shortened to keep admissible pairs admissible (0: tuning step dropped, phase 1 kept);
    - ``tangents (*batch, m+1, 3)``, ``mid_tangents (*batch, m, 3)``,
      ``quat_tangents (*batch, m+1, 4)``, ``numerator_offsets (*batch, 2m, 3)``: the tuned
      derivative data in
      :func:`jaxmotion.interpolate`'s convention (for the quaternions as passed in), so
      ``interpolate(..., tangents=..., quat_tangents=..., mid_tangents=...,
      numerator_offsets=...)`` rebuilds the tuned motion (the offsets are zero without
      ``times``).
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
    numerator_offsets: Float[Array, "*batch segments 3"]


def default_solver() -> optx.LevenbergMarquardt:
    """The solver :func:`tune` uses by default: a new ``optx.LevenbergMarquardt`` with rtol
    1e-4 and atol 1e-8 that solves its normal equations by Cholesky
    (``lineax.Normal(lineax.Cholesky())``) instead of optimistix's default QR: the same
    steps up to rounding, without factoring the tall jacobian (residuals far outnumber the
    tangents of a window) at every step."""
    return optx.LevenbergMarquardt(rtol=1e-4, atol=1e-8, linear_solver=lx.Normal(lx.Cholesky()))


def default_objectives(times: bool = False) -> tuple[Objective, ...]:
    """The objectives :func:`tune` uses by default, as a tuple of new instances.

    Without times (``times=False``): :class:`AccelerationEnergy` (weight 1, normalised),
    :class:`AdmissibilityBarrier` (1e-2), :class:`TangentCloseness` (1e-2). With times
    (``times=True``, for ``tune(..., times=...)``, where the position tangents follow from
    the timing and are not tuned): :class:`AngularAcceleration` (weight 1, normalised),
    :class:`AdmissibilityBarrier` (1e-2) and :class:`TangentCloseness` (1e-1) to the
    estimates in time.
    """
    if times:
        return (AngularAcceleration(), AdmissibilityBarrier(), TangentCloseness(weight=0.1))
    return (AccelerationEnergy(), AdmissibilityBarrier(), TangentCloseness())


def tune(
    positions: Float[ArrayLike, "*batch n 3"],
    quaternions: Float[ArrayLike, "*batch n 4"],
    *,
    times: Float[ArrayLike, "*batch n"] | None = None,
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
    chunk: int | None = None,
    throw: bool = True,
    quat_norm_tolerance: float | None = QUAT_NORM_TOLERANCE,
) -> Motion:
    """A G1 quartic rational spline motion through 2m+1 poses with tuned tangent data.

    Same inputs and output as :func:`jaxmotion.interpolate` (the motion passes through
    every pose exactly; ``positions (*batch, n, 3)``, ``quaternions (*batch, n, 4)``
    scalar first, n = 2m+1 >= 3, float32 or float64, the motion in their common dtype),
    plus:

    - ``times (*batch, n)``: the poses' timestamps (seconds, strictly increasing; checked
      as :func:`jaxmotion.retime` checks them). With them the motion is made right in time
      for ``retime(motion, times)``: the quaternion tangents are estimated in time (the C2
      cubic spline of the quaternions' components), tuned for admissibility and smoothness,
      and then the position tangents and the middle numerator control points are set so
      that, retimed through ``times``, the motion moves at the data's velocity (the C2
      cubic spline's) at every knot and passes that spline's position halfway through every
      segment in time; its rotation keeps the timing of its own angular speed fitted to the
      data's. Given ``tangents`` or ``mid_tangents`` are then replaced (the time
      parametrisation decides them). Without ``times`` the knots are uniform and the
      tangents are per unit of the knot parameter.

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
    - ``lengths (*batch)``: for ragged batches, the number of poses of each motion (odd, at
      least 3, at most n); poses past it are padding, ignored (any values, NaN included). Pairs past
      it get ``status == PairStatus.PADDING``. Each motion is tuned as it would be alone
      (same windows, same result) with the default estimators.
    - ``chunk``: at most this many windows are solved at once (vectorised); the rest run
      in sequence. Bounds the memory (about 30 MB per window of 10 pairs in float64).
      Default: 8 on CPU, 64 on other backends. Every chunk is padded to ``chunk``
      windows, so motions of every length share one compiled solver.
    - ``throw``, ``quat_norm_tolerance``: as for :func:`jaxmotion.interpolate`.

    **Returns:** a :class:`Motion` with batch shape ``*batch`` whose ``tuning`` field is a
    :class:`TuningReport`. Pairs that stay inadmissible keep a status that says why
    (non-finite data, a degenerate subspace that the sweep could not leave).

    Raises:
        TypeError: as :func:`jaxmotion.interpolate` for the arrays and the estimators; if
            ``objectives`` is empty or holds something that is not an :class:`Objective`;
            if ``solver`` is not
            an optimistix least-squares solver or minimiser; if ``lengths`` is not an
            integer array.
        ValueError: as :func:`jaxmotion.interpolate` for the shapes and, with ``throw=True``
            and concrete inputs, the values of the arrays (repeated poses only among the
            first ``lengths`` poses); if ``window``, ``passes``, ``max_steps`` or ``chunk``
            is not an integer, or ``window < 1``, ``passes < 0``, ``max_steps < 1`` or
            ``chunk < 1`` (naming it); if ``lengths`` does not have the batch shape, or an entry is even,
            below 3 or above n; if ``times`` is given with ``lengths``; for ``times`` as
            :func:`jaxmotion.retime` checks them (last axis of length n, finite, strictly
            increasing, distinct in the motion's dtype).

    Warns:
        PrecisionWarning: as :func:`jaxmotion.interpolate` for float32 inputs, and as
            :func:`jaxmotion.retime` for float64 ``times`` rounded to float32.
    """
    if lengths is not None:
        if times is not None:
            raise ValueError("times: not supported together with lengths (ragged batches) yet; tune the motions "
                             "one length at a time")
        lengths, positions, quaternions = _pad_ragged(lengths, positions, quaternions)
    pos, quat, t_even, u_even, t_mid = prepare_inputs(
        positions, quaternions, tangents, quat_tangents, mid_tangents, throw=throw,
        quat_norm_tolerance=quat_norm_tolerance, lengths=lengths,
    )
    if objectives is None:
        objectives = default_objectives(times is not None)
    objectives = tuple(objectives)
    if not objectives or not all(isinstance(o, Objective) for o in objectives):
        raise TypeError(f"objectives must be a non-empty sequence of jaxmotion.Objective, got {objectives!r}")
    check_estimators(position_estimator, quaternion_estimator)
    if solver is None:
        solver = default_solver()
    if not isinstance(solver, (optx.AbstractLeastSquaresSolver, optx.AbstractMinimiser)):
        raise TypeError(f"solver must be an optimistix least-squares solver or minimiser, got {solver!r}")
    if chunk is None:
        chunk = 8 if jax.default_backend() == "cpu" else 64
    for name, value, least in (("window", window, 1), ("passes", passes, 0), ("max_steps", max_steps, 1),
                               ("chunk", chunk, 1)):
        try:
            number = None if isinstance(value, bool) else operator.index(value)
        except TypeError:
            number = None
        if number is None or number < least:
            raise ValueError(f"{name}: expected an integer >= {least}, got {value!r}")
    batch = pos.shape[:-2]
    if times is not None:
        _check_time_rounding(times, pos.dtype)
        times = as_float_array(times, "times", pos.dtype)
        _check_times(times, pos.shape[-2])
        times = jnp.broadcast_to(times, batch + (pos.shape[-2],))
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
    return _tune_batch(pos, quat, t_even, u_even, t_mid, lengths, times, config)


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
    if not isinstance(lengths, jax.core.Tracer):  # this process's motions (shards, with jax.distributed)
        hit = first_hit(host_blocks(lengths, "lengths"), lambda k: (k < 3) | (k > n) | (k % 2 == 0))
        if hit is not None:
            index, block, local = hit
            raise ValueError(
                f"lengths{list(index)} = {int(block[local])}: each motion needs an odd "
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


def _tune_batch(pos, quat, t_even, u_even, t_mid, lengths, times, config: _Config) -> Motion:
    """Tune a batch of motions in stages: the set-up per motion (vmapped), then per pass the
    windows of every motion gathered, solved ``config.chunk`` at a time and scattered back,
    then the final check per motion.

    Called eagerly, each stage is compiled on its own, and the solver's stage, which is
    most of the compile, depends only on the window size, dtype and solver options: motions
    of any length and batch share it (chunks of a power of two windows, the last one padded
    with copies). Under an outer ``jit`` or ``vmap`` it is all one program.
    """
    batch = pos.shape[:-2]
    flat = lambda x: None if x is None else x.reshape((-1,) + x.shape[len(batch) :])  # noqa: E731
    args = (flat(pos), flat(quat), flat(t_even), flat(u_even), flat(t_mid), lengths.reshape(-1), flat(times))
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(args))
    n = pos.shape[-2]
    m = n // 2
    width = min(config.window, m)
    passes = config.passes if m > width else min(config.passes, 1)
    solving = _Solving(config.objectives, config.solver, config.max_steps, times is None)

    setup = _setup_all(args, (config.position_estimator, config.quaternion_estimator), config.bound)
    size = setup.valid_pairs.shape[0]
    t, u = setup.t_start, setup.u_start
    steps, ok = jnp.zeros((size,), jnp.int32), jnp.ones((size,), bool)
    solve = _solve_traced if traced else _solve_eager
    for p in range(passes):
        windows, places = _gather_all(setup, t, u, p, config.window, config.passes)
        solved = solve(windows, solving, config.chunk)
        t, u, steps, ok = _scatter_all(t, u, solved, places, steps, ok)
    out = _finish_all(setup, t, u, steps, ok, config.objectives)
    return jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), out)


class _Solving(eqx.Module):
    """What the solver's stage depends on besides the windows' shapes."""

    objectives: tuple[Objective, ...]
    solver: optx.AbstractLeastSquaresSolver | optx.AbstractMinimiser
    max_steps: int = eqx.field(static=True)
    positions: bool = eqx.field(static=True)  # the position tangents are unknowns (False with times)


def _each_motion(f, *args):
    """``f`` over the leading (motion) axis of ``args``: vmapped, or, for one motion,
    called on it directly. The unbatched program traces faster and compiles no slower
    (101 poses, measured interleaved: set-up traced in 1.5 s against 2.7 s, the final check
    traced in 1.6 s against 2.3-3.2 s and compiled in 6.8 s against 8.1-9.9 s)."""
    if jax.tree_util.tree_leaves(args)[0].shape[0] != 1:
        return jax.vmap(f)(*args)
    out = f(*jax.tree_util.tree_map(lambda x: x[0], args))
    return jax.tree_util.tree_map(lambda x: x[None], out)


@eqx.filter_jit
def _setup_all(args, estimators: tuple[PositionEstimator, QuaternionEstimator], bound: float) -> _Setup:
    return _each_motion(lambda a: _setup(*a, estimators, bound), args)


@eqx.filter_jit
def _gather_all(setup: _Setup, t, u, p: int, window: int, passes: int):
    """The windows of every motion in pass ``p``, flattened to one leading axis."""
    n = setup.pos.shape[1]
    layouts, _ = _pass_layouts(n, window, passes)
    layout = {k: jnp.asarray(v[p % len(v)]) for k, v in layouts.items()}
    # When one window holds the whole motion, a shifted pass would only add a boundary.
    active = (p == 0) | (setup.valid_pairs > min(window, n // 2))
    windows, places = _each_motion(lambda s, t, u, a: _gather_windows(s, t, u, layout, a), setup, t, u, active)
    return jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), windows), places


@eqx.filter_jit
def _scatter_all(t, u, solved, places, steps, ok):
    count = places[-1].shape[1]
    solved = jax.tree_util.tree_map(lambda x: x.reshape((-1, count) + x.shape[1:]), solved)
    t, u, st, good = _each_motion(_scatter_windows, t, u, solved, places)
    return t, u, steps + st.astype(steps.dtype), ok & good


@eqx.filter_jit
def _finish_all(setup: _Setup, t, u, steps, ok, objectives: tuple[Objective, ...]) -> Motion:
    return _each_motion(lambda *a: _finish(*a, objectives), setup, t, u, steps, ok)


def _solve_one(window, solving: _Solving):
    return _solve_window(*window, objectives=solving.objectives, solver=solving.solver, max_steps=solving.max_steps,
                         positions=solving.positions)


_solve_single = eqx.filter_jit(_solve_one)


@eqx.filter_jit
def _solve_chunk(windows, solving: _Solving):
    return jax.vmap(lambda w: _solve_one(w, solving))(windows)


def _solve_eager(windows, solving: _Solving, chunk: int):
    """Solve the windows (leading axis) one compiled program at a time: chunks of ``chunk``
    windows (the last one padded with copies of the last window), so that motions of every
    length and batch share the one program."""
    count = windows[0].shape[0]
    if chunk == 1:  # no vmap: the solver's loop traced once, not batched
        parts = [_solve_single(jax.tree_util.tree_map(lambda x: x[i], windows), solving) for i in range(count)]
        return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *parts)
    padded = -(-count // chunk) * chunk
    if padded > count:
        windows = jax.tree_util.tree_map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], padded - count, 0)]), windows)
    parts = [_solve_chunk(jax.tree_util.tree_map(lambda x: x[i : i + chunk], windows), solving)
             for i in range(0, padded, chunk)]
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs)[:count], *parts)


def _solve_traced(windows, solving: _Solving, chunk: int):
    return jax.lax.map(lambda w: _solve_one(w, solving), windows, batch_size=None if chunk == 1 else chunk)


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


class _Setup(eqx.Module):
    """One motion ready for the solver: aligned poses (past the end extended), the
    feasible start and reference tangents, what is fixed, the scales, the masks."""

    pos: Array  # (n, 3)
    quat: Array  # (n, 4) unit, sign-aligned
    signs: Array  # (n,) the alignment's signs and norms, to report in the input's convention
    norm: Array  # (n, 1)
    t_start: Array  # (n, 3) after phase 1
    u_start: Array  # (m+1, 4)
    t_ref: Array  # (n, 3) the estimates (or the fixed data)
    u_ref: Array  # (m+1, 4)
    fixed_t: Array  # (n,) bool
    fixed_u: Array  # (m+1,) bool
    scales: tuple[Array, Array]  # typical |t|, |u| (kinematic part)
    pair_mask: Array  # (m,) pairs of the motion (not padding)
    valid_pairs: Array  # ()
    start_admissible: Array  # (m,) after phase 1
    estimates_admissible: Array  # (m,) with the estimates
    times: Array | None  # (n,) or None: uniform knots
    data: Array | None  # (n, 6): the data's velocity (V, Ω) in time, with times


def _setup(pos, quat, t_even_fixed, u_even_fixed, t_mid_fixed, length, times, estimators, bound: float) -> _Setup:
    """Estimates and phase 1 for one motion: pos (n, 3), quat (n, 4) as given, the first
    ``length`` poses valid; ``times (n,)`` or None (uniform knots)."""
    n = pos.shape[0]
    m = n // 2
    last = length - 1
    valid_pairs = last // 2
    pair_mask = jnp.arange(m) < valid_pairs
    pose_valid = jnp.arange(n) <= last
    quat, signs, norm = align_quaternions(quat)
    # Past the end: the estimators' own end ghost, then a mirror image (finite, non-degenerate).
    # The estimates see the positions relative to the first finite one, extended as such (the
    # ghost 4 C - 6 C + ... of world positions would round at the scale of |C|).
    rel = _extend_past(pos - reference_position(pos), last)
    pos = _extend_past(pos, last)
    quat_ext = _extend_past(quat, last)
    position_estimator, quaternion_estimator = estimators
    quat_unit = quat_ext / jnp.linalg.norm(quat_ext, axis=-1, keepdims=True)
    if times is None:
        t_est = position_estimator(rel)
        u_est = quaternion_estimator(quat_ext)
        data = None
    else:  # derivatives in time, per unit of the knot parameter (the mean of the two steps at a pose)
        velocity, dq = velocity_estimates(times, rel, quat_unit)
        h = jnp.diff(times)
        scale = (0.5 * (jnp.concatenate([h[:1], h]) + jnp.concatenate([h, h[-1:]])))[:, None]
        t_est, u_est = scale * velocity, scale * dq
        data = jnp.concatenate([velocity, _angular_velocity(quat_unit, dq)], axis=-1)
    quat = quat_unit
    if u_even_fixed is not None:
        u_ref = align_quat_tangents(u_even_fixed, signs, norm)
    else:
        u_ref = u_est[::2]
    t_ref_even = t_est[::2] if t_even_fixed is None else t_even_fixed

    if u_even_fixed is None:
        u_start, _ = sweep_quat_tangents(quat, u_ref, bound=bound, pair_mask=pair_mask)
        u_both = jnp.stack([u_ref, u_start])
    else:  # nothing for the sweep to change
        u_start = u_ref
        u_both = u_ref[None]
    # The motions of the estimates and of the feasible start, built in one go.
    motions, t_mids = jax.vmap(lambda u: assemble(pos, quat, t_ref_even, u, t_mid_fixed, t_est[1::2], u_est[1::2]))(
        u_both
    )
    t_ref = _interleave(t_ref_even, t_est[1::2] if t_mid_fixed is None else t_mid_fixed)
    t_start = _interleave(t_ref_even, t_mids[-1])

    fixed_t = jnp.full((n,), times is not None)  # with times, positions follow from the timing (_finish)
    if t_even_fixed is not None:
        fixed_t = fixed_t.at[::2].set(True)
    if t_mid_fixed is not None:
        fixed_t = fixed_t.at[1::2].set(True)
    fixed_u = jnp.full((m + 1,), u_even_fixed is not None)

    u_kin = u_est - jnp.sum(u_est * quat, -1, keepdims=True) * quat
    return _Setup(
        pos=pos,
        quat=quat,
        signs=signs,
        norm=norm,
        t_start=t_start,
        u_start=u_start,
        t_ref=t_ref,
        u_ref=u_ref,
        fixed_t=fixed_t,
        fixed_u=fixed_u,
        scales=(_typical(t_est, pose_valid), _typical(u_kin, pose_valid)),
        pair_mask=pair_mask,
        valid_pairs=valid_pairs,
        start_admissible=motions.admissible[-1],
        estimates_admissible=motions.admissible[0],
        times=times,
        data=data,
    )


def _finish(setup: _Setup, t, u, steps, ok, objectives: tuple[Objective, ...]) -> Motion:
    """The tuned motion of one set-up, keeping every pair admissible that was admissible at
    the start (the solver's step shortened if needed), with its report."""
    s = setup
    fractions = jnp.asarray([1.0, 0.5, 0.25, 0.125, 0.0625, 0.0], s.pos.dtype)
    # The trial tangents, and the start itself last (its objective is reported): one
    # vmapped construction for all, compiled once.
    tt = jnp.concatenate([s.t_start[None] + fractions[:, None, None] * (t - s.t_start)[None], s.t_start[None]])
    uu = jnp.concatenate([s.u_start[None] + fractions[:, None, None] * (u - s.u_start)[None], s.u_start[None]])
    trial = jax.vmap(lambda t, u: assemble(s.pos, s.quat, t[::2], u, t[1::2])[0])(tt, uu)
    keeps = jnp.all(trial.admissible | ~s.start_admissible[None] | ~s.pair_mask[None], axis=-1)
    pick = jnp.argmax(keeps[:-1])
    frac = fractions[pick]
    t, u = tt[pick], uu[pick]
    motion = jax.tree_util.tree_map(lambda x: x[pick], trial)
    status = jnp.where(s.pair_mask, motion.status, jnp.int8(PairStatus.PADDING))
    motion = eqx.tree_at(lambda mo: (mo.status, mo.admissible), motion, (status, motion.admissible & s.pair_mask))
    share = jnp.sum(s.estimates_admissible & s.pair_mask) / jnp.maximum(s.valid_pairs, 1)

    # The objective at the start and at the end, one evaluation for both.
    def total(row: Array) -> Array:
        built = jax.tree_util.tree_map(lambda x: x[row], trial)
        state = TuningState(built, s.quat, tt[row], uu[row], s.t_ref, s.u_ref, *s.scales, s.pair_mask)
        return sum(o.value(state) for o in objectives)

    objective = jax.vmap(total)(jnp.stack([fractions.shape[0], pick]))
    offsets = jnp.zeros(motion.numerator_control.shape[:-2] + (3,), s.pos.dtype)
    if s.times is not None:  # positions right in time (the rotation, hence every status, unchanged)
        velocity = s.data[:, :3]
        slopes, _ = rotation_timing(motion, s.times, s.data)
        t_even, t_mid = timed_tangents(motion, s.times, velocity, slopes, t[::2], t[1::2])
        timed, _ = assemble(s.pos, s.quat, t_even, u, t_mid)
        offsets = midpoint_offsets(timed, s.times, s.pos, velocity, slopes)
        numerator = timed.numerator_control.at[:, 2, :].add(offsets)
        motion = eqx.tree_at(lambda mo: mo.numerator_control, motion, numerator)
        t = _interleave(t_even, t_mid)
    report = TuningReport(
        successful=ok,
        steps=steps,
        objective_initial=objective[0],
        objective_final=objective[1],
        admissible_estimates=share.astype(s.pos.dtype),
        step_fraction=frac,
        tangents=t[::2],
        mid_tangents=t[1::2],
        quat_tangents=u * (s.signs[::2] * s.norm[::2, 0])[:, None],
        numerator_offsets=offsets,
    )
    return eqx.tree_at(lambda mo: mo.tuning, motion, report, is_leaf=lambda x: x is None)


def _pass_layouts(n: int, window: int, passes: int) -> tuple[dict[str, np.ndarray], int]:
    """The window layouts of the passes (one, or two with the second shifted by half a
    window), padded to a common window count and stacked on a leading axis; and that count."""
    m = n // 2
    width = min(window, m)
    layouts = [_window_layout(n, width, 0)]
    if passes > 1 and m > width:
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


def _gather_windows(s: _Setup, t, u, layout, active):
    """The windows of one motion in one pass (``layout``), as arguments of
    :func:`_solve_window` with a leading window axis, and where their free entries go
    back; nothing is free unless ``active``."""
    n = s.pos.shape[0]
    m = n // 2
    pose_src, pose_idx = layout["pose_src"], layout["pose_idx"]
    start = layout["start"][:, None]
    end = jnp.minimum(layout["end"], s.valid_pairs)[:, None]
    nonempty = active & (start < end)
    boundary = (pose_idx == 2 * start) | (pose_idx == 2 * end)
    motion_end = (pose_idx == 0) | (pose_idx == 2 * s.valid_pairs)
    free_pose = nonempty & (pose_idx <= 2 * end) & (~boundary | motion_end)
    pair_valid = nonempty & (start + jnp.arange(pose_idx.shape[1] // 2)[None] < end)
    sign = layout["sign"].astype(s.pos.dtype)[..., None]
    even_src = pose_src[:, ::2] // 2

    gather = lambda x, idx: jnp.take(x, idx, axis=0)  # noqa: E731
    free_t = free_pose & ~gather(s.fixed_t, pose_src)
    free_u = free_pose[:, ::2] & ~gather(s.fixed_u, even_src)
    count = pose_src.shape[0]
    windows = (
        gather(s.pos, pose_src),
        gather(s.quat, pose_src),
        gather(t, pose_src) * sign,
        gather(u, even_src) * sign[:, ::2],
        gather(s.t_ref, pose_src) * sign,
        gather(s.u_ref, even_src) * sign[:, ::2],
        free_t,
        free_u,
        pair_valid,
        tuple(jnp.broadcast_to(x, (count,)) for x in s.scales),
    )
    # Each free entry belongs to exactly one window; the others are dropped.
    places = (jnp.where(free_t, pose_src, n), jnp.where(free_u, even_src, m + 1), sign, nonempty[:, 0])
    return windows, places


def _scatter_windows(t, u, solved, places):
    """Write the solved windows of one motion back into its tangents t (n, 3), u (m+1, 4);
    the steps (most over its windows) and whether every solver call succeeded."""
    new_t, new_u, steps, good = solved
    dest_t, dest_u, sign, nonempty = places
    t = t.at[dest_t.reshape(-1)].set((new_t * sign).reshape(-1, 3), mode="drop")
    u = u.at[dest_u.reshape(-1)].set((new_u * sign[:, ::2]).reshape(-1, 4), mode="drop")
    steps = jnp.max(jnp.where(nonempty, steps, 0))
    return t, u, steps, jnp.all(good | ~nonempty)


def _state(pos, quat, t, u, t_ref, u_ref, scales, pair_mask) -> TuningState:
    """The motion built from tangents t (n, 3), u (m+1, 4), with what objectives compare it to."""
    motion, _ = assemble(pos, quat, t[::2], u, t[1::2])
    return TuningState(motion, quat, t, u, t_ref, u_ref, *scales, pair_mask)


def _solve_window(pos, quat, t0, u0, t_ref, u_ref, free_t, free_u, pair_mask, scales, *, objectives, solver, max_steps,
                  positions=True):
    """Refine the free tangents of one window of m pairs: ``(t (n, 3), u (m+1, 4), steps,
    successful)``.

    The unknowns are blocks, one per even pose 2k: the scaled changes of t_2k, u_k and
    t_2k+1 (only u_k with times, where the position tangents follow from the timing). The
    objectives' supports say which blocks each residual reaches (two for a pair, three for
    a knot between pairs), and the jacobian is built from that many coloured products per
    unknown of a block (:mod:`._banded`)."""
    n = pos.shape[0]
    m = n // 2
    dtype = pos.dtype
    ft = free_t[:, None].astype(dtype)
    fu = free_u[:, None].astype(dtype)
    data = (pos, quat, t0, u0, t_ref, u_ref, ft, fu, scales, pair_mask)
    size = 10 if positions else 4
    z0 = jnp.zeros((m + 1, size), dtype)
    # Unknowns that are not free (fixed, the boundary of a window, the last block's missing
    # middle pose) get a residual of their own, z itself: zero where they stay (at 0), and
    # it keeps the Hessian of the implicit adjoint nonsingular.
    if positions:
        odd = jnp.concatenate([ft[1::2], jnp.zeros((1, 1), dtype)])
        free = jnp.concatenate([jnp.repeat(ft[::2], 3, 1), jnp.repeat(fu, 4, 1), jnp.repeat(odd, 3, 1)], axis=1)
    else:
        free = jnp.broadcast_to(fu, (m + 1, size))

    def tangents(z, data):
        _, _, t0, u0, _, _, ft, fu, (s_t, s_u), _ = data
        if positions:
            xt, xu = _interleave(z[:, :3], z[:m, 7:]), z[:, 3:7]
        else:
            xt, xu = jnp.zeros_like(t0), z
        return t0 + ft * s_t * xt, u0 + fu * s_u * xu

    def state(z, data):
        pos, quat, _, _, t_ref, u_ref, _, _, scales, pair_mask = data
        return _state(pos, quat, *tangents(z, data), t_ref, u_ref, scales, pair_mask)

    state0 = state(z0, data)
    start = [o(state0) for o in objectives]
    norms = []
    for o, r0 in zip(objectives, start):
        if o.normalised:  # 1 / sqrt(value), the square root taken before the squares overflow
            v = scaled_norm(r0)  # differentiable: the tuned result depends on it
            norms.append(jnp.where(v > 0, 1.0 / jnp.where(v > 0, v, 1.0), 1.0))
        else:
            norms.append(jnp.ones((), dtype))

    def residuals(z, args):
        data, norms, free = args
        s = state(z, data)
        return jnp.concatenate([k * o(s) for k, o in zip(norms, objectives)] + [((1.0 - free) * z).reshape(-1)])

    band = _band(objectives, m, size, [r0.shape[0] for r0 in start])
    sol = optx.least_squares(
        banded_jacobian(residuals, band), solver, z0, args=(data, tuple(norms), free),
        max_steps=max_steps, throw=False, adjoint=_SymmetricAdjoint(),
    )
    t, u = tangents(sol.value, data)
    good = sol.result == optx.RESULTS.successful
    return t, u, sol.stats["num_steps"], good


def _band(objectives: tuple[Objective, ...], m: int, size: int, counts: list[int]) -> Band:
    """The jacobian's layout from the objectives' supports (pose j's tangents are in block
    j // 2), then one residual per unknown (those that are not free); an objective without
    a support makes it dense (one block reaching all)."""
    homes, spans = [], []
    for o, count in zip(objectives, counts):
        support = o.support(m)
        if support is None:
            homes.append(np.zeros(count, np.int32))
            spans.append(m + 1)
            continue
        first, last = (np.asarray(x) for x in support)
        if first.shape != (count,) or last.shape != (count,):
            raise ValueError(f"{type(o).__name__}.support({m}) must give two arrays of shape ({count},) (one "
                             f"entry per residual), got {first.shape} and {last.shape}")
        if np.any(first < 0) or np.any(last > 2 * m) or np.any(last < first):
            raise ValueError(f"{type(o).__name__}.support({m}) must give pose indices with "
                             f"0 <= first <= last <= {2 * m}")
        homes.append(first // 2)
        spans.append(int(np.max(last // 2 - first // 2, initial=0)) + 1)
    homes.append(np.repeat(np.arange(m + 1), size))
    return Band.of(np.concatenate(homes), max(spans), m + 1, size)


class _SymmetricAdjoint(optx.ImplicitAdjoint):
    """optimistix's implicit adjoint, told that the matrix of its linear solve, the Hessian
    of the objective (0.5 |residuals|^2 or a minimiser's scalar), is symmetric: lineax then
    uses it for the transposed solve of reverse mode instead of building its transpose (a
    vjp of the gradient: another copy of the construction's derivatives in the program).
    (``optx.least_squares(tags=...)`` would say the same, but Gauss-Newton solvers also
    put those tags on the non-square jacobian.)"""

    def apply(self, primal_fn, rewrite_fn, inputs, tags):
        return super().apply(primal_fn, rewrite_fn, inputs, tags | frozenset({lx.symmetric_tag}))
