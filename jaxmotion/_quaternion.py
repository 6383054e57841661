"""Quaternions as arrays ``(..., 4)``, scalar first ``(w, x, y, z)``, Hamilton product.

``rotation_matrix(q)`` is the paper's matrix R(q): the map p -> q p q̄ / |q|^2, so it
accepts quaternions of any non-zero norm. Conversions to and from the scalar-last
convention of scipy, ROS and TUM files are explicit: :func:`wxyz_from_xyzw` and
:func:`xyzw_from_wxyz`.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._small import dot, sum_axis

ZERO_QUATERNION_NORM = 1e-6
"""Quaternions with |Q| below this are zero: they define no rotation (rejected eagerly,
flagged ``NONFINITE_INPUT`` under jit)."""



def _quaternion_array(q, name: str) -> Array:
    """``q`` as an array whose last axis has 4 entries, else ``ValueError`` naming ``name``."""
    q = jnp.asarray(q)
    if q.ndim == 0 or q.shape[-1] != 4:
        raise ValueError(f"{name}: expected quaternions of shape (..., 4), scalar first (w, x, y, z); "
                         f"got shape {q.shape}")
    return q

def multiply(p: Float[ArrayLike, "*batch 4"], q: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 4"]:
    """Hamilton product p ⊗ q of scalar-first quaternions (w, x, y, z), of any norm.

    ``p (*batch, 4)`` and ``q (*batch, 4)``, their batch axes broadcast; returns
    ``(*batch, 4)`` in their common dtype. The rotation of p ⊗ q is R(p) R(q) (q applied
    first).

    Raises:
        TypeError: if ``p`` or ``q`` is not numeric, or their batch axes do not broadcast.
        ValueError: if the last axis of ``p`` or ``q`` is not 4.
    """
    p = _quaternion_array(p, "p")
    q = _quaternion_array(q, "q")
    p0, p1, p2, p3 = (p[..., i] for i in range(4))
    q0, q1, q2, q3 = (q[..., i] for i in range(4))
    return jnp.stack(
        [
            p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
            p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
            p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
            p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
        ],
        axis=-1,
    )


def conjugate(q: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 4"]:
    """Quaternion conjugate (w, -x, -y, -z)."""
    q = jnp.asarray(q)
    return jnp.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def rotation_matrix(q: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 3 3"]:
    """The paper's rotation matrix R(q) = M(q) / |q|^2 for scalar-first q (w, x, y, z) of
    any non-zero norm: R(q) p = vec(q p q̄) / |q|^2. ``q (*batch, 4)`` to
    ``(*batch, 3, 3)`` in q's dtype (integers: JAX's default float); NaN for q = 0.

    Raises:
        TypeError: if ``q`` is not numeric.
        ValueError: if the last axis of ``q`` is not 4.
    """
    q = _quaternion_array(q, "q")
    q0, q1, q2, q3 = (q[..., i] for i in range(4))
    n = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    rows = [
        [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
        [2 * (q1 * q2 + q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 - q0 * q1)],
        [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3],
    ]
    m = jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)
    return m / n[..., None, None]


def rotate(q: Float[ArrayLike, "*batch 4"], p: Float[ArrayLike, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """Rotate vectors p by q: vec(q p q̄) / |q|^2."""
    q = jnp.asarray(q)
    p = jnp.asarray(p)
    pq = jnp.concatenate([jnp.zeros_like(p[..., :1]), p], axis=-1)
    out = multiply(multiply(q, pq), conjugate(q))[..., 1:]
    return out / dot(q, q, keepdims=True)


def wxyz_from_xyzw(q: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 4"]:
    """Scalar-last (x, y, z, w) — scipy, ROS, TUM — to scalar-first (w, x, y, z):
    ``q (*batch, 4)`` to ``(*batch, 4)``, same dtype, values unchanged (a roll of the last
    axis).

    Raises:
        TypeError: if ``q`` is not numeric.
        ValueError: if the last axis of ``q`` is not 4.
    """
    return jnp.roll(_quaternion_array(q, "q"), 1, axis=-1)


def xyzw_from_wxyz(q: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 4"]:
    """Scalar-first (w, x, y, z) to scalar-last (x, y, z, w) — scipy, ROS, TUM:
    ``q (*batch, 4)`` to ``(*batch, 4)``, same dtype, values unchanged (a roll of the last
    axis).

    Raises:
        TypeError: if ``q`` is not numeric.
        ValueError: if the last axis of ``q`` is not 4.
    """
    return jnp.roll(_quaternion_array(q, "q"), -1, axis=-1)


def _safe_norm(x: Array, axis: int = -1, keepdims: bool = False) -> Array:
    """Euclidean norm whose gradient is 0 (not NaN) at x = 0 (the double-where trick)."""
    sq = sum_axis(x * x, axis, keepdims)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def log_unit(q: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 3"]:
    """Logarithm of a unit quaternion: the vector θ/2 · axis with q = (cos θ/2, sin θ/2 axis).

    Takes the shorter way (|θ| <= π) by working with the sign-canonical q (w >= 0).
    Gradient-safe at the identity.
    """
    q = jnp.asarray(q)
    q = jnp.where(q[..., :1] < 0, -q, q)
    w = q[..., 0]
    v = q[..., 1:]
    s = _safe_norm(v)
    small = s < 1e-6
    s_safe = jnp.where(small, 1.0, s)
    half = jnp.arctan2(s, w)
    # half / sin(half) -> 1 + s^2/6 for small s (w ~ 1).
    scale = jnp.where(small, (1.0 + s * s / 6.0) / jnp.where(small, w, 1.0), half / s_safe)
    return v * scale[..., None]


def align_quaternions(quat: Array) -> tuple[Array, Array, Array]:
    """Normalise and sign-align (Q_{j-1}·Q_j > 0): returns (unit quaternions, signs (…, n),
    norms (…, n, 1)) such that unit = signs * quat / norms.

    The norm is taken after scaling by the largest component (no overflow or underflow for
    any finite quaternion); quaternions of norm below ``ZERO_QUATERNION_NORM`` become NaN,
    so that their pairs are flagged ``NONFINITE_INPUT`` as the eager check would reject them.
    """
    quat, norm, flips = unit_quaternions(quat)
    signs = jnp.concatenate([jnp.ones_like(flips[..., :1]), jnp.cumprod(flips, axis=-1)], axis=-1)
    return quat * signs[..., None], signs, norm


def normalized(quat: Array) -> tuple[Array, Array]:
    """(quat / |quat|, |quat| (…, 1)) of quaternions ``(…, 4)``, the norm taken after scaling
    by the largest component (no overflow or underflow); NaN for norms below
    ZERO_QUATERNION_NORM and for NaN input."""
    a = jnp.abs(quat)  # the largest component, unrolled (XLA CPU's short-axis max is slow); NaN wins
    big = jnp.maximum(jnp.maximum(a[..., :1], a[..., 1:2]), jnp.maximum(a[..., 2:3], a[..., 3:]))
    scaled = quat / jnp.where(big > 0, big, 1.0)
    norm = big * jnp.sqrt(dot(scaled, scaled, keepdims=True))
    norm = jnp.where(norm >= ZERO_QUATERNION_NORM, norm, jnp.nan)
    return scaled * (big / norm), norm


def unit_quaternions(quat: Array) -> tuple[Array, Array, Array]:
    """The first half of :func:`align_quaternions`: (unit quaternions, not yet aligned;
    norms (…, n, 1); flips (…, n-1), -1 where Q_{j+1}·Q_j < 0, else 1), so that the aligned
    ones are the unit ones times the running product of the flips."""
    unit, norm = normalized(quat)
    dots = dot(unit[..., 1:, :], unit[..., :-1, :])
    return unit, norm, jnp.where(dots < 0, -1.0, 1.0).astype(quat.dtype)

