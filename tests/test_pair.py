import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest
from helpers import SmoothMotion, exact_pair, paper_qr_pair, qexp, qmul

from jaxmotion import PairStatus
from jaxmotion._pair import cross4, det4, solve_pairs


def _split(x):
    return tuple(jnp.asarray(x)[..., i] for i in range(4))


def test_det4_and_cross4_against_numpy():
    rng = np.random.default_rng(0)
    a, b, c, d = rng.normal(size=(4, 20, 4))
    got = np.asarray(det4(*map(_split, (a, b, c, d))))
    want = np.linalg.det(np.stack([a, b, c, d], axis=-1))  # |want| in [0.2, 11]
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-14)  # measured 2.7e-15
    n = np.stack(cross4(*map(_split, (a, b, c))), axis=-1)
    np.testing.assert_allclose(np.sum(n * d, axis=-1), want, rtol=0, atol=2e-14)  # measured 3.6e-15


def _smooth_pairs(h, count=200, seed=1):
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(count):
        m = SmoothMotion(rng)
        _, q, _, u = m.samples(h, 3, start=rng.uniform(-1, 1))
        rows.append((q[0], q[1], q[2], u[0], u[2]))
    return [np.stack(c) for c in zip(*rows)]


@pytest.mark.parametrize("h", [0.3, 0.1, 0.03])
def test_closed_form_error_stays_within_the_paper_qr_routes(h):
    q0, q1, q2, u0, u2 = _smooth_pairs(h, count=60)
    params, control, status = solve_pairs(*map(jnp.asarray, (q0, q1, q2, u0, u2)))
    assert np.all(np.asarray(status) == PairStatus.OK)
    ref = np.array([paper_qr_pair(*row) for row in zip(q0, q1, q2, u0, u2)])
    exact = np.array([exact_pair(*row) for row in zip(q0, q1, q2, u0, u2)])
    # The system's condition grows like h^-3 (docs/theory.md, §7): both routes lose digits as h shrinks
    # (Householder QR: up to 6e-13 at h = 0.3, 2e-10 at 0.1, 1.4e-8 at 0.03, relative, against
    # 50 digits). The closed form's error, measured in units of QR's: ρ1, (6) in both routes, at
    # most 0.93; σ0, σ2, λ1 (Gram-Schmidt and Cramer) 13-15 at h = 0.3, 0.45-0.52 at h <= 0.1.
    # (The agreement of the two routes with each other follows from these bounds.)
    for k, name in enumerate(["rho1", "sigma0", "sigma2", "lam1"]):
        factor = 30 if h == 0.3 and name != "rho1" else 3
        ours = np.asarray(params[name])
        err_ours = np.abs(ours - exact[:, k]) / np.abs(exact[:, k])
        err_qr = np.abs(ref[:, k] - exact[:, k]) / np.abs(exact[:, k])
        assert err_ours.max() <= 1e-14 + factor * err_qr.max(), (name, err_ours.max(), err_qr.max())


def test_solution_satisfies_the_g1_equation():
    q0, q1, q2, u0, u2 = _smooth_pairs(0.2)
    # Random, non-tangent u: the 4x4 system holds for any data.
    rng = np.random.default_rng(5)
    u0 = u0 + 0.1 * rng.normal(size=u0.shape)
    params, control, status = solve_pairs(*map(jnp.asarray, (q0, q1, q2, u0, u2)))
    q01, mid, q12 = (np.asarray(control[:, i]) for i in range(3))
    lam = np.asarray(params["lam1"])[:, None]
    rho = np.asarray(params["rho1"])[:, None]
    # The control points are the parameters' (measured: equal to the last bit; one rounding
    # allowed), so the G1 equation Q12 - ρ1 Q1 = λ1 (ρ1 Q1 - Q01), 4 equations in the 4
    # parameters, is the system: its residual measured 1.9e-16 (|Q12 - ρ1 Q1| <= 0.52).
    np.testing.assert_array_equal(mid, rho * q1)
    np.testing.assert_allclose(q01, q0 + 0.5 * np.asarray(params["sigma0"])[:, None] * u0, rtol=0, atol=2e-16)
    np.testing.assert_allclose(q12, q2 - 0.5 * np.asarray(params["sigma2"])[:, None] * u2, rtol=0, atol=2e-16)
    np.testing.assert_allclose(q12 - mid, lam * (mid - q01), rtol=0, atol=1e-15)
    ok = np.asarray(status) == PairStatus.OK
    x = np.stack([np.asarray(params[k]) for k in ("rho1", "lam1", "sigma0", "sigma2")])
    positive = np.all(x > 0, axis=0)
    in_range = np.all((x >= 1e-3) & (x <= 1e3), axis=0)  # PARAMETER_RANGE, as the docs state it
    np.testing.assert_array_equal(ok, in_range)
    extreme = positive & ~in_range  # positive, but the motion would all but stop or race at a knot
    assert extreme.sum() >= 1  # these random tangents make some (3 of 200)
    np.testing.assert_array_equal(np.asarray(status)[extreme], PairStatus.PARAMETER_OUT_OF_RANGE)


def _circle(alphas, axis, q_ref):
    """Quaternions of rotations about one fixed axis: exp(α axis) ⊗ q_ref; tangents d/dα."""
    axis = axis / np.linalg.norm(axis)
    q = np.stack([qmul(qexp(a * axis), q_ref) for a in alphas])
    du = np.stack([qmul(np.concatenate([[0.0], axis]), qq) for qq in q])
    return q, du


def test_fixed_axis_closed_form_is_exact_rotation_path():
    rng = np.random.default_rng(2)
    q_ref = rng.normal(size=4)
    q_ref /= np.linalg.norm(q_ref)
    alphas = np.array([0.0, 0.3, 0.75])
    q, du = _circle(alphas, rng.normal(size=3), q_ref)
    params, control, status = solve_pairs(*map(jnp.asarray, (q[0], q[1], q[2], 0.4 * du[0], 2.0 * du[2])))
    assert int(status) == PairStatus.FIXED_AXIS
    assert float(params["rho1"]) == 1.0
    # measured errors: λ1 8.9e-16, σ0 5.6e-16, σ2 0 (relative)
    np.testing.assert_allclose(float(params["lam1"]), np.tan(0.45 / 2) / np.tan(0.3 / 2), rtol=5e-15)
    # σ u / 2 reaches the tangent lines' intersection: tan(Δα/2) along the unit tangent
    np.testing.assert_allclose(float(params["sigma0"]) * 0.4 / 2, np.tan(0.15), rtol=5e-15)
    np.testing.assert_allclose(float(params["sigma2"]) * 2.0 / 2, np.tan(0.225), rtol=5e-15)
    # the middle pose is interpolated: the pieces meet at Q1 itself (ρ1 = 1)
    q01, mid, q12 = (np.asarray(control[i]) for i in range(3))
    np.testing.assert_array_equal(mid, q[1])
    # every point of both quadratic pieces lies on the great circle through Q0, Q1, Q2
    # (measured off it by 7.8e-16) and runs along it from pose to pose, the short way
    s = np.linspace(0, 1, 11)[:, None]
    basis = np.stack([q[0], q[1]], axis=1)
    e = q[1] - (q[1] @ q[0]) * q[0]
    e /= np.linalg.norm(e)
    for (a, b, c), (start, end) in zip(((q[0], q01, mid), (mid, q12, q[2])), ((0.0, 0.3), (0.3, 0.75))):
        pts = (1 - s) ** 2 * a + 2 * s * (1 - s) * b + s**2 * c
        proj = basis @ np.linalg.lstsq(basis, pts.T, rcond=None)[0]
        np.testing.assert_allclose(proj.T, pts, rtol=0, atol=5e-15)
        angle = np.arctan2(pts @ e, pts @ q[0])
        assert np.all(np.diff(angle) > 0), angle
        np.testing.assert_allclose(angle[[0, -1]], [start, end], rtol=0, atol=3e-15)  # measured 5.0e-16


def test_constant_orientation():
    q = np.array([0.5, 0.5, -0.5, 0.5])
    z = np.zeros(4)
    params, control, status = solve_pairs(*map(jnp.asarray, (q, q, q, z, z)))
    assert int(status) == PairStatus.CONSTANT_ORIENTATION
    np.testing.assert_array_equal(np.asarray(control), np.stack([q, q, q]))
    assert all(float(params[k]) == 1.0 for k in ("rho1", "sigma0", "sigma2", "lam1"))


def test_poses_in_subspace_choose_rho_one_and_solve_in_s():
    # Rotations with axes in the xy-plane and no z-part: every quaternion has q3 = 0,
    # so Q0, Q1, Q2, u0, u2 all lie in the 3-space S = {q3 = 0}.
    rng = np.random.default_rng(4)
    m = SmoothMotion(rng)
    _, q, _, u = m.samples(0.2, 3)
    q[..., 3] = 0.0
    u[..., 3] = 0.0
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    params, control, status = solve_pairs(*map(jnp.asarray, (q[0], q[1], q[2], u[0], u[2])))
    assert int(status) == PairStatus.POSES_IN_SUBSPACE
    assert float(params["rho1"]) == 1.0
    # The reference: with ρ1 = 1, Q01 = Q0 + σ0 u0 / 2, Q12 = Q2 - σ2 u2 / 2 and
    # Q12 - Q1 = λ1 (Q1 - Q01) are Q2 - Q1 = [Q1 - Q0, -u0, u2] (λ1, λ1 σ0 / 2, σ2 / 2), three
    # equations in S's coordinates (q0, q1, q2), solved here in 50 digits from the inputs.
    mpmath.mp.dps = 50
    mq, mu = ([[mpmath.mpf(float(x)) for x in row] for row in v] for v in (q, u))
    x = mpmath.lu_solve(mpmath.matrix([[mq[1][r] - mq[0][r], -mu[0][r], mu[2][r]] for r in range(3)]),
                        mpmath.matrix([mq[2][r] - mq[1][r] for r in range(3)]))
    want = {"lam1": float(x[0]), "sigma0": float(2 * x[1] / x[0]), "sigma2": float(2 * x[2])}
    for name, value in want.items():  # measured 2.5e-16 (λ1), 1.2e-16 (σ0), 0 (σ2) relative
        np.testing.assert_allclose(float(params[name]), value, rtol=1e-15, err_msg=name)
    # the control points are those of the parameters: mid = Q1 exactly, Q01 and Q12 at the
    # reference's σ0, σ2 (measured 2.8e-17 and 0 off)
    q01, mid, q12 = (np.asarray(control[i]) for i in range(3))
    np.testing.assert_array_equal(mid, q[1])
    np.testing.assert_allclose(q01, q[0] + 0.5 * want["sigma0"] * u[0], rtol=0, atol=2e-16)
    np.testing.assert_allclose(q12, q[2] - 0.5 * want["sigma2"] * u[2], rtol=0, atol=2e-16)


def test_status_explains_failures():
    q0, q1, q2, u0, u2 = _smooth_pairs(0.2, count=4)
    bad = [
        (q0[0], -q1[0], q2[0], u0[0], u2[0]),  # unaligned middle quaternion: ρ1 < 0
        (q0[1], q1[1], q2[1], -u0[1], u2[1]),  # reversed start tangent
        (q0[2], q1[2], q2[2], u0[2], -u2[2]),  # reversed end tangent
        (q0[3], q1[3] * np.nan, q2[3], u0[3], u2[3]),
        (q0[0], q1[0], q2[0], 0 * u0[0], u2[0]),  # start from rest: singular
    ]
    cols = [jnp.asarray(np.stack(c)) for c in zip(*bad)]
    params, control, status = solve_pairs(*cols)
    status = [PairStatus(int(s)) for s in np.asarray(status)]
    assert status[0] == PairStatus.RHO_NONPOSITIVE
    assert status[1] in (PairStatus.SIGMA_NONPOSITIVE, PairStatus.LAMBDA_NONPOSITIVE)
    assert status[2] in (PairStatus.SIGMA_NONPOSITIVE, PairStatus.LAMBDA_NONPOSITIVE)
    assert status[3] == PairStatus.NONFINITE_INPUT
    assert status[4] == PairStatus.DEGENERATE_SUBSPACE
    # every pair but the NaN one carries finite values
    finite = np.isfinite(np.asarray(control)).all(axis=(-1, -2))
    np.testing.assert_array_equal(finite, [True, True, True, False, True])
    for k in params:
        assert np.isfinite(np.asarray(params[k])[[0, 1, 2, 4]]).all()


def test_kernel_is_fusable_no_custom_calls():
    q0, q1, q2, u0, u2 = _smooth_pairs(0.2, count=8)
    hlo = jax.jit(solve_pairs).lower(*map(jnp.asarray, (q0, q1, q2, u0, u2))).as_text()
    assert "custom_call" not in hlo and "while" not in hlo
