"""Reductions over short axes (3, 4 or 5 components) written as unrolled sums.

XLA on CPU emits a reduction over a tiny trailing axis (``jnp.sum(q * q, axis=-1)`` on
quaternions) as a separate, poorly vectorised loop, 5-20x slower than the same sum written
as a chain of adds, which fuses with its neighbours into one pass over memory (measured on
evaluation: positions at 2·10^5 parameters 27.6 ms with ``jnp.sum``, 1.9 ms unrolled). The
hot paths use these instead; results are identical up to the order of the additions.
:func:`scaled_norm` is the Euclidean norm that neither overflows nor underflows.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array


def sum_axis(x: Array, axis: int = -1, keepdims: bool = False) -> Array:
    """``jnp.sum(x, axis, keepdims)`` for a short static axis, as an unrolled chain of adds."""
    axis = axis % x.ndim
    out = jax.lax.index_in_dim(x, 0, axis, keepdims)
    for i in range(1, x.shape[axis]):
        out = out + jax.lax.index_in_dim(x, i, axis, keepdims)
    return out


def dot(a: Array, b: Array, keepdims: bool = False) -> Array:
    """Inner product over the last axis (broadcasting), unrolled."""
    return sum_axis(a * b, -1, keepdims)


def all_axis(x: Array, axis: int = -1, keepdims: bool = False) -> Array:
    """``jnp.all(x, axis, keepdims)`` for a short static axis, unrolled."""
    axis = axis % x.ndim
    out = jax.lax.index_in_dim(x, 0, axis, keepdims)
    for i in range(1, x.shape[axis]):
        out = out & jax.lax.index_in_dim(x, i, axis, keepdims)
    return out


def components(x: Array) -> tuple[Array, ...]:
    """The last axis of ``x`` as a tuple of arrays, for code written component by component."""
    return tuple(x[..., i] for i in range(x.shape[-1]))


def cdot(a: tuple[Array, ...], b: tuple[Array, ...]) -> Array:
    """Inner product of two vectors given as component tuples (see :func:`components`)."""
    out = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        out = out + x * y
    return out


def scaled_norm(x: Array, axis: int | None = None) -> Array:
    """Euclidean norm of ``x`` over ``axis`` (all of it for None), scaled by the largest
    entry first, so that the squares neither overflow nor underflow for any finite ``x``
    (positions of 1e200 or 1e-200). 0 for a zero vector."""
    big = jnp.max(jnp.abs(x), axis=axis, keepdims=True)
    safe = jnp.where(big > 0, big, 1.0)
    scaled = x / safe
    sq = jnp.sum(scaled * scaled, axis=axis)
    # sqrt guarded at 0 (derivative 0 there, not NaN); NaN stays NaN
    return jnp.squeeze(safe, axis) * jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), sq)
