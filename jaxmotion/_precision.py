"""What accuracy a float dtype can give at a given sampling step, and the float32 warnings.

The rotation step solves a system whose condition grows like h^-3 (docs/theory.md, §7), h the
quaternion chord between neighbouring poses, |Q_{j+1} - Q_j| (half the rotation angle per
knot for small steps). Measured against a 50-digit solution (``benchmarks/precision.py``,
smooth motions, h_q from 0.9 down to 0.009), the median relative error of the pair
parameters (ρ1, σ0, σ2, λ1) is ``ERROR_CONSTANT * eps * h_q^-ERROR_EXPONENT`` in float32
and float64 alike, the 95th percentile 10-20x that (docs/guides/precision.md).
"""

from __future__ import annotations

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ._quaternion import normalized
from ._small import dot

ERROR_CONSTANT = 65.0
ERROR_EXPONENT = 2.4
"""Fit of the median relative parameter error, C eps h_q^-p with p = 2.4 (both dtypes), on
smooth synthetic motions. Out of sample the measured median is 0.3-2.9x the law at h_q
0.1-0.34 (float32) and 0.01-0.2 (float64), up to 14x at h_q 0.5-1, and 2e3-2.5e5x below it
on the bundled TUM recording (docs/guides/precision.md)."""

FLOAT32_WARN_ERROR = 1e-3
"""float32 inputs get a PrecisionWarning where a pair's predicted error passes this: at
h_q < 0.13. Measured there: h_q = 0.1 gives median error 2.3e-3 and 2% of admissibility
decisions wrong, h_q = 0.04 59% wrong; at h_q 0.31-0.40 up to 1% of pairs differ."""


class PrecisionWarning(UserWarning):
    """The dtype cannot deliver the pair parameters at this sampling density, the steps of
    positions this far from the origin, or (``retime``) the timestamps' steps.

    A ``UserWarning`` subclass, issued with concrete inputs by :func:`jaxmotion.interpolate`
    and :func:`jaxmotion.tune` for float32 data where a pair rotates too little per pose
    (quaternion step below about 0.13, predicted parameter error above 1e-3) or where
    positions lie more than about 8389 of their steps from the origin; by
    :func:`jaxmotion.retime` and ``tune(..., times=...)`` where rounding float64 times to
    float32 changes a time step by more than 1e-3; and by :func:`jaxmotion.read_motion` for
    a float64 file read with ``jax_enable_x64`` off. Filter it with
    ``warnings.filterwarnings("ignore", category=jaxmotion.PrecisionWarning)``.
    """


def precision_estimate(step, dtype) -> np.ndarray:
    """Predicted median relative error of the pair parameters for quaternion steps ``step``
    (|Q_{j+1} - Q_j| of unit, sign-aligned quaternions, about half the rotation angle per
    pose in radians; any shape) computed in ``dtype`` (a NumPy or JAX float dtype, or its
    name): ``65 eps(dtype) step^-2.4``, a fit on smooth motions against a high-precision
    solution; the 95th percentile is 10-20 times as large (docs/guides/precision.md).
    Returns a float64 NumPy array of ``step``'s shape (not traceable).

    Raises:
        ValueError: if ``dtype`` is not a floating-point dtype, or ``step`` cannot be
            converted to a float64 array.
    """
    eps = float(np.finfo(dtype).eps)
    step = np.asarray(step, dtype=np.float64)
    return ERROR_CONSTANT * eps / np.maximum(step, 1e-100) ** ERROR_EXPONENT


_FLOAT32_WARN_STEP = (ERROR_CONSTANT * float(np.finfo(np.float32).eps) / FLOAT32_WARN_ERROR) ** (1 / ERROR_EXPONENT)
"""The quaternion step below which a float32 pair's predicted error passes FLOAT32_WARN_ERROR (0.13)."""


def _aligned_chord(u: Array, v: Array) -> Array:
    """|v - f u| of unit quaternions, f = ±1 the sign that aligns v with u: the aligned chord
    without the running sign (|s_{j+1} q_{j+1} - s_j q_j| = |q_{j+1} - f q_j|, f = s_j s_{j+1})."""
    flip = jnp.where(dot(u, v, keepdims=True) < 0, -1.0, 1.0).astype(u.dtype)
    d = v - flip * u
    return jnp.sqrt(dot(d, d))


@jax.jit
def _float32_steps(quat: Array) -> tuple[Array, Array, Array]:
    """(pairs that warn, the smallest rotating pair step, its flat index) of ``quat (..., n,
    4)`` once normalised and sign-aligned; a pair's step is the mean of its two chords, and
    it rotates where one chord passes 64 eps (pairs with a NaN row are left out). One fused
    reduction, so that only three numbers are written: in NumPy on the aligned quaternions
    it took 11 of the 19 ms of a 10^5-pair float32 construction. Computed per pair, from its
    three poses (2.0 ms at 10^5 pairs, against 3.2-6.3 ms from the chords of all neighbours,
    whose strided halves XLA did not fuse)."""
    first, mid, last = (normalized(q)[0] for q in (quat[..., 0:-2:2, :], quat[..., 1::2, :], quat[..., 2::2, :]))
    a, b = _aligned_chord(first, mid), _aligned_chord(mid, last)
    step = 0.5 * (a + b)
    rotating = jnp.maximum(a, b) > 64 * float(np.finfo(np.float32).eps)
    step = jnp.where(rotating & ~jnp.isnan(step), step, jnp.inf).reshape(-1)
    worst = jnp.argmin(step)
    return jnp.sum(step < _FLOAT32_WARN_STEP), step[worst], worst


def _position_rounding(pos: Array) -> tuple[Array, Array, Array]:
    """(relative rounding, step, distance) per pair of ``pos (..., n, 3)``, each (..., m): a
    pair's step is the mean of its two chords, its distance the largest |C| of its three
    poses, and float32 rounds the steps by ``eps * distance / step`` relative (0 for pairs
    with a NaN row, or that do not move)."""
    eps = float(np.finfo(np.float32).eps)
    a, b, c = pos[..., 0:-2:2, :], pos[..., 1::2, :], pos[..., 2::2, :]
    da, db = b - a, c - b
    step = 0.5 * (jnp.sqrt(dot(da, da)) + jnp.sqrt(dot(db, db)))
    dist = jnp.sqrt(jnp.maximum(jnp.maximum(dot(a, a), dot(b, b)), dot(c, c)))
    moving = (step > 0) & jnp.isfinite(step) & jnp.isfinite(dist)
    return jnp.where(moving, eps * dist / jnp.where(moving, step, 1.0), 0.0), step, dist


_largest_position_rounding = jax.jit(lambda pos: jnp.max(_position_rounding(pos)[0]))
"""One fused reduction (0.4 ms at 10^5 float32 pairs; with the count and the worst pair's
index, below, 1.2 ms), so the details are computed only where the warning is due."""


@jax.jit
def _float32_position_steps(pos: Array) -> tuple[Array, Array, Array, Array, Array]:
    """(pairs that warn, the worst pair's relative rounding, its step, its distance, its
    flat index) of ``pos (..., n, 3)`` (:func:`_position_rounding`)."""
    rel, step, dist = (x.reshape(-1) for x in _position_rounding(pos))
    worst = jnp.argmax(rel)
    return jnp.sum(rel > FLOAT32_WARN_ERROR), rel[worst], step[worst], dist[worst], worst


_FLOAT32_WARN_DISTANCE = FLOAT32_WARN_ERROR / float(np.finfo(np.float32).eps)
"""Distance from the origin, in steps, past which float32 rounds a step by FLOAT32_WARN_ERROR (8389)."""


def warn_float32_positions(pos: Array, stacklevel: int = 3) -> None:
    """PrecisionWarning when float32 positions lie so far from the origin, for their steps,
    that float32's rounding changes a pair's steps by more than FLOAT32_WARN_ERROR
    (relative; eps·|C|/|ΔC| > 1e-3, i.e. |C| > 8389 |ΔC|): UTM or ECEF coordinates in
    metres, say, where float32 resolves 0.5 m. ``pos (..., n, 3)`` (n odd; NaN rows and
    pairs that do not move are not counted). The remedy is an origin near the data."""
    pairs = pos.shape[:-2] + ((pos.shape[-2] - 1) // 2,)
    if math.prod(pairs) == 0 or not float(_largest_position_rounding(pos)) > FLOAT32_WARN_ERROR:
        return
    count, rel, step, dist, worst = (np.asarray(x) for x in _float32_position_steps(pos))
    if count:
        worst = np.unravel_index(int(worst), pairs)
        warnings.warn(
            f"float32: {int(count)} of {math.prod(pairs)} pairs move too little per pose for float32 at their "
            f"distance from the origin (worst: pair {tuple(int(i) for i in worst)}, step {float(step):.2g} at "
            f"distance {float(dist):.2g}: rounding changes its steps by {float(rel):.1g}, relative; float32 "
            f"delivers {FLOAT32_WARN_ERROR:g} up to a distance of {_FLOAT32_WARN_DISTANCE:.0f} steps). "
            "Subtract an origin near the data first (positions - positions[..., :1, :], added back to "
            "evaluated positions), or use float64; docs/guides/precision.md",
            PrecisionWarning,
            stacklevel=stacklevel,
        )


def warn_float32(quat: Array, stacklevel: int = 3) -> None:
    """PrecisionWarning when float32 data have a pair whose rotation step is too small for
    float32 (predicted error above FLOAT32_WARN_ERROR). ``quat (..., n, 4)``: the
    quaternions as given (n odd; they are normalised and sign-aligned here; rows of NaN,
    from missing data, are not counted). Pairs that do not rotate (both chords below 64
    eps: the constant-orientation closed form) are not counted either."""
    pairs = quat.shape[:-2] + ((quat.shape[-2] - 1) // 2,)
    if math.prod(pairs) == 0:
        return
    count, step, worst = (np.asarray(x) for x in _float32_steps(quat))
    if count:
        worst = np.unravel_index(int(worst), pairs)
        predicted = float(precision_estimate(step, np.float32))
        warnings.warn(
            f"float32: {int(count)} of {math.prod(pairs)} pairs rotate too little per pose for float32 (worst: pair "
            f"{tuple(int(i) for i in worst)}, quaternion step {float(step):.2g}, predicted relative error of "
            f"its parameters {predicted:.1g}; float32 delivers 1e-3 down to a step of 0.13). Use float64 "
            "(jax.config.update('jax_enable_x64', True) and float64 inputs); docs/guides/precision.md",
            PrecisionWarning,
            stacklevel=stacklevel,
        )
