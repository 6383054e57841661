"""retime: a C1 motion in physical time through timestamped poses, by Möbius maps.

The motion of :func:`interpolate` is G1 in its knot parameter t: at an interior knot the
one-sided derivatives of the image X = (v, R) satisfy X'(j+) = Λ_j X'(j-), with one factor
Λ_j for rotation and translation (Λ = λ_1 at odd knots, σ_0 / σ_2 of the neighbouring pairs
at even knots). Segment j is reparametrised by the Möbius map

    s = φ_j(u) = c_j u / (c_j u + 1 - u),   u = (τ - τ_j) / h_j ∈ [0, 1],  h_j = τ_{j+1} - τ_j,

(φ_j(0) = 0, φ_j(1) = 1, φ_j'(0) = c_j, φ_j'(1) = 1 / c_j, increasing for c_j > 0). With
a = √c_j, b = 1/√c_j, B_i^n(φ(u)) = B_i^n(u) a^i b^(n-i) / D(u)^n for D = a u + b (1 - u), so
the quadratic quaternion piece becomes q̃(u) = Σ q_i e^{(i-1) ℓ_j} B_i^2(u) (ℓ_j = log c_j)
up to the scalar D², which the rotation ignores, and v = w / |q|² becomes w̃ / |q̃|² with
w̃_i = w_i e^{(i-2) ℓ_j}: the retimed motion is again rational of degree four, on the same
segments, and :attr:`TimedMotion.motion` holds its control points.

Derivatives in τ are (1/h_j) d/du, so C1 at knot j+1 is

    1 / (c_j h_j) = Λ_{j+1} c_{j+1} / h_{j+1},   i.e.  ℓ_{j+1} = log h_{j+1} − log h_j − log Λ_{j+1} − ℓ_j.

The chain leaves one free parameter, ℓ_0. It is chosen to keep the maps as close to the
identity as possible: ℓ_j = d_j + (−1)^j x with d_j the chain from ℓ_0 = 0, and x minimising
Σ ℓ_j² (x = −mean((−1)^j d_j)). Where Λ_{j+1} is not positive (an inadmissible pair), not
a usable ratio (outside [√ε, 1/√ε]) or comes from a pair that was not solved (the C0
fallback of degenerate data), or where the chain, counted from its start, would reach
|ℓ| > 6 (:data:`MAX_LOG_SPEED_STEP`), no C1 chain crosses knot j+1: the chain restarts there (C0
kept, the knot reported in :attr:`TimedMotion.c1`), each piece with its own free parameter
chosen the same way.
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

from ._motion import (
    Motion,
    _angular_velocity,
    _as_array,
    _frame_program,
    _knot_pieces,
    _velocity,
    pytree_method,
)
from ._precision import PrecisionWarning
from ._status import PairStatus
from ._validate import as_float_array, check_motion, first_hit, host_blocks, is_concrete


def knot_factors(motion: Motion) -> Float[Array, "*batch knots"]:
    """The G1 factor Λ_j at the interior knots j = 1..2m-1, from the pair parameters:
    λ_1 of pair k at knot 2k+1, σ_0(k) / σ_2(k-1) at knot 2k."""
    check_motion(motion)
    lam = motion.lam1  # (..., m)
    even = motion.sigma0[..., 1:] / motion.sigma2[..., :-1]  # knots 2, 4, ..., 2m-2
    m = lam.shape[-1]
    out = jnp.zeros(lam.shape[:-1] + (2 * m - 1,), lam.dtype)
    out = out.at[..., 0::2].set(lam)
    return out.at[..., 1::2].set(even)


def _chain_may_cross(motion: Motion, factor: Array) -> Array:
    """Knots (…, 2m-1) where the G1 factor is a usable, positive ratio: both neighbouring
    pairs were solved (not the C0 fallback of DEGENERATE_SUBSPACE, not NONFINITE_INPUT,
    REPEATED_POSE or PADDING, whose parameters say nothing usable about the motion) and
    √ε <= Λ <= 1/√ε (beyond that the one-sided derivatives differ by more than the digits
    that define their ratio: measured on the full TUM file, factors of 1e11-1e13 left
    velocity jumps of 0.7-48 relative)."""
    solved = ~((motion.status == PairStatus.DEGENERATE_SUBSPACE) | (motion.status == PairStatus.NONFINITE_INPUT)
               | (motion.status == PairStatus.PADDING) | (motion.status == PairStatus.REPEATED_POSE))
    seg = jnp.repeat(solved, 2, axis=-1)  # (…, 2m): the pair of each segment
    both = seg[..., :-1] & seg[..., 1:]
    root_eps = float(jnp.finfo(factor.dtype).eps) ** 0.5
    usable = jnp.isfinite(factor) & (factor >= root_eps) & (factor <= 1.0 / root_eps)
    return both & usable


MAX_LOG_SPEED_STEP = 6.0
"""A chain restarts (C0) where, counted from the start of its piece, |log c_j| would exceed
this: e^6 ≈ 400 between the two ends of a segment. Farther, the scaled control points lose
the digits of the velocity match (measured on the full TUM file: |log c| of 13-17 left
relative velocity jumps of 5e-9 to 1e-6 at knots that were C1 on paper)."""


def _chain(log_h: Array, log_factor: Array, ok: Array) -> tuple[Array, Array]:
    """ℓ_j (…, 2m) from log h_j (…, 2m), log Λ at interior knots (…, 2m-1) and whether the
    chain may cross each knot (…, 2m-1); one least-squares free parameter per piece. Returns
    ℓ and where the chain did cross (restarts also where |ℓ| would exceed the bound)."""

    bound = MAX_LOG_SPEED_STEP

    def step(prev, x):
        lh_prev, lh, lf, cross = x
        nxt = lh - lh_prev - lf - prev
        cross = cross & (jnp.abs(nxt) <= bound)  # else restart: the maps would lose the digits
        nxt = jnp.where(cross, nxt, 0.0)
        return nxt, (nxt, cross)

    moved = [jnp.moveaxis(a, -1, 0) for a in (log_h[..., :-1], log_h[..., 1:], log_factor, ok)]
    first = jnp.zeros(log_h.shape[:-1], log_h.dtype)
    _, (rest, crossed) = jax.lax.scan(step, first, tuple(moved))
    ok = jnp.moveaxis(crossed, 0, -1)
    d = jnp.concatenate([first[None], rest], axis=0)  # (2m, ...)
    # start of the piece of each segment and the alternating sign relative to it
    restart = jnp.concatenate([jnp.ones_like(ok[..., :1]), ~ok], axis=-1)  # (..., 2m)
    j = jnp.broadcast_to(jnp.arange(log_h.shape[-1]), restart.shape)
    start = jax.lax.cummax(jnp.where(restart, j, 0), axis=restart.ndim - 1)
    sign = jnp.where((j - start) % 2 == 0, 1.0, -1.0).astype(log_h.dtype)
    d = jnp.moveaxis(d, 0, -1)
    # per piece: the sum of sign * d and the count, by cumulative sums between its ends
    axis = d.ndim - 1
    last = jnp.concatenate([restart[..., 1:], jnp.ones_like(restart[..., :1])], axis=-1)  # piece ends at j
    end = jax.lax.cummin(jnp.where(last, j, log_h.shape[-1]), axis=axis, reverse=True)
    csum = jnp.cumsum(sign * d, axis=-1)
    before = jnp.where(start > 0, jnp.take_along_axis(csum, jnp.maximum(start - 1, 0), axis=-1), 0.0)
    total = jnp.take_along_axis(csum, end, axis=-1) - before
    x = -total / (end - start + 1).astype(d.dtype)
    return d + sign * x, ok


def _retimed_controls(motion: Motion, ell: Array) -> Motion:
    """Control points of the Möbius-reparametrised segments (module docstring); the tuning
    report, if any, is not carried over."""
    e = ell[..., None, None]
    lead = (1,) * ell.ndim
    quat = motion.quat_control * jnp.exp(jnp.arange(-1.0, 2.0, dtype=ell.dtype).reshape(lead + (3, 1)) * e)
    num = motion.numerator_control * jnp.exp(jnp.arange(-2.0, 3.0, dtype=ell.dtype).reshape(lead + (5, 1)) * e)
    return dataclasses.replace(motion, quat_control=quat, numerator_control=num, tuning=None)


class TimedMotion(eqx.Module):
    """A motion evaluated by physical time τ, C1 at every knot where :attr:`c1` holds.

    - ``motion``: the retimed rational motion of degree four (same Motion type): segment j
      of it is parametrised by u = (τ - τ_j) / h_j, i.e. evaluated at t = j + u; its
      ``quat_control`` and ``numerator_control`` are the exact control points.
    - ``times (*batch, 2m+1)``: the pose timestamps τ_j (strictly increasing).
    - ``log_speed (*batch, 2m)``: ℓ_j = log φ_j'(0) of each segment's Möbius map (0: none).
    - ``c1 (*batch, 2m-1)``: C1 at the interior knot (False: only C0, a non-positive or
      non-finite G1 factor from an inadmissible pair, or bad times inside jit).

    Evaluation takes τ of any shape (seconds, or whatever unit ``times`` is in; outside
    [τ_0, τ_2m] the end segments are extrapolated) and returns ``(*batch, *τ.shape, ...)``.
    Velocities are per unit of τ.
    """

    motion: Motion
    times: Float[Array, "*batch n"]
    log_speed: Float[Array, "*batch segments"]
    c1: Bool[Array, "*batch knots"]

    @property
    def valid_times(self) -> Bool[Array, "*batch segments"]:
        """h_j > 0 and finite (False only inside jit, where :func:`retime` cannot raise;
        such a segment is evaluated with h_j = 1)."""
        h = jnp.diff(self.times, axis=-1)
        return jnp.isfinite(h) & (h > 0)

    @property
    def num_segments(self) -> int:
        return self.motion.num_segments

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.motion.batch_shape

    def _steps(self) -> Array:
        h = jnp.diff(self.times, axis=-1)
        return jnp.where(self.valid_times, h, 1.0)

    def _local(self, tau: ArrayLike) -> tuple[Array, Array, Array]:
        """(knot parameter t = j + u of the retimed motion, step h_j, segment j), each
        (*batch, *τ.shape). Memory O(batch · (n + τ.size)): the knot times are searched
        and gathered per batch row, never broadcast against τ."""
        tau = jnp.asarray(tau, dtype=self.times.dtype)
        n = self.times.shape[-1]
        times = self.times.reshape(-1, n)  # (B, n)
        steps = self._steps().reshape(-1, n - 1)
        flat = tau.reshape(-1)  # (T,)
        inner = times[:, 1:-1]
        if inner.shape[-1] <= 32:  # few knots: count them, in one fused pass (XLA CPU stops fusing it near 64)
            j = jnp.sum(inner[:, None, :] <= flat[None, :, None], axis=-1)
        else:
            j = jax.vmap(lambda row: jnp.searchsorted(row, flat, side="right"))(inner)
        start = jnp.take_along_axis(times, j, axis=-1)
        h = jnp.take_along_axis(steps, j, axis=-1)
        shape = self.batch_shape + tau.shape
        return (j + (flat[None, :] - start) / h).reshape(shape), h.reshape(shape), j.reshape(shape)

    def _per_batch(self, fn, t: Array):
        """fn(motion, t) with a different t (*t) for every batch element."""

        def go(motion, tt, depth):
            if depth == 0:
                return fn(motion, tt)
            return jax.vmap(lambda m, x: go(m, x, depth - 1))(motion, tt)

        return go(self.motion, t, len(self.batch_shape))

    @pytree_method
    def position(self, tau: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Position v(τ) of the origin of the moving frame."""
        return _evaluate(self, _as_array(tau), "position")

    @pytree_method
    def quaternion(self, tau: ArrayLike) -> Float[Array, "*batch *t 4"]:
        """Unit quaternion (scalar first) at time(s) τ."""
        return _evaluate(self, _as_array(tau), "quaternion")

    @pytree_method
    def pose(self, tau: ArrayLike) -> tuple[Float[Array, "*batch *t 3"], Float[Array, "*batch *t 4"]]:
        """``(position(τ), quaternion(τ))`` in one pass."""
        return _evaluate(self, _as_array(tau), "pose")

    @pytree_method
    def rotation(self, tau: ArrayLike) -> Float[Array, "*batch *t 3 3"]:
        """Rotation matrix R(τ)."""
        return _evaluate(self, _as_array(tau), "rotation")

    @pytree_method
    def velocity(self, tau: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Linear velocity dv/dτ of the origin, per unit of τ."""
        return _evaluate(self, _as_array(tau), "velocity")

    @pytree_method
    def angular_velocity(self, tau: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Angular velocity ω(τ) in the fixed (world) frame, per unit of τ."""
        return _evaluate(self, _as_array(tau), "angular_velocity")

    @pytree_method
    def knot_velocities(self) -> tuple[Float[Array, "*batch knots 6"], Float[Array, "*batch knots 6"]]:
        """(v', ω) per unit τ at the interior knots from the left and from the right: two
        arrays ``(*batch, 2m-1, 6)``; equal where :attr:`c1` holds."""
        return _knot_velocities(self)


def _check_times(times: Array, n: int) -> None:
    if times.shape[-1] != n:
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
    """The motion through pose j at time ``times[..., j]``, C1 in time (module docstring).

    **Arguments:** a :class:`Motion` (batch shape ``*batch``) and ``times (*batch, 2m+1)``,
    strictly increasing (checked eagerly: ``ValueError`` naming the index). ``warn``: with
    concrete inputs, warn when some knot can only be C0 (see :attr:`TimedMotion.c1`).

    **Returns:** a :class:`TimedMotion`. Traceable under jit, vmap and grad (through the
    motion's control points and the times).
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
            "inadmissible or unsolved pair, or a Möbius chain past |log c| = 6): "
            f"(batch..., knot) {shown}{' ...' if len(knots) > 10 else ''}; the motion is C0 there "
            "(TimedMotion.c1). Next to inadmissible pairs, tuning (jaxmotion.tune) makes them C1; a chain past the "
            "bound needs more even time steps or G1 factors closer to the step ratios (README 'Time').",
            stacklevel=2,
        )
    return timed


@jax.jit  # one program per shape (eagerly, the scan and ~60 small ops were dispatched one by one)
def _retime(motion: Motion, times: Array) -> TimedMotion:
    n = motion.num_segments + 1
    times = jnp.broadcast_to(times, motion.batch_shape + (n,))
    h = jnp.diff(times, axis=-1)
    valid = jnp.isfinite(h) & (h > 0)
    h_safe = jnp.where(valid, h, 1.0)
    factor = knot_factors(motion)
    ok = _chain_may_cross(motion, factor) & valid[..., :-1] & valid[..., 1:]
    log_factor = jnp.log(jnp.where(ok, factor, 1.0))
    ell, ok = _chain(jnp.log(h_safe), log_factor, ok)
    return TimedMotion(motion=_retimed_controls(motion, ell), times=times, log_speed=ell, c1=ok)


@functools.partial(jax.jit, static_argnames="quantity")
def _evaluate(timed: TimedMotion, tau: Array, quantity: str) -> Array:
    """TimedMotion.<quantity>(tau), one program per quantity and shape. Position,
    quaternion and pose run their JAX programs, not the compiled kernel: the times' search
    fuses with them, while the kernel's custom call would take its parameters from memory
    (at 10^6 times on one motion of 2000 segments, pose: 48 ms as a JAX program, 58 ms with
    the kernel; `/tmp` script, 2026-12-20)."""
    t, h, _ = timed._local(tau)
    def program(m: Motion, x: Array):
        return _frame_program(m.quat_control, m.numerator_control, x, quantity)

    out = timed._per_batch(program if quantity in ("position", "quaternion", "pose") else getattr(Motion, quantity), t)
    return out / h[..., None] if quantity in ("velocity", "angular_velocity") else out


@jax.jit
def _knot_velocities(timed: TimedMotion) -> tuple[Array, Array]:
    h = timed._steps()
    left, right = _knot_pieces(timed.motion.quat_control, timed.motion.numerator_control)

    def side(pieces, hh):
        q, dq, w, dw = pieces
        return jnp.concatenate([_velocity(q, dq, w, dw), _angular_velocity(q, dq)], axis=-1) / hh[..., None]

    return side(left, h[..., :-1]), side(right, h[..., 1:])
