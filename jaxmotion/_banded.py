"""A block-banded jacobian from a few coloured products, for :func:`jaxmotion.tune`.

The unknowns are an array ``z (N, B)``: N blocks of B numbers (the tangent data of one
even pose and the middle pose after it). Residual ``r`` depends only on the blocks
``home[r] .. home[r] + span - 1``; every residual reaches at most ``span`` consecutive
blocks (2 for the per-pair objectives, 3 for a knot between two pairs). The columns of
the blocks with the same index mod ``span`` never meet in one residual, so one
jacobian-vector product with all of them at once gives each residual's entries for its
block of that colour (a coloured, or compressed, jacobian): span·B products instead of
N·B. :func:`banded_jacobian` gives a residual function that derivative, the jacobian
materialised once from those products.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jaxtyping import Array


class _Frozen:
    """A NumPy array as a static (hashable) field: constants in every trace, never tracers."""

    def __init__(self, array: np.ndarray):
        self.array = np.asarray(array)
        self.array.flags.writeable = False
        self._key = (self.array.shape, self.array.dtype.str, self.array.tobytes())

    def __hash__(self) -> int:
        return hash(self._key)

    def __eq__(self, other) -> bool:
        return isinstance(other, _Frozen) and self._key == other._key


class Band(eqx.Module):
    """The static layout of a block-banded jacobian: N blocks of B unknowns, each residual's
    first block ``homes (R,)`` (static NumPy) and the most blocks any residual reaches,
    ``span``."""

    blocks: int = eqx.field(static=True)
    size: int = eqx.field(static=True)
    span: int = eqx.field(static=True)
    _homes: _Frozen = eqx.field(static=True)  # (R,) int

    @property
    def homes(self) -> np.ndarray:
        return self._homes.array

    @classmethod
    def of(cls, homes: np.ndarray, span: int, blocks: int, size: int) -> Band:
        return cls(blocks, size, int(max(span, 1)), _Frozen(np.asarray(homes, np.int32)))

    def colours(self, dtype) -> Array:
        """``(span·B, N, B)``: the product directions, one per colour and component."""
        k = np.arange(self.blocks)
        e = np.zeros((self.span, self.size, self.blocks, self.size))
        for b in range(self.size):
            e[k % self.span, b, k, b] = 1.0
        return jnp.asarray(e.reshape(self.span * self.size, self.blocks, self.size), dtype)

    def jacobian(self, products: Array) -> Array:
        """The jacobian ``(R, N·B)`` from the products with :meth:`colours`, ``(span·B, R)``:
        residual r's entries for block k (k = homes[r] .. homes[r] + span - 1) are its
        product with colour k mod span (small N: one window)."""
        compressed = products.reshape(self.span, self.size, -1).transpose(2, 0, 1)  # (R, colour, B)
        rows = self.homes.shape[0]
        r = np.repeat(np.arange(rows), self.span)
        block = (self.homes[:, None] + np.arange(self.span)[None]).reshape(-1)
        keep = block < self.blocks
        r, block = r[keep], block[keep]
        out = jnp.zeros((rows, self.blocks, self.size), compressed.dtype)
        return out.at[r, block].set(compressed[r, block % self.span]).reshape(rows, -1)


def banded_jacobian(fn, band: Band):
    """``fn(z, args) -> residuals (R,)`` whose derivative in ``z (N, B)`` is J dz with J
    computed once, by the ``span·B`` coloured products of :class:`Band`, and materialised.
    Every later application of the linear map (a Gauss–Newton solver applies it several
    times a step: to form its normal equations, for the predicted reduction) is then a
    matrix product, not a copy of the linearised construction. The derivative in ``args``
    (not used by the solver) is the plain forward mode of ``fn``."""

    @jax.custom_jvp
    def f(z, args):
        return fn(z, args)

    @functools.partial(f.defjvp, symbolic_zeros=True)
    def f_jvp(primals, tangents):
        z, args = primals
        dz, dargs = tangents
        value, linear = jax.linearize(lambda x: fn(x, args), z)
        jac = band.jacobian(jax.vmap(linear)(band.colours(z.dtype)))
        out = jnp.zeros_like(value) if type(dz) is SymbolicZero else jac @ dz.reshape(-1)
        leaves, tree = jax.tree_util.tree_flatten(args)
        dleaves = tree.flatten_up_to(dargs)
        moved = [i for i, (a, d) in enumerate(zip(leaves, dleaves))
                 if type(d) is not SymbolicZero and jnp.issubdtype(jnp.result_type(a), jnp.inexact)]
        if moved:  # differentiated in args too (not by the solver)

            def of_args(*xs):
                new = list(leaves)
                for i, x in zip(moved, xs):
                    new[i] = x
                return fn(z, tree.unflatten(new))

            out = out + jax.jvp(of_args, [leaves[i] for i in moved], [dleaves[i] for i in moved])[1]
        return value, out

    return f
