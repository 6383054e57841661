"""What accuracy a float dtype can give at a given sampling step, and the float32 warning.

The rotation step solves a system whose condition grows like h^-3 (NOTES), h the
quaternion chord between neighbouring poses, |Q_{j+1} - Q_j| (half the rotation angle per
knot for small steps). Measured against a 50-digit solution (``benchmarks/precision.py``,
smooth motions, h_q from 0.9 down to 0.009), the median relative error of the pair
parameters (ρ1, σ0, σ2, λ1) is ``ERROR_CONSTANT * eps * h_q^-ERROR_EXPONENT`` in float32
and float64 alike, the 95th percentile 10-20x that (README, "Precision").
"""

from __future__ import annotations

import warnings

import numpy as np

ERROR_CONSTANT = 65.0
ERROR_EXPONENT = 2.4
"""Fit of the median relative parameter error, C eps h_q^-p (both dtypes, K = 53-85 over
the measured range with p = 2.4)."""

FLOAT32_WARN_ERROR = 1e-3
"""float32 inputs get a PrecisionWarning where a pair's predicted error passes this: at
h_q < 0.13. Measured there: h_q = 0.1 gives median error 2.3e-3 and 2% of admissibility
decisions wrong, h_q = 0.04 59% wrong; at h_q >= 0.23 none."""


class PrecisionWarning(UserWarning):
    """The dtype cannot deliver the pair parameters at this sampling density."""


def precision_estimate(step, dtype) -> np.ndarray:
    """Predicted median relative error of the pair parameters for quaternion steps ``step``
    (|Q_{j+1} - Q_j| of unit, sign-aligned quaternions, any shape) computed in ``dtype``:
    ``65 eps(dtype) step^-2.4`` (module docstring). A NumPy array of ``step``'s shape."""
    eps = float(np.finfo(dtype).eps)
    step = np.asarray(step, dtype=np.float64)
    return ERROR_CONSTANT * eps / np.maximum(step, 1e-100) ** ERROR_EXPONENT


def warn_float32(unit: np.ndarray, stacklevel: int = 3) -> None:
    """PrecisionWarning when float32 data have a pair whose rotation step is too small for
    float32. ``unit (..., n, 4)``: the unit, sign-aligned quaternions (n odd; rows of NaN,
    from missing data, are not counted). Pairs that do not rotate (both chords below
    64 eps: the constant-orientation closed form) are not counted either."""
    q = np.asarray(unit, np.float64)
    chord = np.linalg.norm(q[..., 1:, :] - q[..., :-1, :], axis=-1)
    pair_step = 0.5 * (chord[..., 0::2] + chord[..., 1::2])  # (..., m)
    rotating = np.maximum(chord[..., 0::2], chord[..., 1::2]) > 64 * float(np.finfo(np.float32).eps)
    predicted = np.where(rotating, precision_estimate(pair_step, np.float32), 0.0)
    bad = predicted > FLOAT32_WARN_ERROR
    if bad.any():
        worst = np.unravel_index(np.argmax(predicted), predicted.shape)
        warnings.warn(
            f"float32: {int(bad.sum())} of {bad.size} pairs rotate too little per pose for float32 (worst: pair "
            f"{tuple(int(i) for i in worst)}, quaternion step {pair_step[worst]:.2g}, predicted relative error of "
            f"its parameters {predicted[worst]:.1g}; float32 delivers 1e-3 down to a step of 0.13). Use float64 "
            "(jax.config.update('jax_enable_x64', True) and float64 inputs); README, 'Precision'",
            PrecisionWarning,
            stacklevel=stacklevel,
        )
