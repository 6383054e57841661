"""Getting into the admissible set: a forward sweep of per-pair closed forms.

Admissibility of pair k depends only on its quaternions and the quaternion tangents u at
its two even poses (docs/theory.md, §2-3: Q2 = a u0 + b u2 + c Q0 + d Q1, admissible iff a < 0, b > 0,
c < 0, d > 0). Given u0, *every* choice ρ1 > 0, σ0 > 0, λ1 > 0, σ2 > 0 is realised by
exactly one end tangent,

    u2 = 2 (Q2 - Q12) / σ2,   Q12 = ρ1 Q1 + λ1 (ρ1 Q1 - Q01),   Q01 = Q0 + σ0 u0 / 2,

because Q0, Q01, ρ1 Q1, Q12, Q2 then lie in Q0 + span(u0, Q2 - Q0, u2). So the admissible
set is never empty for a pair with a usable u0, and a sweep from the first pair to the
last that keeps each estimated u2 when its pair is admissible, and otherwise replaces it by
the tangent that realises the pair's own parameters with the bad ones reset to 1 (and all
clamped to [1/bound, bound]), makes every pair admissible. A changed u2 is the start
tangent of the next pair, which the sweep checks next.

The argument needs a pair of generic data. In a degenerate pair the closed form of
:func:`solve_pairs` decides instead (one fixed rotation axis: ρ1 = 1 and σ0 set by u0
alone), and the replacement may leave the pair inadmissible while it changes the next
pair's u0; so a replacement is made only where it makes its own pair admissible, checked by
solving the pair again (fuzzing tune found yaw-only motions whose admissible pairs the sweep
broke this way). The first pair's start tangent is free: where the forward sweep leaves that
pair inadmissible, the same repair is run on the reversed pair, which replaces u0 (the
parameter FIXED_AXIS ties to it, σ0, becomes reachable).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ._pair import solve_pairs
from ._status import ADMISSIBLE_MAX, PairStatus


def repair_parameter(x: Array, bound: float) -> Array:
    """x clamped to [1/bound, bound]; 1 where x is not a positive finite number."""
    good = jnp.isfinite(x) & (x > 0)
    return jnp.where(good, jnp.clip(jnp.where(good, x, 1.0), 1.0 / bound, bound), 1.0)


def _repaired_end_tangent(q0, q1, q2, u0, u2, active, bound):
    """(u2, replaced): the end tangent of the pair, replaced where the pair is active and
    inadmissible by the one that realises its own parameters with the bad ones reset to 1,
    if that makes the pair admissible (checked by solving it again)."""
    params, _, status = solve_pairs(q0, q1, q2, u0, u2)
    bad = active & (status > ADMISSIBLE_MAX) & (status != PairStatus.NONFINITE_INPUT)
    sigma0, sigma2, lam1, rho1 = (repair_parameter(params[k], bound) for k in ("sigma0", "sigma2", "lam1", "rho1"))
    q01 = q0 + 0.5 * sigma0[..., None] * u0
    mid = rho1[..., None] * q1
    q12 = mid + lam1[..., None] * (mid - q01)
    u2_new = 2.0 * (q2 - q12) / sigma2[..., None]
    _, _, status_new = solve_pairs(q0, q1, q2, u0, u2_new)  # degenerate pairs: module docstring
    replace = bad & (status_new <= ADMISSIBLE_MAX)
    return jnp.where(replace[..., None], u2_new, u2), replace


def sweep_quat_tangents(
    quat: Float[Array, "*batch n 4"],
    u_even: Float[Array, "*batch m+1 4"],
    *,
    bound: float = 10.0,
    pair_mask: Bool[Array, "*batch m"] | None = None,
) -> tuple[Float[Array, "*batch m+1 4"], Bool[Array, "*batch m"]]:
    """Admissible quaternion tangents at the even poses, changed only where needed.

    ``quat``: unit, sign-aligned quaternions; ``u_even``: initial tangents. Pairs outside
    ``pair_mask`` (default: all pairs) are left as they are. Returns the tangents and a
    mask of the pairs whose tangents were replaced (for the first pair, either tangent).
    Pairs that cannot be repaired (non-finite data, a degenerate u0) keep their status; see
    :func:`solve_pairs`.
    """
    m = quat.shape[-2] // 2
    if pair_mask is None:
        pair_mask = jnp.ones(quat.shape[:-2] + (m,), bool)
    move = lambda x: jnp.moveaxis(x, -2, 0)  # noqa: E731
    # Steps 0 .. m-1 sweep the pairs forwards. The first pair's start tangent belongs to no
    # other pair: step m repairs it backwards in time (poses Q2, Q1, Q0 with tangents -u2,
    # -u0, u2 the end tangent that step 0 chose). One scan body for both: the closed form
    # (two solves of a pair) is compiled once, not twice.
    first = lambda x, k: x[..., k, :][None]  # noqa: E731
    q0s = jnp.concatenate([move(quat[..., 0:-1:2, :]), first(quat, 2)])
    q1s = jnp.concatenate([move(quat[..., 1::2, :]), first(quat, 1)])
    q2s = jnp.concatenate([move(quat[..., 2::2, :]), first(quat, 0)])
    u2s = jnp.concatenate([move(u_even[..., 1:, :]), -first(u_even, 0)])
    masks = jnp.concatenate([jnp.moveaxis(pair_mask, -1, 0), pair_mask[..., 0][None]])

    def step(carry: tuple[Array, Array], xs: tuple[Array, ...]) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
        u_prev, first_end = carry
        k, q0, q1, q2, u2, active = xs
        u0 = jnp.where(k == m, -first_end, u_prev)
        u2_out, replaced = _repaired_end_tangent(q0, q1, q2, u0, u2, active, bound)
        return (u2_out, jnp.where(k == 0, u2_out, first_end)), (u2_out, replaced)

    start = u_even[..., 0, :]
    xs = (jnp.arange(m + 1), q0s, q1s, q2s, u2s, masks)
    _, (u2_out, replaced) = jax.lax.scan(step, (start, jnp.zeros_like(start)), xs)
    u_out = jnp.concatenate([-u2_out[m][..., None, :], jnp.moveaxis(u2_out[:m], 0, -2)], axis=-2)
    changed = jnp.moveaxis(replaced[:m], 0, -1)
    return u_out, changed.at[..., 0].set(changed[..., 0] | replaced[m])
