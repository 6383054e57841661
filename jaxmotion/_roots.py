"""Real roots on [0, 1] of batched polynomials given by Bernstein coefficients.

Isolation by the derivative cascade: the roots of p^(k+1) split [0, 1] into intervals on
which p^(k) is monotone, so each holds at most one root of p^(k); starting from the linear
p^(d-1) and going down to p, every root is bracketed and then found by safeguarded Newton
(bisection whenever Newton leaves the bracket or the bracket fails to halve). Fixed shapes,
no branches on data: traceable under jit, vmap and on any device.

Exact where it claims to be: a simple root is bracketed by a sign change and refined to
~1e-15 in the parameter. A root of even multiplicity (a tangential contact) has no sign
change; it is found at the critical point where |p| <= ``snap`` x max|coefficient| (rounding
level) and reported with direction 0. Odd multiplicity >= 3 is reported as a root with
direction 0 as well (it does cross).
"""

from __future__ import annotations

from math import comb

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

SNAP = 64.0
"""Values |p| <= SNAP * eps * max|c_k| count as zero (at critical points and bracket ends)."""


def bernstein_to_power(c: Float[Array, "*batch d+1"]) -> Float[Array, "*batch d+1"]:
    """Power coefficients a_0..a_d (p(s) = sum a_i s^i) of Bernstein coefficients on [0, 1]."""
    d = c.shape[-1] - 1
    m = np.zeros((d + 1, d + 1))
    for k in range(d + 1):  # B_{d,k}(s) = sum_i C(d,k) C(d-k, i-k) (-1)^(i-k) s^i
        for i in range(k, d + 1):
            m[i, k] = comb(d, k) * comb(d - k, i - k) * (-1) ** (i - k)
    return c @ jnp.asarray(m.T, dtype=c.dtype)


def _horner(a: Array, x: Array) -> tuple[Array, Array]:
    """p(x) and p'(x) for power coefficients a (..., k+1) at x (..., j): broadcasting a[..., None, :]."""
    p = jnp.zeros_like(x) + a[..., -1:]
    dp = jnp.zeros_like(x)
    for i in range(a.shape[-1] - 2, -1, -1):
        dp = dp * x + p
        p = p * x + a[..., i : i + 1]
    return p, dp


def _derivative(a: Array) -> Array:
    k = a.shape[-1] - 1
    return a[..., 1:] * jnp.arange(1, k + 1, dtype=a.dtype).reshape((1,) * (a.ndim - 1) + (k,))


def _refine(a: Array, lo: Array, hi: Array, f_lo: Array, f_hi: Array, max_iter: int) -> Array:
    """The root in [lo, hi] of p (power coefficients a) given sign(f_lo) != sign(f_hi) or a
    zero end; safeguarded Newton, at most ``max_iter`` steps, stops when all have converged."""
    eps = jnp.finfo(a.dtype).eps
    x0 = jnp.where(f_lo == 0, lo, jnp.where(f_hi == 0, hi, 0.5 * (lo + hi)))
    done0 = (f_lo == 0) | (f_hi == 0) | (hi - lo <= 4 * eps)
    up = f_lo < 0  # p increases through the root

    def step(state):
        i, x, lo, hi, width, done = state
        fx, dfx = _horner(a, x)
        below = (fx < 0) == up  # root is above x
        lo_n = jnp.where(below, x, lo)
        hi_n = jnp.where(below, hi, x)
        newton = x - fx / jnp.where(dfx != 0, dfx, 1.0)
        ok = (dfx != 0) & (newton > lo_n) & (newton < hi_n) & (hi_n - lo_n <= 0.5 * width)
        x_n = jnp.where(ok, newton, 0.5 * (lo_n + hi_n))
        conv = (fx == 0) | (hi_n - lo_n <= 4 * eps * jnp.maximum(jnp.abs(x), 1.0)) | (jnp.abs(x_n - x) <= eps * 2)
        keep = done
        x_n = jnp.where(keep, x, jnp.where(fx == 0, x, x_n))
        return (i + 1, x_n, jnp.where(keep, lo, lo_n), jnp.where(keep, hi, hi_n),
                jnp.where(keep, width, hi - lo), done | conv)

    def cond(state):
        return (state[0] < max_iter) & ~jnp.all(state[5])

    _, x, *_ = jax.lax.while_loop(cond, step, (0, x0, lo, hi, hi - lo, done0))
    return x


def _level_roots(a: Array, breaks: Array, scale: Array, max_iter: int, half_open: bool) -> Array:
    """Roots of the polynomial a (..., k+1) on [0, 1], one per interval between the sorted
    ``breaks`` (..., k-1) (critical points, NaN where absent); NaN where an interval has none."""
    zero = jnp.zeros(a.shape[:-1] + (1,), a.dtype)
    one = jnp.ones_like(zero)
    b = jnp.where(jnp.isnan(breaks), 1.0, breaks)
    lo = jnp.concatenate([zero, b], axis=-1)
    hi = jnp.concatenate([b, one], axis=-1)
    f_lo, _ = _horner(a, lo)
    f_hi, _ = _horner(a, hi)
    tiny = SNAP * jnp.finfo(a.dtype).eps * scale[..., None]
    f_lo = jnp.where(jnp.abs(f_lo) <= tiny, 0.0, f_lo)
    f_hi = jnp.where(jnp.abs(f_hi) <= tiny, 0.0, f_hi)
    has = (jnp.sign(f_lo) * jnp.sign(f_hi) <= 0) & (hi >= lo)
    if half_open:  # intervals (lo, hi], the first one [0, hi]: a root at a break is reported once
        first = (jnp.arange(lo.shape[-1]) == 0).reshape((1,) * (lo.ndim - 1) + (-1,))
        has = has & ~((f_lo == 0) & (f_hi != 0) & ~first) & ~((f_lo == 0) & (f_hi == 0) & ~first & (hi > lo))
        has = has & ~((hi == lo) & ~first)
    x = _refine(a, lo, hi, jnp.where(has, f_lo, -1.0), jnp.where(has, f_hi, 1.0), max_iter)
    return jnp.where(has, x, jnp.nan)


def roots_unit_interval(
    c: Float[Array, "*batch d+1"], *, max_iter: int = 100
) -> tuple[Float[Array, "*batch d"], Int[Array, "*batch d"]]:
    """Real roots in [0, 1] of the polynomials with Bernstein coefficients ``c`` (degree d >= 1).

    Returns ``(roots, direction)``, both ``(..., d)``: roots ascending, NaN-padded; direction
    +1 where p goes from negative to positive, -1 the reverse, 0 at a tangential contact
    (p' = 0 at the root). A polynomial that vanishes identically reports no roots.
    Exclusion: where all coefficients have one strict sign there is no root in [0, 1]
    (convex hull property of the Bernstein form); such rows are masked to no roots, which
    can never drop a real one. Shapes are fixed, so excluded rows are still computed.
    """
    d = c.shape[-1] - 1
    scale = jnp.max(jnp.abs(c), axis=-1)
    a = bernstein_to_power(c)
    derivs = [a]
    for _ in range(d - 1):
        derivs.append(_derivative(derivs[-1]))
    # p^(d-1) is linear: its root in [0, 1] directly.
    lin = derivs[-1]
    r = -lin[..., :1] / jnp.where(lin[..., 1:] != 0, lin[..., 1:], 1.0)
    breaks = jnp.where((lin[..., 1:] != 0) & (r >= 0) & (r <= 1), r, jnp.nan)
    if d == 1:
        roots = breaks
    else:
        for k in range(d - 2, -1, -1):
            lvl_scale = jnp.max(jnp.abs(derivs[k]), axis=-1) if k else scale
            found = _level_roots(derivs[k], jnp.sort(breaks, axis=-1), lvl_scale, max_iter, half_open=(k == 0))
            if k:
                breaks = found
            else:
                roots = found
    roots = jnp.sort(roots, axis=-1)
    excluded = jnp.all(c > 0, axis=-1) | jnp.all(c < 0, axis=-1) | (scale == 0)
    roots = jnp.where(excluded[..., None], jnp.nan, roots)
    _, slope = _horner(a, jnp.where(jnp.isnan(roots), 0.5, roots))
    tiny = SNAP * jnp.finfo(c.dtype).eps * d * scale[..., None]
    direction = jnp.where(jnp.abs(slope) <= tiny, 0, jnp.sign(slope)).astype(jnp.int8)
    return roots, jnp.where(jnp.isnan(roots), jnp.int8(0), direction)
