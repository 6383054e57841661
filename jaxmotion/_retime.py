"""retime: a C1 motion in physical time through timestamped poses.

The motion of :func:`interpolate` (or :func:`tune`) is G1 in its knot parameter t: at an
interior knot the one-sided derivatives of the image X = (v, R) satisfy
X'(j+) = Λ_j X'(j-), one factor Λ_j for rotation and translation (λ_1 at odd knots,
σ_0 / σ_2 of the neighbouring pairs at even knots, :func:`knot_factors`). Segment j is
reparametrised by a monotone rational quadratic map

    t = j + φ_j(u),   u = (τ - τ_j) / h_j ∈ [0, 1],   h_j = τ_{j+1} - τ_j,
    φ(u) = (w c B_1(u) + B_2(u)) / (B_0(u) + w B_1(u) + B_2(u)),   w = (a + b) / 2,  c = a / (a + b),

with Bernstein polynomials B_i of degree two: φ(0) = 0, φ(1) = 1, φ'(0) = a_j, φ'(1) = b_j,
increasing for any slopes a_j, b_j > 0. The retimed motion is rational in τ (of degree
eight) and passes through pose j at τ_j.

The slopes come from one rate κ_j = dt/dτ per knot, taken from the data: the velocity in
time of the motion at knot j, κ_j X'(j+), is fitted by least squares to the data's own
velocity there, (V_j, Ω_j), the derivatives of the C2 cubic splines through the poses in
time (positions, and the quaternions' components; :mod:`._spline`), translation and rotation
each weighted by their typical speed over the motion. Then a_j = κ_j h_j and
b_{j-1} = Λ_j κ_j h_{j-1}, so the two one-sided velocities in time agree: the motion is C1
at knot j, with a speed that matches the data's. There is no chain from knot to knot: each
knot is timed by its own data, so one noisy factor does not spread.

Slopes are kept in [1/MAX_SLOPE, MAX_SLOPE] (:data:`MAX_SLOPE`): where the data's velocity is
near zero (a stop) or opposes the motion's, the rate is clipped into that range (a stop is
then slowed, not reached). Where Λ_j is not positive or not usable (next to an unsolved
or non-admissible pair whose factor has the wrong sign), or no rate meets the range on both
sides (Λ_j h_{j-1} / h_j outside [MAX_SLOPE^-2, MAX_SLOPE^2]), the two sides are timed on
their own: the motion is only C0 there, and :attr:`TimedMotion.c1` says so.

A motion tuned with the same ``times`` (:func:`tune`) has position tangents that make its
velocities in time equal the data's at every knot; for it the fit above returns exactly the
rates tuning chose.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from ._motion import Motion, _as_array, _frame_program, pytree_method
from ._precision import PrecisionWarning
from ._timing import knot_factors_of, segment_ends, time_map, timing
from ._validate import as_float_array, check_motion, first_hit, host_blocks, is_concrete


def knot_factors(motion: Motion) -> Float[Array, "*batch knots"]:
    """The G1 factor Λ_j at the interior knots j = 1..2m-1, from the pair parameters:
    λ_1 of pair k at knot 2k+1, σ_0(k) / σ_2(k-1) at knot 2k. X'(j+) = Λ_j X'(j-) for the
    image X = (v, R) of an admissible motion. Shape ``(*batch, 2m-1)``, in the motion's dtype.

    Raises:
        TypeError: if ``motion`` is not a :class:`Motion`.
    """
    check_motion(motion)
    return knot_factors_of(motion)




class TimedMotion(eqx.Module):
    """A motion evaluated by physical time τ, C1 at every knot where :attr:`c1` holds.

    - ``motion``: the motion in its knot parameter t (as built; pose j at t = j).
    - ``times (*batch, 2m+1)``: the pose timestamps τ_j (strictly increasing), in the
      motion's dtype.
    - ``slopes (*batch, 2m, 2)``: φ_j'(0) and φ_j'(1), the end slopes of the time map of
      segment j: t = j + φ_j((τ - τ_j) / h_j), h_j = τ_{j+1} - τ_j, φ_j a monotone
      rational quadratic from [0, 1] onto [0, 1] (docs/guides/time.md).
    - ``c1 (*batch, 2m-1)`` bool: C1 at the interior knot (False: only C0, next to a pair
      whose G1 factor is not usable, where the steps and the factor are too far apart, or
      bad times inside jit).

    Evaluation takes τ of any shape (seconds, or whatever unit ``times`` is in) and returns
    ``(*batch, *τ.shape, ...)``; outside [τ_0, τ_2m] the end segments are extrapolated with a
    time map continued linearly. Velocities are per unit of τ.
    """

    motion: Motion
    times: Float[Array, "*batch n"]
    slopes: Float[Array, "*batch segments 2"]
    c1: Bool[Array, "*batch knots"]

    @property
    def valid_times(self) -> Bool[Array, "*batch segments"]:
        """``(*batch, 2m)`` bool: h_j = τ_{j+1} - τ_j > 0 and finite (False only inside jit,
        where :func:`retime` cannot raise; such a segment is evaluated with h_j = 1)."""
        h = jnp.diff(self.times, axis=-1)
        return jnp.isfinite(h) & (h > 0)

    @property
    def num_segments(self) -> int:
        """2m, the number of segments (the motion spans [τ_0, τ_2m])."""
        return self.motion.num_segments

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """``*batch``, the motion's batch shape (``()`` for one motion)."""
        return self.motion.batch_shape

    def _steps(self) -> Array:
        h = jnp.diff(self.times, axis=-1)
        return jnp.where(self.valid_times, h, 1.0)

    def _local(self, tau: ArrayLike) -> tuple[Array, Array, Array]:
        """(knot parameter t = j + φ_j(u), dt/dτ, segment j), each (*batch, *τ.shape).
        Memory O(batch · (n + τ.size)): the knot times are searched and gathered per batch
        row, never broadcast against τ."""
        tau = jnp.asarray(tau, dtype=self.times.dtype)
        n = self.times.shape[-1]
        times = self.times.reshape(-1, n)  # (B, n)
        steps = self._steps().reshape(-1, n - 1)
        slopes = self.slopes.reshape(-1, n - 1, 2)
        flat = tau.reshape(-1)  # (T,)
        inner = times[:, 1:-1]
        if inner.shape[-1] <= 32:  # few knots: count them, in one fused pass (XLA CPU stops fusing it near 64)
            j = jnp.sum(inner[:, None, :] <= flat[None, :, None], axis=-1)
        else:
            j = jax.vmap(lambda row: jnp.searchsorted(row, flat, side="right"))(inner)
        start = jnp.take_along_axis(times, j, axis=-1)
        h = jnp.take_along_axis(steps, j, axis=-1)
        a = jnp.take_along_axis(slopes[..., 0], j, axis=-1)
        b = jnp.take_along_axis(slopes[..., 1], j, axis=-1)
        phi, dphi = time_map((flat[None, :] - start) / h, a, b)
        shape = self.batch_shape + tau.shape
        return (j + phi).reshape(shape), (dphi / h).reshape(shape), j.reshape(shape)

    def _per_batch(self, fn, t: Array):
        """fn(motion, t) with a different t (*t) for every batch element."""

        def go(motion, tt, depth):
            if depth == 0:
                return fn(motion, tt)
            return jax.vmap(lambda m, x: go(m, x, depth - 1))(motion, tt)

        return go(self.motion, t, len(self.batch_shape))

    @pytree_method
    def position(self, tau: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Position v(τ) of the origin of the moving frame: ``(*batch, *τ.shape, 3)``."""
        return _evaluate(self, _as_array(tau), "position")

    @pytree_method
    def quaternion(self, tau: ArrayLike) -> Float[Array, "*batch *t 4"]:
        """Unit quaternion, scalar first (w, x, y, z), at time(s) τ: ``(*batch, *τ.shape, 4)``."""
        return _evaluate(self, _as_array(tau), "quaternion")

    @pytree_method
    def pose(self, tau: ArrayLike) -> tuple[Float[Array, "*batch *t 3"], Float[Array, "*batch *t 4"]]:
        """``(position(τ), quaternion(τ))`` in one pass: ``(*batch, *τ.shape, 3)`` and
        ``(*batch, *τ.shape, 4)``."""
        return _evaluate(self, _as_array(tau), "pose")

    @pytree_method
    def rotation(self, tau: ArrayLike) -> Float[Array, "*batch *t 3 3"]:
        """Rotation matrix R(τ) (world from body): ``(*batch, *τ.shape, 3, 3)``."""
        return _evaluate(self, _as_array(tau), "rotation")

    @pytree_method
    def velocity(self, tau: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Linear velocity dv/dτ of the origin, per unit of τ (position unit per second for
        times in seconds): ``(*batch, *τ.shape, 3)``."""
        return _evaluate(self, _as_array(tau), "velocity")

    @pytree_method
    def angular_velocity(self, tau: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Angular velocity ω(τ) in the fixed (world) frame, in radians per unit of τ:
        ``(*batch, *τ.shape, 3)``."""
        return _evaluate(self, _as_array(tau), "angular_velocity")

    @pytree_method
    def acceleration(self, tau: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Linear acceleration d²v/dτ² of the origin, per unit of τ squared:
        ``(*batch, *τ.shape, 3)``. The motion is C1 in time, not C2: at an interior knot
        τ_j this is the limit from the right (the segment that starts there); at τ_2m the
        limit from the left."""
        return _time_derivative(self, _as_array(tau), "velocity")

    @pytree_method
    def angular_acceleration(self, tau: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Angular acceleration dω/dτ in the fixed (world) frame, in radians per unit of τ
        squared: ``(*batch, *τ.shape, 3)``; at a knot, the limit from the right (from the
        left at τ_2m), as :meth:`acceleration`."""
        return _time_derivative(self, _as_array(tau), "angular_velocity")

    @pytree_method
    def body_angular_velocity(self, tau: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Angular velocity in the moving (body) frame, R(τ)^T ω(τ) — what a gyroscope
        fixed to the body measures —, in radians per unit of τ: ``(*batch, *τ.shape, 3)``."""
        tau = _as_array(tau)
        return jnp.einsum("...ji,...j->...i", self.rotation(tau), self.angular_velocity(tau))

    @pytree_method
    def knot_velocities(self) -> tuple[Float[Array, "*batch knots 6"], Float[Array, "*batch knots 6"]]:
        """(dv/dτ, ω) at the interior knots from the left and from the right: two arrays
        ``(*batch, 2m-1, 6)`` (velocity first, then angular velocity, per unit of τ);
        equal where :attr:`c1` holds."""
        return _knot_velocities(self)


def _check_times(times: Array, n: int) -> None:
    if times.ndim == 0 or times.shape[-1] != n:
        raise ValueError(f"times: expected {n} timestamps (one per pose, shape (..., {n})), got shape {times.shape}")
    if not is_concrete(times):
        return
    blocks = host_blocks(times, "times", whole=1)  # this process's rows, spread over processes
    hit = first_hit(blocks, lambda v: ~np.isfinite(v))
    if hit is not None:
        idx, block, local = hit
        raise ValueError(f"times: expected finite timestamps, got {block[local]} at index {idx}")
    hit = first_hit(blocks, lambda v: np.diff(v, axis=-1) <= 0)
    if hit is not None:
        idx, block, local = hit
        k, row = idx[-1], local[:-1]
        a, b = block[row + (k,)], block[row + (k + 1,)]
        hint = ""
        if a == b and block.dtype == np.float32:
            hint = (" (or, if they were float64 timestamps, rounding to float32 merged them: its spacing at "
                    f"{float(a):g} is {float(np.spacing(np.abs(a))):g}; pass them relative to the first, "
                    "times - times[..., :1])")
        raise ValueError(
            f"times: expected strictly increasing timestamps, got times[{k}] = {float(a)!r} and "
            f"times[{k + 1}] = {float(b)!r} (index {idx[:-1] + (k + 1,)}); drop or merge repeated poses first{hint}"
        )


TIME_STEP_ROUNDING = 1e-3
"""Relative change of a time step, by rounding the timestamps to the motion's dtype, past
which :func:`retime` warns (:class:`~jaxmotion.PrecisionWarning`)."""


def _check_time_rounding(times, dtype) -> None:
    """Timestamps given in more digits than the motion's dtype (float64 data, a float32
    motion): ``ValueError`` where rounding them to ``dtype`` makes them non-increasing,
    :class:`~jaxmotion.PrecisionWarning` where it changes a time step by more than
    :data:`TIME_STEP_ROUNDING`. Epoch timestamps (~1.3e9 s) are 128 s apart in float32."""
    if np.dtype(dtype).itemsize >= 8:
        return  # a float64 motion: nothing to check (and no copy of times made)
    if isinstance(times, jax.Array) and (not is_concrete(times) or not times.is_fully_addressable):
        return
    try:
        given = np.asarray(times)
    except Exception:  # not numbers: as_float_array names the argument
        return
    if given.dtype != np.float64 or given.ndim < 1 or given.shape[-1] < 2:
        return
    h = np.diff(given, axis=-1)
    if not (np.all(np.isfinite(given)) and np.all(h > 0)):
        return  # _check_times names the bad timestamp
    rounded = given.astype(dtype).astype(np.float64)
    hr = np.diff(rounded, axis=-1)
    fix = ("pass times relative to the first (times - times[..., :1]) and evaluate at tau - times[..., 0], "
           "or build the motion in float64 (jax_enable_x64)")
    bad = np.argwhere(hr <= 0)
    if len(bad):
        idx = tuple(int(i) for i in bad[0])
        k = idx[-1]
        raise ValueError(
            f"times: strictly increasing as given (float64), but times[{k}] = {float(given[idx])!r} and "
            f"times[{k + 1}] = {float(given[idx[:-1] + (k + 1,)])!r} (index {idx[:-1] + (k + 1,)}) round to the "
            f"same {np.dtype(dtype).name}, the motion's dtype (its spacing there is "
            f"{float(np.spacing(np.asarray(given[idx], dtype))):g}); {fix}")
    change = np.max(np.abs(hr - h) / h)
    if change > TIME_STEP_ROUNDING:
        warnings.warn(f"times: rounding the timestamps to {np.dtype(dtype).name}, the motion's dtype, changes a time "
                      f"step by {change:.2g} (relative); velocities would be off by as much: {fix}",
                      PrecisionWarning, stacklevel=3)


def retime(motion: Motion, times: Float[ArrayLike, "*batch n"], *, warn: bool = True) -> TimedMotion:
    """The motion through pose j at time ``times[..., j]``, C1 in time.

    Each segment j is reparametrised by a monotone rational quadratic time map
    t = j + φ_j((τ - τ_j) / h_j); its end slopes come from one rate dt/dτ per knot, fitted
    to the data's velocity there (the C2 cubic splines of the poses in time), so the two
    one-sided velocities agree wherever the knot's G1 factor allows (docs/guides/time.md).

    **Arguments:** a :class:`Motion` (batch shape ``*batch``) and ``times (*batch, 2m+1)``
    (seconds, or any unit: velocities are then per that unit), strictly increasing, its
    batch axes broadcasting to the motion's; converted to the motion's dtype. ``warn``:
    with concrete inputs, warn when some knot can only be C0 (see :attr:`TimedMotion.c1`).

    **Returns:** a :class:`TimedMotion`; the motion itself is unchanged, only its
    parametrisation. Traceable under jit, vmap and grad (through the motion's control points
    and the times).

    Raises:
        TypeError: if ``motion`` is not a :class:`Motion`, or ``times`` is not an array of
            numbers.
        ValueError: if the last axis of ``times`` is not 2m+1 long, or its batch axes do not
            broadcast to the motion's (JAX's message); with concrete times, if
            one is NaN or inf or they are not strictly increasing along the last axis
            (naming the index), or if float64 times, strictly increasing as given, round to
            equal values in a float32 motion's dtype (epoch timestamps: pass them relative to
            the first); for a ``jax.distributed`` array, times split across processes along
            their last axis.

    Warns:
        PrecisionWarning: if rounding float64 times to a float32 motion's dtype changes a
            time step by more than 1e-3 (relative).
        UserWarning: with ``warn=True`` and concrete inputs, if some knot can only be C0.
    """
    check_motion(motion)
    n = motion.num_segments + 1
    _check_time_rounding(times, motion.quat_control.dtype)
    times = as_float_array(times, "times", motion.quat_control.dtype)
    _check_times(times, n)
    timed = _retime(dataclasses.replace(motion, tuning=None), times)
    ok = timed.c1
    blocks = host_blocks(ok, "times") if warn and is_concrete(ok) else []  # this process's rows
    knots = np.concatenate([np.argwhere(~b) + np.asarray(offset, np.intp) for offset, b in blocks] or [[]])
    if len(knots):
        knots = knots[np.lexsort(knots.T[::-1])]
        shown = ", ".join(str(tuple(int(i) for i in k[:-1]) + (int(k[-1]) + 1,)) for k in knots[:10])
        warnings.warn(
            f"retime: {len(knots)} knot(s) cannot be C1 (G1 factor not positive or unusable, next to an "
            "inadmissible or unsolved pair, or a factor too far from the ratio of the time steps): "
            f"(batch..., knot) {shown}{' ...' if len(knots) > 10 else ''}; the motion is C0 there "
            "(TimedMotion.c1). Tuning with the same times (jaxmotion.tune(..., times=times)) makes them C1.",
            stacklevel=2,
        )
    return timed


@jax.jit  # one program per shape
def _retime(motion: Motion, times: Array) -> TimedMotion:
    n = motion.num_segments + 1
    times = jnp.broadcast_to(times, motion.batch_shape + (n,))
    slopes, c1 = timing(motion, times)
    return TimedMotion(motion=motion, times=times, slopes=slopes, c1=c1)


@functools.partial(jax.jit, static_argnames="quantity")
def _evaluate(timed: TimedMotion, tau: Array, quantity: str) -> Array:
    """TimedMotion.<quantity>(tau), one program per quantity and shape. Position,
    quaternion and pose run their JAX programs, not the compiled kernel: the times' search
    and the time maps fuse with them."""
    t, rate, _ = timed._local(tau)

    def program(m: Motion, x: Array):
        return _frame_program(m.quat_control, m.numerator_control, m.origins, x, quantity)

    out = timed._per_batch(program if quantity in ("position", "quaternion", "pose") else getattr(Motion, quantity), t)
    return out * rate[..., None] if quantity in ("velocity", "angular_velocity") else out


def _time_derivative(timed: TimedMotion, tau: Array, quantity: str) -> Array:
    """d/dτ of TimedMotion.<quantity>(τ), elementwise in τ (each output depends on its own
    τ only), by forward-mode differentiation through the time map and the motion."""
    tau = jnp.asarray(tau, timed.times.dtype)
    return jax.jvp(lambda x: _evaluate(timed, x, quantity), (tau,), (jnp.ones_like(tau),))[1]


@jax.jit
def _knot_velocities(timed: TimedMotion) -> tuple[Array, Array]:
    h = timed._steps()
    start, end = segment_ends(timed.motion)
    a, b = timed.slopes[..., 0], timed.slopes[..., 1]
    left = end[..., :-1, :] * (b / h)[..., :-1, None]
    right = start[..., 1:, :] * (a / h)[..., 1:, None]
    return left, right
