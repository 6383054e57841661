"""Collision queries: moving body points against a fixed plane (quartic roots per segment),
fixed points against a plane moving with the body (degree-8 roots per segment).

For a body point p̂, segment j of its trajectory is O + N(s) / r(s) with N, r quartic
(:meth:`Motion.point_bezier` gives O r + N) and r = |q|^2 > 0, so the signed distance to
the plane n·x = offset changes sign exactly where the quartic n·N(s) + (n·O - offset) r(s)
does. For a plane n̂·x̂ = d̂ fixed in the body, a fixed point X is at signed distance
n(t)·(X - v(t)) - d̂ with n = R n̂ = M(s) n̂ / r and v = O + w / r, i.e. the degree-8
polynomial (M n̂·(X - O)) r - (M n̂)·w - d̂ r^2 over r^2 (docs/theory.md, §9). Both are
solved by :mod:`._roots`. Written about each segment's origin O (``Motion.origins``), the
coefficients keep their digits far from the origin.

Parameters t are knot parameters in [0, 2m]; segment j reports its roots in (j, j+1]
(segment 0 in [0, 1]), so a contact exactly at a knot is reported once.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from . import _bernstein as bz
from ._motion import Motion, _point_bezier_at
from ._roots import compact_roots, roots_unit_interval
from ._small import all_axis
from ._validate import as_float_array, check_motion, is_concrete


class Crossings(NamedTuple):
    """All contacts of each point with the plane, per segment, as :func:`crossings` and
    :func:`crossings_moving_plane` return them (``*batch`` the motion's batch shape, P
    points, 2m segments):

    - ``t (*batch, P, 2m, k)``: knot parameters in [0, 2m] (segment j reports its roots in
      (j, j+1], segment 0 in [0, 1], so a contact at a knot appears once), ascending
      within a segment, NaN-padded; k = 4 for moving points, 8 for a moving plane; in the
      motion's dtype.
    - ``direction`` (same shape, int8): +1 where the signed distance goes from negative to
      positive (leaving the side the normal points away from), -1 entering, 0 tangential
      contact (or NaN padding).
    - ``valid (*batch, P, 2m)`` bool: False where the segment is not finite (a
      ``NONFINITE_INPUT`` pair): its crossings are unknown, not absent.
    """

    t: Float[Array, "*batch P segments k"]
    direction: Int[Array, "*batch P segments k"]
    valid: Bool[Array, "*batch P segments"]


def _plane(normal, offset, dtype) -> tuple[Array, Array]:
    normal = as_float_array(normal, "normal", dtype)
    offset = as_float_array(offset, "offset", dtype)
    if normal.shape != (3,):
        raise ValueError(f"normal: expected shape (3,), got {normal.shape}; batch over planes with jax.vmap")
    if offset.shape != ():
        raise ValueError(f"offset: expected a scalar, got shape {offset.shape}")
    if is_concrete(normal) and is_concrete(offset):
        values = np.asarray(normal)
        if not np.isfinite(values).all() or not np.isfinite(np.asarray(offset)):
            raise ValueError(f"normal, offset: expected finite values, got {values} and {np.asarray(offset)}")
        if not values.any():
            raise ValueError("normal: expected a non-zero vector, got (0, 0, 0)")
    return normal, offset


def _points(points, dtype) -> Array:
    points = as_float_array(points, "points", dtype)
    if points.ndim != 2 or points.shape[-1] != 3:
        raise ValueError(f"points: expected shape (P, 3), got {points.shape}")
    if is_concrete(points) and not np.isfinite(np.asarray(points)).all():
        row = int(np.argwhere(~np.isfinite(np.asarray(points)))[0, 0])
        raise ValueError(f"points: expected finite coordinates, got {np.asarray(points)[row]} at index {row}")
    return points


def _to_knots(s: Array, segments: int) -> Array:
    j = jnp.arange(segments, dtype=s.dtype).reshape((1,) * (s.ndim - 2) + (segments, 1))
    # (j, j+1] for j > 0: a root at s = 0 belongs to the previous segment.
    return jnp.where((s > 0) | (j == 0), s + j, jnp.nan)


def _segment_roots(coeffs: Array, segments: int) -> tuple[Array, Array, Array]:
    """(knot parameters, directions, finite) of the roots of each segment's polynomial from
    its Bernstein coefficients (..., 2m, k+1); NaN where an interval held no root."""
    s, direction = roots_unit_interval(coeffs, compact=False)
    finite = all_axis(jnp.isfinite(coeffs), -1)
    return _to_knots(s, segments), direction, finite


def _crossings(coeffs: Array, segments: int) -> Crossings:
    """Crossings from Bernstein coefficients (..., 2m, k+1) of each segment's polynomial."""
    t, direction, finite = _segment_roots(coeffs, segments)
    t = jnp.where(finite[..., None], t, jnp.nan)
    t, direction = compact_roots(t, jnp.where(jnp.isnan(t), jnp.int8(0), direction))
    return Crossings(t, direction, finite)


def _first(coeffs: Array, segments: int) -> Array:
    """First root over all segments (..., 2m, k+1) -> (...): +inf where there is none, NaN
    where a non-finite segment comes before any root (unknown)."""
    t, _, finite = _segment_roots(coeffs, segments)
    first = jnp.min(jnp.where(jnp.isnan(t) | ~finite[..., None], jnp.inf, t), axis=(-1, -2))
    j = jnp.arange(segments, dtype=t.dtype)
    first_bad = jnp.min(jnp.where(finite, jnp.inf, j), axis=-1)  # start of the first unknown segment
    return jnp.where(first_bad < first, jnp.nan, first)


def _checked(motion: Motion, points, normal, offset) -> tuple[Motion, Array, Array, Array]:
    """The eager checks of every query: (motion, points, normal, offset), the last three in
    the motion's dtype, the motion without its tuning report (which the query does not
    read: a tuned and an untuned motion of one shape then share one compiled query)."""
    check_motion(motion)
    dtype = motion.quat_control.dtype
    normal, offset = _plane(normal, offset, dtype)
    return dataclasses.replace(motion, tuning=None), _points(points, dtype), normal, offset


def _point_plane_coefficients(motion: Motion, points: Array, normal: Array, offset: Array) -> Array:
    """Bernstein coefficients (*batch, P, 2m, 5) of n·N(s) + (n·O - offset) r(s) per point and
    segment (N relative to the segment's origin O)."""
    qc, wc, cc = motion.quat_control, motion.numerator_control, motion.origins
    bez = _point_bezier_at(qc, wc, jnp.zeros_like(cc), points)  # (*batch, P, 2m, 5, 4): N relative to O
    gap = jnp.einsum("...k,k->...", cc, normal) - offset  # (*batch, 2m)
    gap = jnp.expand_dims(gap, len(motion.batch_shape))[..., None]  # (*batch, 1, 2m, 1)
    return jnp.einsum("...k,k->...", bez[..., :3], normal) + gap * bez[..., 3]


@partial(jax.jit, static_argnums=(0, 1))
def _query(coefficients, answer, motion: Motion, points: Array, normal: Array, offset: Array):
    """``answer`` (_crossings or _first) of the polynomials ``coefficients`` makes, compiled
    once per shape: called eagerly, the root finder's while_loop and ~100 small ops would
    otherwise dispatch one by one (11 s for the first call on one point, 1 s after)."""
    return answer(coefficients(motion, points, normal, offset), motion.num_segments)


def crossings(motion: Motion, points: Float[ArrayLike, "P 3"], normal: Float[ArrayLike, "3"],
              offset: Float[ArrayLike, ""]) -> Crossings:
    """Every knot parameter at which a body point ``points (P, 3)`` (body coordinates)
    moving with ``motion`` meets the fixed plane ``normal · x = offset`` (world
    coordinates; ``normal (3,)`` need not be unit, ``offset`` a scalar in the positions'
    unit), per segment, with its direction; see :class:`Crossings` (shapes
    ``(*batch, P, 2m, 4)``). The inputs are converted to the motion's dtype. Roots are
    accurate to ~1e-15 in the parameter in float64.

    Raises:
        TypeError: if ``motion`` is not a :class:`Motion`, or ``points``, ``normal`` or
            ``offset`` is not an array of numbers.
        ValueError: if ``points`` is not ``(P, 3)``, ``normal`` not ``(3,)`` or ``offset``
            not a scalar (batch over planes or point sets with ``jax.vmap``); with concrete
            values, if one of them is NaN or inf, or ``normal`` is zero.
    """
    return _query(_point_plane_coefficients, _crossings, *_checked(motion, points, normal, offset))


def first_contact(motion: Motion, points: Float[ArrayLike, "P 3"], normal: Float[ArrayLike, "3"],
                  offset: Float[ArrayLike, ""]) -> Float[Array, "*batch P"]:
    """First knot parameter t in [0, 2m] at which each body point ``points (P, 3)`` (body
    coordinates) reaches the fixed plane ``normal · x = offset`` (world coordinates;
    ``normal (3,)``, ``offset`` a scalar); +inf where it never does, NaN where the motion
    has a non-finite (``NONFINITE_INPUT``) segment before any contact. Shape
    ``(*batch, P)``, in the motion's dtype. Differentiable in every input (the
    implicit-function rule at the root); the derivative is 0 where there is no contact or
    the contact is tangential.

    Raises:
        TypeError: if ``motion`` is not a :class:`Motion`, or ``points``, ``normal`` or
            ``offset`` is not an array of numbers.
        ValueError: if ``points`` is not ``(P, 3)``, ``normal`` not ``(3,)`` or ``offset``
            not a scalar (batch over planes or point sets with ``jax.vmap``); with concrete
            values, if one of them is NaN or inf, or ``normal`` is zero.
    """
    return _query(_point_plane_coefficients, _first, *_checked(motion, points, normal, offset))


def _quartic_product(a: Array, b: Array) -> Array:
    """Bernstein coefficients (..., 9) of the product of two quartics a, b (..., 5)."""
    w = bz.product_weights(4, 4)
    terms: list[list[Array]] = [[] for _ in range(9)]
    for i in range(5):
        for l in range(5):
            terms[i + l].append(w[i][l] * a[..., i] * b[..., l])
    return jnp.stack([sum(t) for t in terms], axis=-1)


def _plane_point_coefficients(motion: Motion, points: Array, normal: Array, offset: Array) -> Array:
    """Bernstein coefficients (*batch, P, 2m, 9) of (M n̂·(X - O)) r - (M n̂)·w - d̂ r^2 per
    point X and segment (module docstring)."""
    nb = len(motion.batch_shape)
    qc, w, cc = motion.quat_control, motion.numerator_control, motion.origins  # w (*batch, 2m, 5, 3)
    bez = _point_bezier_at(qc, jnp.zeros_like(w), jnp.zeros_like(cc), normal)  # (*batch, 2m, 5, 4)
    mn = bez[..., :3]  # Bernstein coefficients of M(s) n̂ = r R n̂
    r = bez[..., 3]  # (*batch, 2m, 5)
    rel = points.reshape((1,) * (cc.ndim - 1) + points.shape) - jnp.expand_dims(cc, -2)  # (*batch, 2m, P, 3): X - O
    mn_x = jnp.einsum("...ck,...pk->...pc", mn, rel)  # (*batch, 2m, P, 5)
    mn_x = jnp.moveaxis(mn_x, -2, nb)  # (*batch, P, 2m, 5)
    r_p = jnp.expand_dims(r, nb)
    mn_w = sum(_quartic_product(mn[..., i], w[..., i]) for i in range(3))  # (*batch, 2m, 9)
    return _quartic_product(mn_x, r_p) - jnp.expand_dims(mn_w + offset * _quartic_product(r, r), nb)



def crossings_moving_plane(motion: Motion, normal: Float[ArrayLike, "3"], offset: Float[ArrayLike, ""],
                           points: Float[ArrayLike, "P 3"]) -> Crossings:
    """Every knot parameter at which the plane ``normal · x̂ = offset``, fixed in the moving
    body (body coordinates x̂; ``normal (3,)`` need not be unit, ``offset`` a scalar),
    passes through the fixed points ``points (P, 3)`` (world coordinates), per segment:
    the roots of a degree-8 polynomial per segment (docs/theory.md, §9); see
    :class:`Crossings` (shapes ``(*batch, P, 2m, 8)``). Direction is the sign change of
    the point's signed distance to the moving plane.

    Raises:
        TypeError: if ``motion`` is not a :class:`Motion`, or ``points``, ``normal`` or
            ``offset`` is not an array of numbers.
        ValueError: if ``points`` is not ``(P, 3)``, ``normal`` not ``(3,)`` or ``offset``
            not a scalar (batch over planes or point sets with ``jax.vmap``); with concrete
            values, if one of them is NaN or inf, or ``normal`` is zero.
    """
    return _query(_plane_point_coefficients, _crossings, *_checked(motion, points, normal, offset))


def first_contact_moving_plane(motion: Motion, normal: Float[ArrayLike, "3"], offset: Float[ArrayLike, ""],
                               points: Float[ArrayLike, "P 3"]) -> Float[Array, "*batch P"]:
    """First knot parameter t in [0, 2m] at which the body-fixed plane ``normal · x̂ = offset``
    (body coordinates; ``normal (3,)``, ``offset`` a scalar) reaches each fixed point of
    ``points (P, 3)`` (world coordinates); +inf where it never does, NaN where the motion
    has a non-finite segment before any contact. Shape ``(*batch, P)``, in the motion's
    dtype.

    Raises:
        TypeError: if ``motion`` is not a :class:`Motion`, or ``points``, ``normal`` or
            ``offset`` is not an array of numbers.
        ValueError: if ``points`` is not ``(P, 3)``, ``normal`` not ``(3,)`` or ``offset``
            not a scalar (batch over planes or point sets with ``jax.vmap``); with concrete
            values, if one of them is NaN or inf, or ``normal`` is zero.
    """
    return _query(_plane_point_coefficients, _first, *_checked(motion, points, normal, offset))
