"""Velocities of timestamped samples: derivatives of the C2 cubic spline through them.

The time-aware parts of jaxmotion (:func:`jaxmotion.retime`, :func:`jaxmotion.tune` with
``times``) need the data's velocity at every pose, in physical time. They take it from the
interpolating cubic spline with not-a-knot ends (the one ``scipy.interpolate.CubicSpline``
builds by default): its knot derivatives solve one tridiagonal system, are O(h^3) accurate
on smooth data with any (non-uniform) time steps, and, unlike a local difference rule, do
not let a single noisy step set the speed at a knot.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float


def spline_derivatives(
    times: Float[Array, "*batch n"], values: Float[Array, "*batch n d"]
) -> Float[Array, "*batch n d"]:
    """dy/dτ at the samples of the not-a-knot C2 cubic spline through ``values`` at ``times``.

    **Arguments:** ``times (*batch, n)`` strictly increasing (n >= 3) and ``values (*batch,
    n, d)``. For n = 3 the spline is the parabola through the three samples (as scipy's).

    **Returns:** ``(*batch, n, d)``, equal to ``CubicSpline(times, values)(times, 1)`` to
    rounding. Differentiable in both arguments.
    """
    n = values.shape[-2]
    if n < 3:
        raise ValueError(f"values: expected at least 3 samples along axis -2, got shape {values.shape}")
    times = jnp.broadcast_to(times, values.shape[:-1])
    h = jnp.diff(times, axis=-1)[..., None]  # (..., n-1, 1)
    slope = jnp.diff(values, axis=-2) / h  # (..., n-1, d)
    if n == 3:  # the parabola: Bessel's rule is exact for it
        h0, h1 = h[..., 0:1, :], h[..., 1:2, :]
        s0, s1 = slope[..., 0:1, :], slope[..., 1:2, :]
        mid = (h1 * s0 + h0 * s1) / (h0 + h1)
        return jnp.concatenate([2.0 * s0 - mid, mid, 2.0 * s1 - mid], axis=-2)
    hl, hr = h[..., :-1, :], h[..., 1:, :]  # steps left and right of the interior samples
    # Interior rows: h_j m_{j-1} + 2 (h_{j-1} + h_j) m_j + h_{j-1} m_{j+1} = 3 (h_j Δ_{j-1} + h_{j-1} Δ_j).
    rhs_mid = 3.0 * (hr * slope[..., :-1, :] + hl * slope[..., 1:, :])
    # Not-a-knot ends (the third derivative continuous at the second and last-but-one sample),
    # eliminated down to two unknowns per row as scipy does.
    h0, h1 = h[..., 0:1, :], h[..., 1:2, :]
    d0 = h0 + h1
    rhs_0 = ((h0 + 2.0 * d0) * h1 * slope[..., 0:1, :] + h0 * h0 * slope[..., 1:2, :]) / d0
    ha, hb = h[..., -2:-1, :], h[..., -1:, :]
    d1 = ha + hb
    rhs_n = (hb * hb * slope[..., -2:-1, :] + (2.0 * d1 + hb) * ha * slope[..., -1:, :]) / d1
    rhs = jnp.concatenate([rhs_0, rhs_mid, rhs_n], axis=-2)
    zero = jnp.zeros_like(h0)
    diag = jnp.concatenate([h1, 2.0 * (hl + hr), ha], axis=-2)[..., 0]
    upper = jnp.concatenate([d0, hl, zero], axis=-2)[..., 0]  # row j: coefficient of m_{j+1}
    lower = jnp.concatenate([zero, hr, d1], axis=-2)[..., 0]  # row j: coefficient of m_{j-1}
    return lax.linalg.tridiagonal_solve(lower, diag, upper, rhs)


def velocity_estimates(
    times: Float[Array, "*batch n"], positions: Float[Array, "*batch n 3"], quaternions: Float[Array, "*batch n 4"]
) -> tuple[Float[Array, "*batch n 3"], Float[Array, "*batch n 4"]]:
    """``(dC/dτ, dQ/dτ)`` at every pose: spline derivatives of the positions and of the
    sign-aligned unit quaternions' four components, the latter projected onto the tangent
    space of S^3 at Q_j (so that it is a rotation's derivative). ``quaternions`` must be
    unit and sign-aligned (Q_{j-1}·Q_j > 0)."""
    velocity = spline_derivatives(times, positions)
    dq = spline_derivatives(times, quaternions)
    dq = dq - jnp.sum(dq * quaternions, axis=-1, keepdims=True) * quaternions
    return velocity, dq
