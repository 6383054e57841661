"""Time maps of retimed motions and the rates at their knots (see :mod:`._retime`).

Shared by :func:`jaxmotion.retime` (which fits one rate per knot to the data's velocity)
and :func:`jaxmotion.tune` with ``times`` (which chooses the rates from the rotation and then
sets the position tangents so that the fit returns exactly those rates).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array

from . import _bernstein as bz
from ._motion import Motion, _angular_velocity, _pieces, _velocity
from ._quaternion import align_quaternions
from ._spline import velocity_estimates
from ._status import PairStatus

MAX_SLOPE = 8.0
"""Bound on the slopes φ_j'(0), φ_j'(1) of the time maps (and its inverse below): the
retimed motion never runs more than 8 times faster or slower at a knot than its knot
parameter scaled to the segment's duration."""


def knot_factors_of(motion: Motion) -> Array:
    """The G1 factor Λ_j at the interior knots j = 1..2m-1 (…, 2m-1), from the pair
    parameters: λ_1 of pair k at knot 2k+1, σ_0(k) / σ_2(k-1) at knot 2k."""
    lam = motion.lam1  # (..., m)
    even = motion.sigma0[..., 1:] / motion.sigma2[..., :-1]  # knots 2, 4, ..., 2m-2
    m = lam.shape[-1]
    out = jnp.zeros(lam.shape[:-1] + (2 * m - 1,), lam.dtype)
    out = out.at[..., 0::2].set(lam)
    return out.at[..., 1::2].set(even)


def may_be_c1(motion: Motion, factor: Array) -> Array:
    """Knots (…, 2m-1) where the G1 factor is a usable, positive ratio: both neighbouring
    pairs were solved (not the C0 fallback of DEGENERATE_SUBSPACE, not NONFINITE_INPUT,
    REPEATED_POSE or PADDING, whose parameters say nothing usable about the motion) and
    √ε <= Λ <= 1/√ε (beyond that the one-sided derivatives differ by more than the digits
    that define their ratio)."""
    solved = ~((motion.status == PairStatus.DEGENERATE_SUBSPACE) | (motion.status == PairStatus.NONFINITE_INPUT)
               | (motion.status == PairStatus.PADDING) | (motion.status == PairStatus.REPEATED_POSE))
    seg = jnp.repeat(solved, 2, axis=-1)  # (…, 2m): the pair of each segment
    both = seg[..., :-1] & seg[..., 1:]
    root_eps = float(jnp.finfo(factor.dtype).eps) ** 0.5
    usable = jnp.isfinite(factor) & (factor >= root_eps) & (factor <= 1.0 / root_eps)
    return both & usable


def time_map(u: Array, a: Array, b: Array) -> tuple[Array, Array]:
    """(φ(u), φ'(u)) of the rational quadratic map with end slopes a, b (module docstring);
    continued linearly outside [0, 1] (φ = a u below, 1 + b (u - 1) above)."""
    w = 0.5 * (a + b)
    wc = 0.5 * a
    x = jnp.where(u < 0, 0.0, jnp.where(u > 1, 1.0, u))  # not clip: its derivative is 1/2 at u = 0 and 1
    num = 2.0 * wc * x * (1.0 - x) + x * x
    den = 1.0 + 2.0 * (w - 1.0) * x * (1.0 - x)
    dnum = 2.0 * wc * (1.0 - 2.0 * x) + 2.0 * x
    dden = 2.0 * (w - 1.0) * (1.0 - 2.0 * x)
    phi = num / den
    dphi = (dnum * den - num * dden) / (den * den)
    phi = jnp.where(u < 0, a * u, jnp.where(u > 1, 1.0 + b * (u - 1.0), phi))
    dphi = jnp.where(u < 0, a, jnp.where(u > 1, b, dphi))
    return phi, dphi


def knot_poses(motion: Motion) -> tuple[Array, Array]:
    """The poses the motion passes at its knots: positions (…, 2m+1, 3) and unit,
    sign-aligned quaternions (…, 2m+1, 4), read from the control points."""
    qc, wc, cc = motion.quat_control, motion.numerator_control, motion.origins
    q = jnp.concatenate([qc[..., :, 0, :], qc[..., -1:, 2, :]], axis=-2)
    r = jnp.sum(q * q, axis=-1, keepdims=True)
    w = jnp.concatenate([wc[..., :, 0, :], wc[..., -1:, 4, :]], axis=-2)
    c = jnp.concatenate([cc, cc[..., -1:, :]], axis=-2)
    quat, _, _ = align_quaternions(q)
    return c + w / r, quat


def segment_ends(motion: Motion) -> tuple[Array, Array]:
    """Parametric velocities (v', ω) of every segment at its start and at its end: two
    arrays (…, 2m, 6)."""
    qc, wc = motion.quat_control, motion.numerator_control
    n = qc.shape[-3]
    seg = jnp.arange(n, dtype=jnp.int32)

    def at(s):
        q, dq, w, dw = _pieces(qc, wc, seg, jnp.full((n,), s, qc.dtype))
        return jnp.concatenate([_velocity(q, dq, w, dw), _angular_velocity(q, dq)], axis=-1)

    return at(0.0), at(1.0)


def _typical(x: Array) -> Array:
    """Median norm over the knots (axis -2) of x (…, n, d), broadcastable against x."""
    return jnp.median(jnp.linalg.norm(x, axis=-1), axis=-1)[..., None, None]


def data_velocities(times: Array, positions: Array, quaternions: Array) -> Array:
    """(V, Ω) at every pose (…, n, 6): spline velocity of the positions and angular velocity
    (fixed frame) of the unit, sign-aligned quaternions, in the units of ``times``."""
    velocity, dq = velocity_estimates(times, positions, quaternions)
    return jnp.concatenate([velocity, _angular_velocity(quaternions, dq)], axis=-1)


def metric_of(data: Array) -> Array:
    """Weights (…, 1, 6) of translation and rotation in the rate fit: 1 / (typical speed)^2
    of each, 0 for a part that does not move."""
    def inv_sq(x):
        s = _typical(x)
        return jnp.where(s > 0, 1.0 / jnp.where(s > 0, s * s, 1.0), 0.0)

    wv, ww = inv_sq(data[..., :3]), inv_sq(data[..., 3:])
    return jnp.concatenate([jnp.broadcast_to(wv, wv.shape[:-1] + (3,)), jnp.broadcast_to(ww, ww.shape[:-1] + (3,))],
                           axis=-1)


def fit_rate(x: Array, target: Array, metric: Array) -> Array:
    """The least-squares rate κ of κ x ≈ target in the metric (NaN where x is zero)."""
    num = jnp.sum(metric * x * target, axis=-1)
    den = jnp.sum(metric * x * x, axis=-1)
    return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), jnp.nan)


def knot_rates(rates: Array, factor: Array, may_c1: Array, h: Array, fallback: tuple[Array, Array]):
    """Slopes (…, 2m, 2) of the time maps and C1 (…, 2m-1) from wanted rates.

    ``rates (…, 2m+1)``: the wanted dt/dτ on the right of each knot (on the left at the last
    one); ``fallback``: the rates fitted to each side alone, (right of knots 0..2m-1, left of
    knots 1..2m), used where a knot cannot be C1. Rates that are not positive and finite
    become the step's own (1/h) and every rate is clipped into the slope range (module
    docstring)."""
    lo_s, hi_s = 1.0 / MAX_SLOPE, MAX_SLOPE
    right_own, left_own = fallback

    def own(rate, hh):  # a rate for one side alone, as a slope of that segment
        slope = rate * hh
        slope = jnp.where(jnp.isfinite(slope) & (slope > 0), slope, 1.0)
        return jnp.clip(slope, lo_s, hi_s)

    hl, hr = h[..., :-1], h[..., 1:]  # steps left and right of the interior knots
    f = jnp.where(may_c1, factor, 1.0)
    lo = jnp.maximum(lo_s / hr, lo_s / (f * hl))
    hi = jnp.minimum(hi_s / hr, hi_s / (f * hl))
    c1 = may_c1 & (lo <= hi)
    rate = rates[..., 1:-1]
    neutral = 1.0 / jnp.sqrt(hr * f * hl)  # splits the mismatch of Λ and the steps evenly
    rate = jnp.where(jnp.isfinite(rate) & (rate > 0), rate, neutral)
    rate = jnp.clip(rate, lo, jnp.maximum(lo, hi))
    start_inner = jnp.where(c1, rate * hr, own(right_own[..., 1:], hr))
    end_inner = jnp.where(c1, f * rate * hl, own(left_own[..., :-1], hl))
    start = jnp.concatenate([own(rates[..., :1], h[..., :1]), start_inner], axis=-1)
    end = jnp.concatenate([end_inner, own(rates[..., -1:], h[..., -1:])], axis=-1)
    return jnp.stack([start, end], axis=-1), c1


def timing(motion: Motion, times: Array) -> tuple[Array, Array]:
    """Slopes (…, 2m, 2) and C1 (…, 2m-1) of the time maps of ``motion`` through ``times``:
    one rate per knot fitted to the data's velocity (:func:`jaxmotion.retime`)."""
    h, valid = steps(times)
    positions, quaternions = knot_poses(motion)
    data = data_velocities(usable_times(times, valid), positions, quaternions)  # (…, n, 6)
    return _fitted_slopes(motion, h, valid, data, metric_of(data))


def _fitted_slopes(motion: Motion, h: Array, valid: Array, data: Array, metric) -> tuple[Array, Array]:
    """Slopes and C1 from the rates that fit the motion's velocity at each knot, κ X'(j±),
    to ``data (…, n, 6)`` in ``metric`` (weights of the six components)."""
    start, end = segment_ends(motion)  # (…, 2m, 6)
    right = fit_rate(start, data[..., :-1, :], metric)  # knots 0..2m-1, from the right
    left = fit_rate(end, data[..., 1:, :], metric)  # knots 1..2m, from the left
    rates = jnp.concatenate([right, left[..., -1:]], axis=-1)
    factor = knot_factors_of(motion)
    c1_able = may_be_c1(motion, factor) & valid[..., :-1] & valid[..., 1:]
    return knot_rates(rates, factor, c1_able, h, (right, left))


def steps(times: Array) -> tuple[Array, Array]:
    """Time steps h_j (…, 2m), 1 where not positive and finite, and where they are."""
    h = jnp.diff(times, axis=-1)
    valid = jnp.isfinite(h) & (h > 0)
    return jnp.where(valid, h, 1.0), valid


def usable_times(times: Array, valid: Array) -> Array:
    """``times``, replaced by 0, 1, 2, ... in rows with a bad step (only inside jit, where
    they cannot be rejected), so that the spline estimates stay finite."""
    good = jnp.all(valid, axis=-1, keepdims=True)
    return jnp.where(good, times, jnp.arange(times.shape[-1], dtype=times.dtype))


def rotation_timing(motion: Motion, times: Array, data: Array) -> tuple[Array, Array]:
    """Slopes and C1 of the time maps whose rates make the motion's angular velocity in time
    fit the data's at every knot (:func:`jaxmotion.tune` with ``times``). If the position
    tangents are then set by :func:`timed_tangents`, the fit of :func:`timing` (translation
    and rotation together) returns these same rates: with positions matched exactly, the
    rotation's own rate is the only fixed point of that fit."""
    h, valid = steps(times)
    rotation_only = jnp.broadcast_to(jnp.asarray([0.0, 0.0, 0.0, 1.0, 1.0, 1.0], data.dtype), data[..., :1, :].shape)
    return _fitted_slopes(motion, h, valid, data, rotation_only)


def timed_tangents(motion: Motion, times: Array, velocity: Array, slopes: Array, t_even: Array, t_mid: Array):
    """Position tangents (t_even (…, m+1, 3), t_mid (…, m, 3)) whose velocities in time,
    under the time maps of ``slopes``, equal ``velocity (…, 2m+1, 3)`` at every knot: from
    the right at even knots (from the left at the last), from the left at odd knots (the
    other side follows where the knot is C1). Pairs that are not admissible keep the
    tangents given."""
    h, _ = steps(times)
    a, b = slopes[..., 0], slopes[..., 1]
    ok = motion.admissible
    sigma0, sigma2 = motion.sigma0[..., None], motion.sigma2[..., None]
    first = velocity[..., 0:-1:2, :] * (h[..., 0::2] / a[..., 0::2])[..., None] / jnp.where(ok[..., None], sigma0, 1.0)
    last = velocity[..., -1:, :] * (h[..., -1:] / b[..., -1:])[..., None] / jnp.where(ok[..., -1:, None],
                                                                                        sigma2[..., -1:, :], 1.0)
    even = jnp.concatenate([jnp.where(ok[..., None], first, t_even[..., :-1, :]),
                            jnp.where(ok[..., -1:, None], last, t_even[..., -1:, :])], axis=-2)
    mid = jnp.where(ok[..., None], velocity[..., 1::2, :] * (h[..., 0::2] / b[..., 0::2])[..., None], t_mid)
    return even, mid


def midpoint_offsets(motion: Motion, times: Array, positions: Array, velocity: Array, slopes: Array) -> Array:
    """Offsets (…, 2m, 3) of the middle numerator control point W_2 of every segment that
    put the motion, at the middle of the segment in time, where the cubic Hermite
    interpolant of the positions and ``velocity`` is there (the C2 cubic spline itself when
    ``velocity`` is its derivative). W_2 changes neither the ends nor their derivatives.
    Zero on the segments of pairs that are not admissible."""
    h, _ = steps(times)
    a, b = slopes[..., 0], slopes[..., 1]
    s, _ = time_map(jnp.full_like(a, 0.5), a, b)  # (…, 2m): the knot parameter at the time midpoint
    # relative to each segment's origin (its first position), from the steps alone
    target = 0.5 * jnp.diff(positions, axis=-2) + (h[..., None] / 8.0) * (
        velocity[..., :-1, :] - velocity[..., 1:, :])
    q = bz.evaluate(motion.quat_control, s)
    w = bz.evaluate(motion.numerator_control, s)
    r = jnp.sum(q * q, axis=-1, keepdims=True)
    b2 = (6.0 * s * s * (1.0 - s) * (1.0 - s))[..., None]
    offsets = (target * r - w) / b2
    ok = jnp.repeat(motion.admissible, 2, axis=-1)[..., None]
    return jnp.where(ok & jnp.isfinite(offsets), offsets, 0.0)
