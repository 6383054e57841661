"""The rotation step for pose triples, in closed form.

For a pair (Q0, Q1, Q2) with quaternion tangents (u0, u2) at its ends, the G1 condition
of the two quadratic pieces is the paper's system (12). docs/theory.md (§2) also writes it as one 4x4 system

    Q2 = a u0 + b u2 + c Q0 + d Q1,
    λ1 = -c,  σ2 = 2b,  σ0 = 2a / c,  ρ1 = d / (1 - c),

admissible iff a < 0, b > 0, c < 0, d > 0. Solving that system by Cramer's rule directly
loses digits on dense data (its condition grows like h^-3), so the kernel follows the
paper's own route, in closed form: an orthonormal basis F of S = span(u0, Q2 - Q0, u2) by
twice-repeated Gram-Schmidt (a few dot products, no LAPACK), its unit normal n̂ (a
generalised cross product), ρ1 = n̂·Q0 / n̂·Q1 from (6), and Cramer's rule (12) on the
3x4 matrix F^T [u0, ΔQ0, ΔQ1, u2]. The whole kernel is a short, branch-free list of
multiply-adds that XLA fuses over any batch. Degenerate data (one fixed rotation axis,
constant orientation, all poses in S) are detected and solved by their closed forms; see
:class:`jaxmotion.PairStatus`.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float, Int

from ._small import cdot, components
from ._status import PARAMETER_RANGE, PairStatus

Vec = tuple[Array, Array, Array, Array]


def _norm(a: Vec) -> Array:
    sq = cdot(a, a)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _inv_norm(sq: Array) -> Array:
    """1 / sqrt(sq) where sq > 0, else 0 (finite gradients on both sides)."""
    pos = sq > 0
    return jnp.where(pos, lax.rsqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _lin(*terms: tuple[Array | float, Vec]) -> Vec:
    return tuple(sum(c * v[i] for c, v in terms) for i in range(4))  # type: ignore[return-value]


def _bivector(x: Vec, y: Vec) -> tuple[Array, ...]:
    """The six 2x2 minors (01, 02, 03, 12, 13, 23) of the 4x2 matrix [x, y]."""
    return (
        x[0] * y[1] - x[1] * y[0],
        x[0] * y[2] - x[2] * y[0],
        x[0] * y[3] - x[3] * y[0],
        x[1] * y[2] - x[2] * y[1],
        x[1] * y[3] - x[3] * y[1],
        x[2] * y[3] - x[3] * y[2],
    )


def _wedge(p: tuple[Array, ...], r: tuple[Array, ...]) -> Array:
    """det[x, y, z, w] from p = bivector(x, y), r = bivector(z, w) (Laplace expansion)."""
    return p[0] * r[5] - p[1] * r[4] + p[2] * r[3] + p[3] * r[2] - p[4] * r[1] + p[5] * r[0]


def det4(x: Vec, y: Vec, z: Vec, w: Vec) -> Array:
    """Determinant of the 4x4 matrix with columns x, y, z, w."""
    return _wedge(_bivector(x, y), _bivector(z, w))


def cross4(a: Vec, b: Vec, c: Vec) -> Vec:
    """Generalised cross product n of three 4-vectors: det[a, b, c, x] = n · x."""
    p = _bivector(a, b)
    return (
        -p[3] * c[3] + p[4] * c[2] - p[5] * c[1],
        p[1] * c[3] - p[2] * c[2] + p[5] * c[0],
        -p[0] * c[3] + p[2] * c[1] - p[4] * c[0],
        p[0] * c[2] - p[1] * c[1] + p[3] * c[0],
    )


def _det3(a: tuple[Array, Array, Array], b: tuple[Array, Array, Array], c: tuple[Array, Array, Array]) -> Array:
    return (
        a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])
    )


def _safe_div(num: Array, den: Array, ok: Array) -> Array:
    """num / den where ok, else 0 — with finite gradients on both sides."""
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def _fence(values: tuple[Array, ...]) -> Array:
    """Pack scalar fields into one ``(..., k)`` array behind a fusion fence.

    XLA CPU fuses a stack/concatenate of the kernel's outputs together with the kernel's
    whole expression DAG and then re-emits that DAG per output element: stacking the four
    parameters of 4 pairs took 0.26 s instead of 0.1 ms, and jacobians of the tuning
    objectives seconds (measured, jax 0.10). A one-hot sum (elementwise) followed by a
    product with the identity matrix (a dot, which XLA does not fuse into loops) avoids it
    for 2k^2 flops per element. Measured alternatives (10^5 pairs): a plain stack makes the
    construction 2x faster but a tuning call 1000x slower (115 s instead of 0.1 s); an
    optimisation barrier does not fence on XLA CPU; a stack followed by the dot is 2x slower.
    """
    k = len(values)
    dtype = values[0].dtype
    eye = jnp.eye(k, dtype=dtype)
    onehot = sum(c[..., None] * eye[i].reshape((1,) * c.ndim + (k,)) for i, c in enumerate(values))
    return onehot @ eye


def fence_array(x: Array) -> Array:
    """``x @ I``: the same values (a NaN or inf spreads to its row), computed once.

    A dot is the one operation XLA CPU does not fuse into its consumers, so whatever
    produced ``x`` is evaluated once into memory instead of inside every consumer (see
    :func:`_fence`). Used on the inputs of the construction when it runs as one program.
    """
    return x @ jnp.eye(x.shape[-1], dtype=x.dtype)


def tolerances(dtype) -> tuple[float, float]:
    """(singularity tolerance, classification tolerance) for a float dtype.

    A determinant of (12) counts as zero when it is <= 64 eps times the product of its
    columns' norms; degenerate data (S not 3-dimensional, poses in S, one fixed axis,
    constant orientation) are recognised by relative residuals <= sqrt(eps) in float64 and
    <= 32 eps in float32. sqrt(eps32) = 3.4e-4 classified smooth generic pairs as
    FIXED_AXIS or POSES_IN_SUBSPACE and flipped 2.5-7% of admissibility decisions at
    h = 0.1-0.4 (measured on 40 motions per h against 50 digits); eps^(2/3) = 2.4e-5 still
    flipped 1% at h = 0.2, 32 eps = 3.8e-6 none (``benchmarks/precision.py``).
    """
    eps = float(jnp.finfo(dtype).eps)
    return 64.0 * eps, (eps**0.5 if eps < 1e-10 else 32.0 * eps)


def solve_pairs(
    q0: Float[Array, "*batch 4"],
    q1: Float[Array, "*batch 4"],
    q2: Float[Array, "*batch 4"],
    u0: Float[Array, "*batch 4"],
    u2: Float[Array, "*batch 4"],
) -> tuple[dict[str, Array], Float[Array, "*batch 3 4"], Int[Array, " *batch"]]:
    """Solve the rotation step for a batch of pairs.

    **Arguments:** unit, sign-aligned quaternions ``q0, q1, q2`` (poses 2k, 2k+1, 2k+2) and
    quaternion tangents ``u0, u2`` at the even poses, all ``(..., 4)``, scalar first.

    **Returns:** ``(params, control, status)``: ``params`` maps ``rho1, sigma0, sigma2,
    lam1`` to ``(...)`` arrays; ``control (..., 3, 4)`` holds [Q01, ρ1 Q1, Q12], the middle
    control point of piece 0, the shared knot point and the middle control point of piece 1;
    ``status (...)`` int8 codes of :class:`PairStatus`.
    """
    fields = pair_fields(q0, q1, q2, u0, u2)
    packed = _fence(fields[:16])
    control = packed[..., :12].reshape(packed.shape[:-1] + (3, 4))
    params = {"rho1": packed[..., 12], "sigma0": packed[..., 13], "sigma2": packed[..., 14], "lam1": packed[..., 15]}
    return params, control, fields[16]


def pair_fields(
    q0: Float[Array, "*batch 4"],
    q1: Float[Array, "*batch 4"],
    q2: Float[Array, "*batch 4"],
    u0: Float[Array, "*batch 4"],
    u2: Float[Array, "*batch 4"],
) -> tuple[Array, ...]:
    """The kernel of :func:`solve_pairs`, field by field: 17 arrays of shape ``(...)``, the
    components of Q01, ρ1 Q1 and Q12 (4 each), ρ1, σ0, σ2, λ1 and the int8 status.

    Returning separate arrays lets XLA write each as it is computed; packing them into one
    array in the same program makes XLA CPU fuse the pack with the kernel (see
    :func:`_fence`). :func:`interpolate` called eagerly compiles this as a stage of its own.
    """
    dtype = q0.dtype
    tol, tol_c = tolerances(dtype)
    Q0, Q1, Q2, U0, U2 = map(components, (q0, q1, q2, u0, u2))

    finite = jnp.ones(q0.shape[:-1], bool)
    for v in (Q0, Q1, Q2, U0, U2):
        for comp in v:
            finite = finite & jnp.isfinite(comp)
    n_u0, n_u2 = _norm(U0), _norm(U2)

    d20 = _lin((1.0, Q2), (-1.0, Q0))
    d10 = _lin((1.0, Q1), (-1.0, Q0))

    # Orthonormal basis F = [f1, f2, f3] of S = span(u0, Q2 - Q0, u2): Gram-Schmidt, each
    # step done twice (stable for the nearly dependent columns of dense data; measured
    # within 30x of Householder QR against 50 digits, while the unpreconditioned 4x4 Cramer
    # route loses up to four more digits at h = 0.01). rank3 is False when S is not
    # 3-dimensional.
    basis: list[Vec] = []
    residuals = []
    for v in (U0, d20, U2):
        size_sq = cdot(v, v)
        for _ in range(2):
            for f in basis:
                v = _lin((1.0, v), (-cdot(v, f), f))
        res_sq = cdot(v, v)
        residuals.append(res_sq > (tol_c * tol_c) * size_sq)
        inv = _inv_norm(res_sq)
        basis.append(tuple(c * inv for c in v))
    rank3 = residuals[0] & residuals[1] & residuals[2]
    n_hat = cross4(*basis)  # unit normal of S: det[F, x] = n_hat · x

    # ρ1 from (6); ρ1 = 1 when Q0 and Q1 both lie in S (ρ1 is then free).
    nq0, nq1 = cdot(n_hat, Q0), cdot(n_hat, Q1)
    in_s = rank3 & (jnp.abs(nq0) <= tol_c) & (jnp.abs(nq1) <= tol_c)
    ok_rho = jnp.abs(nq1) > tol * jnp.abs(nq0)
    g_rho = jnp.where(in_s, 1.0, _safe_div(nq0, nq1, ok_rho & ~in_s))

    # Cramer's rule (12) on D = F^T [u0, ΔQ0, ΔQ1, u2].
    mid_g = tuple(g_rho * c for c in Q1)
    dq0 = _lin((1.0, mid_g), (-1.0, Q0))
    dq1 = _lin((1.0, Q2), (-1.0, mid_g))
    cu0, cq0, cq1, cu2 = (tuple(cdot(f, v) for f in basis) for v in (U0, dq0, dq1, U2))
    d1, d2, d3, d4 = _det3(cq0, cq1, cu2), _det3(cu0, cq1, cu2), _det3(cu0, cq0, cu2), _det3(cu0, cq0, cq1)
    d_scale = n_u0 * n_u2 * jnp.sqrt(jnp.maximum(cdot(dq0, dq0), cdot(dq1, dq1)))
    ok_d2 = jnp.abs(d2) > tol * d_scale
    ok_d3 = jnp.abs(d3) > tol * d_scale
    generic_ok = rank3 & (ok_rho | in_s) & ok_d2 & ok_d3
    inv_d3 = _safe_div(1.0, d3, ok_d3)  # one division for both quotients
    g_sigma0 = 2.0 * _safe_div(d1, d2, ok_d2)
    g_sigma2 = 2.0 * d4 * inv_d3
    g_lam = d2 * inv_d3
    # Constant orientation: zero tangents and equal quaternions.
    tol_c2 = tol_c * tol_c
    constant = (jnp.maximum(n_u0, n_u2) <= tol_c) & (jnp.maximum(cdot(d10, d10), cdot(d20, d20)) <= tol_c2)

    # One fixed axis: everything in the plane span(Q0, e), closed form with ρ1 = 1.
    p1 = _lin((1.0, Q1), (-cdot(Q1, Q0), Q0))
    p2 = _lin((1.0, Q2), (-cdot(Q2, Q0), Q0))
    sp1, sp2 = cdot(p1, p1), cdot(p2, p2)
    use1 = sp1 >= sp2
    perp = tuple(jnp.where(use1, a, b) for a, b in zip(p1, p2))
    perp_sq = jnp.maximum(sp1, sp2)
    inv_perp = _inv_norm(perp_sq)
    e = tuple(c * inv_perp for c in perp)

    def off_plane_sq(v: Vec) -> Array:
        w = _lin((1.0, v), (-cdot(v, Q0), Q0), (-cdot(v, e), e))
        return cdot(w, w)

    planar = (
        (perp_sq > 0)
        & (off_plane_sq(Q1) <= tol_c2)
        & (off_plane_sq(Q2) <= tol_c2)
        & (off_plane_sq(U0) <= tol_c2 * jnp.maximum(n_u0 * n_u0, 1.0))
        & (off_plane_sq(U2) <= tol_c2 * jnp.maximum(n_u2 * n_u2, 1.0))
    )
    # Angles alpha_i of Q_i = cos(alpha_i) Q0 + sin(alpha_i) e in the plane, used through
    # half-angle tangents only: tan(a/2) = sin a / (1 + cos a), by square roots and
    # divisions instead of atan2, tan, sin and cos. Sign-aligned poses keep |alpha| < pi.
    x1, y1, x2, y2 = cdot(Q1, Q0), cdot(Q1, e), cdot(Q2, Q0), cdot(Q2, e)
    r1 = jnp.sqrt(x1 * x1 + y1 * y1)
    r2_sq = x2 * x2 + y2 * y2
    inv_r2 = _inv_norm(r2_sq)
    r2 = r2_sq * inv_r2
    den0 = r1 + x1
    den1 = r1 * r2 + x1 * x2 + y1 * y2
    tan0 = _safe_div(y1, den0, den0 > 0)
    tan1 = _safe_div(x1 * y2 - y1 * x2, den1, den1 > 0)
    tau2 = tuple(c * inv_r2 for c in _lin((-y2, Q0), (x2, e)))
    u0e = cdot(U0, e)
    u2t = cdot(U2, tau2)
    ok_t0 = jnp.abs(tan0) > tol
    ok_u0 = jnp.abs(u0e) > tol * jnp.maximum(n_u0, tol)
    ok_u2 = jnp.abs(u2t) > tol * jnp.maximum(n_u2, tol)
    f_lam = jnp.where(ok_t0, _safe_div(tan1, tan0, ok_t0), -1.0)
    f_sigma0 = jnp.where(ok_u0, 2.0 * _safe_div(tan0, u0e, ok_u0), -1.0)
    f_sigma2 = jnp.where(ok_u2, 2.0 * _safe_div(tan1, u2t, ok_u2), -1.0)
    f_q01 = _lin((1.0, Q0), (tan0, e))
    f_q12 = _lin((1.0, Q2), (-tan1, tau2))

    # Select, in order of precedence: constant, fixed axis, poses in S, generic, fallback.
    # The branch index k is computed as sqrt(k^2): XLA CPU evaluates a sqrt once, into
    # memory, while it would recompute a cheap expression (these conditions are most of
    # the kernel) inside each of the 17 outputs' loops (the kernel 1.6-1.8x faster).
    branch_sq = jnp.where(
        constant, 0.0, jnp.where(planar, 1.0, jnp.where(generic_ok & in_s, 4.0, jnp.where(generic_ok, 9.0, 16.0)))
    ).astype(dtype)
    branch = jnp.sqrt(branch_sq)  # exact: 0, 1, 2, 3, 4
    is_const, is_planar, is_in_s, is_generic = (branch == k for k in range(4))
    taken = branch < 4
    one = jnp.ones_like(n_u0)
    rho = jnp.where(is_generic, g_rho, one)
    cramer = is_in_s | is_generic
    sigma0 = jnp.where(is_planar, f_sigma0, jnp.where(cramer, g_sigma0, one))
    sigma2 = jnp.where(is_planar, f_sigma2, jnp.where(cramer, g_sigma2, one))
    lam = jnp.where(is_planar, f_lam, jnp.where(cramer, g_lam, one))
    codes = [PairStatus.CONSTANT_ORIENTATION, PairStatus.FIXED_AXIS, PairStatus.POSES_IN_SUBSPACE, PairStatus.OK]
    code = jnp.full(rank3.shape, PairStatus.DEGENERATE_SUBSPACE, jnp.int8)  # incl. D2 = 0: λ1 = 0, σ0 infinite
    for is_k, c in zip((is_const, is_planar, is_in_s, is_generic), codes):
        code = jnp.where(is_k, jnp.int8(c), code)

    # Control points from the parameters, except the closed forms that give them directly.
    mid = tuple(rho * c for c in Q1)
    q01 = _lin((1.0, Q0), (0.5 * sigma0, U0))
    q12 = _lin((1.0, Q2), (-0.5 * sigma2, U2))
    q01 = tuple(jnp.where(is_planar, f, g) for f, g in zip(f_q01, q01))
    q12 = tuple(jnp.where(is_planar, f, g) for f, g in zip(f_q12, q12))
    q01 = tuple(jnp.where(is_const, a, b) for a, b in zip(Q0, q01))
    q12 = tuple(jnp.where(is_const, a, b) for a, b in zip(Q2, q12))

    # Admissibility of what was taken (the closed forms too): parameters in range, then signs.
    lo, hi = PARAMETER_RANGE
    extreme = ((jnp.minimum(jnp.minimum(rho, lam), jnp.minimum(sigma0, sigma2)) < lo)
               | (jnp.maximum(jnp.maximum(rho, lam), jnp.maximum(sigma0, sigma2)) > hi))
    code = jnp.where(taken & extreme, jnp.int8(PairStatus.PARAMETER_OUT_OF_RANGE), code)
    code = jnp.where(taken & ((sigma0 <= 0) | (sigma2 <= 0)), jnp.int8(PairStatus.SIGMA_NONPOSITIVE), code)
    code = jnp.where(taken & (lam <= 0), jnp.int8(PairStatus.LAMBDA_NONPOSITIVE), code)
    code = jnp.where(taken & (rho <= 0), jnp.int8(PairStatus.RHO_NONPOSITIVE), code)
    code = jnp.where(finite, code, jnp.int8(PairStatus.NONFINITE_INPUT))

    return (*q01, *mid, *q12, rho, sigma0, sigma2, lam, code)
