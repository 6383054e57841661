"""Real roots on [0, 1] of batched polynomials given by Bernstein coefficients.

Isolation by the derivative cascade: the roots of p^(k+1) split [0, 1] into intervals on
which p^(k) is monotone, so each holds at most one root of p^(k); starting from p^(d-2)
(a quadratic, solved in closed form and polished) and going down to p, every root is
bracketed and then found by safeguarded Newton from the secant point (bisection whenever
Newton leaves the bracket or fails to halve the step, as in rtsafe), stopping where |p| is
below its rounding error. Breaks stay sorted by construction (an interval without a root
passes on its lower end), so no sort kernel runs. Fixed shapes, no branches on data:
traceable under jit, vmap and on any device.

Exact where it claims to be: a simple root is bracketed by a sign change and refined to
~1e-15 in the parameter. A root of even multiplicity (a tangential contact) has no sign
change; it is found at the critical point where |p| <= ``snap`` x max|coefficient| (rounding
level) and reported with direction 0. Odd multiplicity >= 3 is reported as a root with
direction 0 as well (it does cross).
"""

from __future__ import annotations

from functools import partial
from math import comb

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

STEPS_PER_TRIP = 2
"""Newton steps per trip of the refinement loop (fused; the loop stops when all converged)."""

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


def _refine(a: Array, lo: Array, hi: Array, f_lo: Array, f_hi: Array, active: Array, max_iter: int) -> Array:
    """The root in [lo, hi] of p (power coefficients a) given sign(f_lo) != sign(f_hi) or a
    zero end, where ``active``; safeguarded Newton, at most ``max_iter`` steps, stops when all
    active brackets have converged (inactive ones are never iterated on)."""
    eps = jnp.finfo(a.dtype).eps
    # Start at the secant point of the bracket (regula falsi), not its middle.
    secant = lo + (hi - lo) * f_lo / jnp.where(f_lo != f_hi, f_lo - f_hi, 1.0)
    secant = jnp.where((secant > lo) & (secant < hi), secant, 0.5 * (lo + hi))
    x0 = jnp.where(f_lo == 0, lo, jnp.where(f_hi == 0, hi, secant))
    done0 = ~active | (f_lo == 0) | (f_hi == 0) | (hi - lo <= 4 * eps)
    up = f_lo < 0  # p increases through the root

    def step(state):
        i, x, lo, hi, dx_old, done = state
        fx, dfx = _horner(a, x)
        # |fx| below the rounding error of evaluating p at x: x is a root to working accuracy.
        noise = 4 * eps * _horner(jnp.abs(a), jnp.abs(x))[0]
        flat = jnp.abs(fx) <= noise
        below = (fx < 0) == up  # root is above x
        lo_n = jnp.where(below, x, lo)
        hi_n = jnp.where(below, hi, x)
        newton = x - fx / jnp.where(dfx != 0, dfx, 1.0)
        # Newton inside the bracket and at least halving the step (as rtsafe), else bisection.
        ok = (dfx != 0) & (newton > lo_n) & (newton < hi_n) & (2 * jnp.abs(newton - x) <= jnp.abs(dx_old))
        x_n = jnp.where(ok, newton, 0.5 * (lo_n + hi_n))
        conv = flat | (hi_n - lo_n <= 4 * eps) | (jnp.abs(x_n - x) <= 2 * eps)
        keep = done | flat
        return (i + 1, jnp.where(keep, x, x_n), jnp.where(done, lo, lo_n), jnp.where(done, hi, hi_n),
                jnp.where(done, dx_old, x_n - x), done | conv)

    def steps(state):  # several steps per loop trip: XLA fuses them into one pass over memory
        for _ in range(STEPS_PER_TRIP):
            state = step(state)
        return state

    def cond(state):
        return (state[0] < max_iter) & ~jnp.all(state[5])

    _, x, *_ = jax.lax.while_loop(cond, steps, (0, x0, lo, hi, hi - lo, done0))
    return x


def _level_roots(a: Array, breaks: Array, scale: Array, max_iter: int, half_open: bool) -> tuple[Array, Array]:
    """Roots of the polynomial a (..., k+1) on [0, 1], one per interval between the
    nondecreasing ``breaks`` (..., k-1) in [0, 1] (a superset of the critical points; extra
    breaks are harmless). Returns the roots (..., k), NaN where an interval has none, and the
    next level's breaks: the root, or the interval's lower end where there is none (so the
    breaks stay nondecreasing and no sort is needed)."""
    zero = jnp.zeros(a.shape[:-1] + (1,), a.dtype)
    one = jnp.ones_like(zero)
    lo = jnp.concatenate([zero, breaks], axis=-1)
    hi = jnp.concatenate([breaks, one], axis=-1)
    f_lo, _ = _horner(a, lo)
    f_hi, _ = _horner(a, hi)
    tiny = SNAP * jnp.finfo(a.dtype).eps * scale[..., None]
    f_lo = jnp.where(jnp.abs(f_lo) <= tiny, 0.0, f_lo)
    f_hi = jnp.where(jnp.abs(f_hi) <= tiny, 0.0, f_hi)
    has = jnp.sign(f_lo) * jnp.sign(f_hi) <= 0
    if half_open:  # intervals (lo, hi], the first one [0, hi]: a root at a break is reported once
        first = (jnp.arange(lo.shape[-1]) == 0).reshape((1,) * (lo.ndim - 1) + (-1,))
        has = has & ~((f_lo == 0) & (f_hi != 0) & ~first) & ~((f_lo == 0) & (f_hi == 0) & ~first & (hi > lo))
        has = has & ~((hi == lo) & ~first)
    x = _refine(a, lo, hi, jnp.where(has, f_lo, -1.0), jnp.where(has, f_hi, 1.0), has, max_iter)
    return jnp.where(has, x, jnp.nan), jnp.where(has, x, lo)


def compact_roots(roots: Array, direction: Array) -> tuple[Array, Array]:
    """Move NaN entries of each row (ascending otherwise) to the end, keeping the order:
    an odd-even transposition network on the columns (elementwise, no sort kernel)."""
    n = roots.shape[-1]
    key = [jnp.where(jnp.isnan(roots[..., i]), jnp.inf, roots[..., i]) for i in range(n)]
    dirs = [direction[..., i] for i in range(n)]
    for rnd in range(n):
        for i in range(rnd % 2, n - 1, 2):
            swap = key[i] > key[i + 1]
            key[i], key[i + 1] = jnp.where(swap, key[i + 1], key[i]), jnp.where(swap, key[i], key[i + 1])
            dirs[i], dirs[i + 1] = jnp.where(swap, dirs[i + 1], dirs[i]), jnp.where(swap, dirs[i], dirs[i + 1])
    out = jnp.stack(key, axis=-1)
    return jnp.where(jnp.isinf(out), jnp.nan, out), jnp.stack(dirs, axis=-1)


def _quadratic_breaks(q: Array) -> Array:
    """Both real roots of the quadratics q (..., 3) (power basis), clipped to [0, 1] and
    ascending ((0, 0) where there are none): the breaks for the cubic level. Closed form
    (the cancellation-free pair -2c / (b ± sqrt) and the product rule), one Newton polish."""
    c0, c1, c2 = q[..., 0], q[..., 1], q[..., 2]
    disc = c1 * c1 - 4 * c2 * c0
    real = (disc >= 0) & ((c2 != 0) | (c1 != 0))
    root = jnp.sqrt(jnp.where(real, disc, 0.0))
    big = -0.5 * (c1 + jnp.where(c1 >= 0, root, -root))  # |big| = (|c1| + sqrt) / 2, no cancellation
    safe = lambda x: jnp.where(x != 0, x, 1.0)  # noqa: E731
    r1 = jnp.where(c2 != 0, big / safe(c2), -c0 / safe(c1))
    r2 = jnp.where(big != 0, c0 / safe(big), r1)
    pair = jnp.stack([jnp.minimum(r1, r2), jnp.maximum(r1, r2)], axis=-1)
    f, df = _horner(q, pair)
    pair = jnp.where(jnp.abs(df) > 0, pair - f / jnp.where(df != 0, df, 1.0), pair)
    lo, hi = jnp.minimum(pair[..., 0], pair[..., 1]), jnp.maximum(pair[..., 0], pair[..., 1])
    return jnp.where(real[..., None], jnp.clip(jnp.stack([lo, hi], axis=-1), 0.0, 1.0), 0.0)


def roots_unit_interval(
    c: Float[Array, "*batch d+1"], *, max_iter: int = 100, compact: bool = True
) -> tuple[Float[Array, "*batch d"], Int[Array, "*batch d"]]:
    """Real roots in [0, 1] of the polynomials with Bernstein coefficients ``c`` (degree d >= 1).

    Returns ``(roots, direction)``, both ``(..., d)``: roots ascending, NaN-padded at the end
    (with ``compact=False``: ascending but with NaN wherever an isolating interval held no
    root, which saves the compaction where only the first root is needed); direction
    +1 where p goes from negative to positive, -1 the reverse, 0 at a tangential contact
    (p' = 0 at the root). A polynomial that vanishes identically reports no roots.
    Exclusion: where all coefficients have one strict sign (beyond the rounding level
    ``SNAP``) there is no root in [0, 1] (convex hull property of the Bernstein form); such
    rows are masked to no roots, which can never drop a real one. Shapes are fixed, so
    excluded rows are still computed.

    Differentiable (forward and reverse mode) by the implicit-function rule
    dx = -(dc . B(x)) / p'(x) at each root, not through the iteration; a root with direction
    0 (p'(x) = 0 to rounding: tangential or of higher multiplicity, where the root is not a
    differentiable function of c) and a NaN entry carry derivative 0.
    """
    roots = _roots(c, max_iter)
    direction = _direction(c, jax.lax.stop_gradient(roots))
    return compact_roots(roots, direction) if compact else (roots, direction)


def _slope_and_tiny(c: Array, roots: Array) -> tuple[Array, Array]:
    """p'(x) at the roots (0.5 in place of NaN) and the rounding level below which it is 0."""
    d = c.shape[-1] - 1
    _, slope = _horner(bernstein_to_power(c), jnp.where(jnp.isnan(roots), 0.5, roots))
    tiny = SNAP * jnp.finfo(c.dtype).eps * d * jnp.max(jnp.abs(c), axis=-1)[..., None]
    return slope, tiny


def _direction(c: Array, roots: Array) -> Array:
    slope, tiny = _slope_and_tiny(c, roots)
    direction = jnp.where(jnp.abs(slope) <= tiny, 0, jnp.sign(slope)).astype(jnp.int8)
    return jnp.where(jnp.isnan(roots), jnp.int8(0), direction)


@partial(jax.custom_jvp, nondiff_argnums=(1,))
def _roots(c: Array, max_iter: int) -> Array:
    """The roots (..., d) in [0, 1], ascending, NaN where an isolating interval held none."""
    d = c.shape[-1] - 1
    scale = jnp.max(jnp.abs(c), axis=-1)
    a = bernstein_to_power(c)
    derivs = [a]
    for _ in range(d - 1):
        derivs.append(_derivative(derivs[-1]))
    # p^(d-1) is linear: its root in [0, 1] directly (any point of [0, 1] where it has none).
    lin = derivs[-1]
    r = -lin[..., :1] / jnp.where(lin[..., 1:] != 0, lin[..., 1:], 1.0)
    inside = (lin[..., 1:] != 0) & (r >= 0) & (r <= 1)
    if d == 1:
        roots = jnp.where(inside, r, jnp.nan)
    elif d == 2:
        roots, _ = _level_roots(a, jnp.where(inside, r, 0.0), scale, max_iter, half_open=True)
    else:
        breaks = _quadratic_breaks(derivs[d - 2])
        for k in range(d - 3, -1, -1):
            lvl_scale = jnp.max(jnp.abs(derivs[k]), axis=-1) if k else scale
            roots, breaks = _level_roots(derivs[k], breaks, lvl_scale, max_iter, half_open=(k == 0))
    # Strict signs beyond the end snap: an end value within rounding of zero is a root
    # (_level_roots snaps it), so it must not be excluded by a coefficient of -1e-16.
    snap = SNAP * jnp.finfo(c.dtype).eps * scale[..., None]
    excluded = jnp.all(c > snap, axis=-1) | jnp.all(c < -snap, axis=-1) | (scale == 0)
    return jnp.where(excluded[..., None], jnp.nan, roots)


@_roots.defjvp
def _roots_jvp(max_iter, primals, tangents):
    """The implicit-function rule: p(x(c), c) = 0 gives dx = -(dc . B(x)) / p'(x)."""
    (c,), (dc,) = primals, tangents
    roots = _roots(c, max_iter)
    slope, tiny = _slope_and_tiny(c, roots)
    simple = ~jnp.isnan(roots) & (jnp.abs(slope) > tiny)
    x = jnp.where(jnp.isnan(roots), 0.5, roots)
    dp, _ = _horner(bernstein_to_power(dc), x)  # linear in dc
    return roots, jnp.where(simple, -dp / jnp.where(simple, slope, 1.0), 0.0)
