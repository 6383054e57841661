"""Checks of a built motion: G1 at the knots, interpolation of the poses."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._motion import Motion, _frame, _knot_derivatives, _unit
from ._small import scaled_norm
from ._validate import check_motion


class G1Check(eqx.Module):
    """What :func:`g1_check` returns, per interior knot j = 1..2m-1 (shape
    ``(*batch, 2m-1)``, in the motion's dtype):

    - ``factor``: λ_j, the least-squares ratio X'(j+) ≈ λ_j X'(j-) of the one-sided
      derivatives of the 12-D image X = (v, vec R) (0 where X'(j-) vanishes);
    - ``defect``: |X'(j+) - λ_j X'(j-)| / |X'(j+)|, zero for a G1 motion (0 where both
      derivatives vanish). The image mixes position units with the dimensionless rotation,
      so the defect depends on the length unit; values at rounding level mean G1.
    """

    factor: Float[Array, "*batch knots"]
    defect: Float[Array, "*batch knots"]


def g1_check(motion: Motion) -> G1Check:
    """G1 factor and relative defect at every interior knot of ``motion`` (see :class:`G1Check`):
    arrays ``(*batch, 2m-1)`` for a motion of batch shape ``*batch``, in its dtype.
    Traceable under jit and vmap.

    Raises:
        TypeError: if ``motion`` is not a :class:`Motion`.
    """
    check_motion(motion)
    return _g1_check(motion.quat_control, motion.numerator_control)


@jax.jit  # one program per shape: eagerly, the ~100 small operations took 3-4 s to dispatch
def _g1_check(qc: Array, wc: Array) -> G1Check:
    left, right = _knot_derivatives(qc, wc)
    # scaled per knot first: derivatives of positions near 1e200 would overflow when squared
    big = jnp.maximum(jnp.max(jnp.abs(left), axis=-1, keepdims=True), jnp.max(jnp.abs(right), axis=-1, keepdims=True))
    big = jnp.where(big > 0, big, 1.0)
    left, right = left / big, right / big
    ll = jnp.sum(left * left, axis=-1)
    ok = ll > 0
    lam = jnp.where(ok, jnp.sum(left * right, axis=-1) / jnp.where(ok, ll, 1.0), 0.0)
    res = jnp.linalg.norm(right - lam[..., None] * left, axis=-1)
    rn = jnp.linalg.norm(right, axis=-1)
    defect = jnp.where(rn > 0, res / jnp.where(rn > 0, rn, 1.0), res)
    return G1Check(factor=lam, defect=defect)


def interpolation_error(
    motion: Motion, positions: Float[ArrayLike, "*batch n 3"], quaternions: Float[ArrayLike, "*batch n 4"]
) -> tuple[Float[Array, "*batch n"], Float[Array, "*batch n"]]:
    """Errors at the knots: ``(|v(j) - C_j|, rotation angle between R(j) and R(Q_j))``.

    ``positions (*batch, n, 3)`` and ``quaternions (*batch, n, 4)`` (scalar first) are the
    poses the motion should pass through, n = 2m+1, pose j compared at the knot t = j;
    their batch axes broadcast against the motion's. Returns two arrays ``(*batch, n)`` in
    the motion's dtype: the position error in the positions' unit and the angle in radians.
    Quaternions may have any non-zero norm and sign (compared up to sign). Norms are scaled
    before squaring (no overflow for positions near 1e200).

    Raises:
        TypeError: if ``motion`` is not a :class:`Motion`, or ``positions`` or
            ``quaternions`` is not numeric.
        ValueError: if ``positions`` is not ``(..., 2m+1, 3)`` or ``quaternions`` not
            ``(..., 2m+1, 4)`` for the motion's 2m+1 poses (naming the argument), or their
            batch axes do not broadcast against the motion's.
    """
    check_motion(motion)
    n = motion.num_segments + 1
    for name, x, d in (("positions", positions, 3), ("quaternions", quaternions, 4)):
        shape = jnp.shape(x)
        if len(shape) < 2 or shape[-2:] != (n, d):
            raise ValueError(f"{name}: expected shape (..., {n}, {d}) for the motion's {n} poses, got {shape}")
    try:
        jnp.broadcast_shapes(motion.batch_shape, jnp.shape(positions)[:-2], jnp.shape(quaternions)[:-2])
    except ValueError:
        raise ValueError(f"positions, quaternions: batch shapes {jnp.shape(positions)[:-2]}, "
                         f"{jnp.shape(quaternions)[:-2]} do not broadcast against the motion's "
                         f"{motion.batch_shape}") from None
    return _interpolation_error(motion.quat_control, motion.numerator_control, motion.origins,
                                jnp.asarray(positions), jnp.asarray(quaternions))


@jax.jit
def _interpolation_error(qc: Array, wc: Array, cc: Array, positions: Array,
                         quaternions: Array) -> tuple[Array, Array]:
    positions = positions.astype(qc.dtype)
    quaternions = quaternions.astype(qc.dtype)
    knots = jnp.arange(qc.shape[-3] + 1, dtype=qc.dtype)
    q, v = _frame(qc, wc, cc, knots)
    pos_err = scaled_norm(v - positions, axis=-1)
    q = _unit(q)
    qn = quaternions / jnp.linalg.norm(quaternions, axis=-1, keepdims=True)
    # With φ the angle between q and q̂ in R^4, atan2(|q - q̂|, |q + q̂|) = φ/2 and the
    # rotation angle is 2φ; unlike 2 arccos(q·q̂) this is accurate for tiny angles.
    sgn = jnp.where(jnp.sum(q * qn, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    diff = jnp.linalg.norm(q - sgn * qn, axis=-1)
    summ = jnp.linalg.norm(q + sgn * qn, axis=-1)
    return pos_err, 4.0 * jnp.arctan2(diff, summ)
