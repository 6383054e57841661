import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion, closest_distance, qexp, qmul
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxmotion as jm
from jaxmotion import PairStatus


def _data(seed=0, h=0.15, n=9, exact=False):
    m = SmoothMotion(np.random.default_rng(seed))
    p, q, dp, dq = m.samples(h, n)
    if exact:
        return p, q, dict(tangents=dp[::2], quat_tangents=dq[::2], mid_tangents=dp[1::2])
    return p, q, {}


def _knots(motion):
    return jnp.arange(motion.num_segments + 1, dtype=jnp.float64)


@pytest.mark.parametrize("exact", [False, True])
def test_interpolates_every_pose(exact):
    p, q, kw = _data(exact=exact)
    scale = np.where(np.arange(len(q)) % 3 == 0, -2.5, 0.7)[:, None]  # any norm and sign
    q = q * scale
    if exact:  # derivative data belong to the quaternions as passed in
        kw["quat_tangents"] = kw["quat_tangents"] * scale[::2]
    motion = jm.interpolate(p, q, quat_norm_tolerance=None, **kw)
    assert motion.admissible.all()
    pos_err, rot_err = jm.interpolation_error(motion, p, q)
    assert float(pos_err.max()) <= 3e-15 and float(rot_err.max()) <= 5e-15  # needs 2.3e-16, 5.4e-16
    np.testing.assert_allclose(np.asarray(motion.rotation(_knots(motion))),
                               np.asarray(jm.rotation_matrix(q)), rtol=0, atol=2e-15)  # need 2.2e-16


def _parallel_positive(a, b):
    """b = c a with c > 0, up to 1e-14 of the largest |b| (need 1.6e-15)."""
    c = np.sum(a * b, -1) / np.sum(a * a, -1)
    np.testing.assert_allclose(b, c[..., None] * a, rtol=0, atol=1e-14 * np.abs(b).max())
    assert np.all(c > 0), c
    return c


def test_interpolates_tangent_directions_with_positive_factors():
    p, q, kw = _data(exact=True)
    motion = jm.interpolate(p, q, **kw)
    from jaxmotion import _bernstein as bz

    even = jnp.arange(0, motion.num_segments + 1, 2, dtype=jnp.float64)
    # q' at the even knots: right limits, the left limit at the end
    seg = jnp.clip(jnp.arange(0, motion.num_segments + 1, 2), 0, motion.num_segments - 1)
    s = jnp.where(jnp.arange(0, motion.num_segments + 1, 2) == motion.num_segments, 1.0, 0.0)
    dq = bz.evaluate(bz.derivative(motion.quat_control[seg]), s)
    sig_q = _parallel_positive(np.asarray(kw["quat_tangents"]), np.asarray(dq))
    sig_v = _parallel_positive(np.asarray(kw["tangents"]), np.asarray(motion.velocity(even)))
    # one σ for rotation and translation
    np.testing.assert_allclose(sig_q, sig_v, rtol=5e-14)  # need 5.7e-15
    np.testing.assert_allclose(sig_q[:-1], np.asarray(motion.sigma0), rtol=2e-15)  # need 2.2e-16
    np.testing.assert_allclose(sig_q[-1], np.asarray(motion.sigma2)[-1], rtol=2e-15)
    # the odd tangents are matched exactly from the left (1e-9 before the knot: need 1.2e-8)
    odd = jnp.arange(1, motion.num_segments, 2, dtype=jnp.float64) - 1e-9
    np.testing.assert_allclose(np.asarray(motion.velocity(odd)), kw["mid_tangents"], rtol=1e-7)


@pytest.mark.parametrize("exact", [False, True])
def test_g1_with_one_factor_for_rotation_and_translation(exact):
    p, q, kw = _data(seed=3, exact=exact, n=11)
    motion = jm.interpolate(p, q, **kw)
    assert motion.admissible.all()
    left, right = motion.knot_derivatives()
    left, right = np.asarray(left), np.asarray(right)
    lam_v = np.sum(left[:, :3] * right[:, :3], -1) / np.sum(left[:, :3] ** 2, -1)
    lam_r = np.sum(left[:, 3:] * right[:, 3:], -1) / np.sum(left[:, 3:] ** 2, -1)
    np.testing.assert_allclose(lam_v, lam_r, rtol=1e-13)  # need 1.6e-14
    assert np.all(lam_v > 0)
    check = jm.g1_check(motion)
    assert float(check.defect.max()) <= 2e-13  # need 2e-14
    # odd knots: λ_{2k+1}; even knots between pairs: σ0(k) / σ2(k-1)
    np.testing.assert_allclose(np.asarray(check.factor)[0::2], np.asarray(motion.lam1), rtol=3e-14)  # need 4e-15
    np.testing.assert_allclose(np.asarray(check.factor)[1::2],
                               np.asarray(motion.sigma0[1:] / motion.sigma2[:-1]), rtol=3e-14)  # need 3.4e-15


def test_g1_check_detects_a_kink_at_its_knot_and_only_there():
    p, q, _ = _data()
    motion = jm.interpolate(p, q)
    nc = motion.numerator_control.at[2, 1].add(0.3)  # move an inner control point of segment 2
    bent = jm.Motion(motion.quat_control, nc, motion.origins, motion.rho1, motion.sigma0, motion.sigma2, motion.lam1,
                     motion.admissible, motion.status)
    defect = np.asarray(jm.g1_check(bent).defect)
    assert defect[1] > 0.3, defect  # 0.94 (0.85-0.995 on seeds 0-2); knot 2, where segment 2 starts
    assert np.delete(defect, 1).max() <= 3e-14, defect  # the others as G1 as before (need 2.6e-15)


@pytest.mark.parametrize("scale", [1e-200, 1e200])
def test_diagnostics_hold_at_extreme_position_scales(scale):
    # the checks scale before squaring: at 1e200 the squared derivatives would overflow, at
    # 1e-200 underflow, and g1_check would report no G1 factor
    p, q, _ = _data()
    motion = jm.interpolate(scale * p, q)
    check = jm.g1_check(motion)
    assert float(check.defect.max()) <= 2e-13  # need 2.1e-14
    np.testing.assert_allclose(np.asarray(check.factor)[0::2], np.asarray(motion.lam1), rtol=2e-14)  # need 2.3e-15
    pos_err, rot_err = jm.interpolation_error(motion, scale * p, q)
    assert np.isfinite(np.asarray(pos_err)).all()
    assert float(pos_err.max()) <= 2e-15 * scale and float(rot_err.max()) <= 4e-15  # needs 2e-16 scale, 4.2e-16


def _random_unit_quaternion(rng):
    g = rng.normal(size=4)
    return g / np.linalg.norm(g)


def test_equivariant_under_rigid_change_of_fixed_frame():
    p, q, kw = _data(seed=5, exact=True)
    motion = jm.interpolate(p, q, **kw)
    rng = np.random.default_rng(9)
    g = _random_unit_quaternion(rng)
    rg = np.asarray(jm.rotation_matrix(g))
    c = rng.normal(size=3) * 10
    p2 = p @ rg.T + c
    q2 = qmul(np.broadcast_to(g, q.shape), q)
    kw2 = dict(tangents=kw["tangents"] @ rg.T, mid_tangents=kw["mid_tangents"] @ rg.T,
               quat_tangents=qmul(np.broadcast_to(g, kw["quat_tangents"].shape), kw["quat_tangents"]))
    moved = jm.interpolate(p2, q2, **kw2)
    np.testing.assert_array_equal(np.asarray(moved.status), np.asarray(motion.status))
    # needs: parameters 2.9e-12 relative; positions (|C| up to 12) 1.3e-13, rotations 2e-13
    for name in ("rho1", "sigma0", "sigma2", "lam1"):
        np.testing.assert_allclose(np.asarray(getattr(moved, name)), np.asarray(getattr(motion, name)), rtol=3e-11)
    t = jnp.linspace(0, motion.num_segments, 97)
    np.testing.assert_allclose(np.asarray(moved.position(t)), np.asarray(motion.position(t)) @ rg.T + c, rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(np.asarray(moved.rotation(t)), rg @ np.asarray(motion.rotation(t)), rtol=0, atol=2e-12)
    # default estimates are equivariant too (needs 1.5e-13, 1.3e-13)
    a, b = jm.interpolate(p, q), jm.interpolate(p2, q2)
    np.testing.assert_allclose(np.asarray(b.position(t)), np.asarray(a.position(t)) @ rg.T + c, rtol=0, atol=1.5e-12)
    np.testing.assert_allclose(np.asarray(b.rotation(t)), rg @ np.asarray(a.rotation(t)), rtol=0, atol=1.5e-12)


def test_time_reversal_gives_the_reversed_motion():
    p, q, _ = _data(seed=7)
    fwd = jm.interpolate(p, q)
    rev = jm.interpolate(p[::-1], q[::-1])
    n = fwd.num_segments
    t = jnp.linspace(0, n, 101)
    # needs: positions and rotations 4.4e-14 and 8e-14, parameters 1.3e-12 and 9.5e-13
    np.testing.assert_allclose(np.asarray(rev.position(n - t)), np.asarray(fwd.position(t)), rtol=0, atol=5e-13)
    np.testing.assert_allclose(np.asarray(rev.rotation(n - t)), np.asarray(fwd.rotation(t)), rtol=0, atol=5e-13)
    np.testing.assert_allclose(np.asarray(rev.lam1[::-1]), 1 / np.asarray(fwd.lam1), rtol=1e-11)
    np.testing.assert_allclose(np.asarray(rev.sigma0[::-1]), np.asarray(fwd.sigma2), rtol=1e-11)


@pytest.mark.parametrize("batch", [(), (1,), (3, 2)])
def test_batch_axes_equal_one_motion_at_a_time(batch):
    count = int(np.prod(batch)) if batch else 1
    rows = [_data(seed=s, n=7) for s in range(count)]
    p = np.stack([r[0] for r in rows]).reshape(batch + (7, 3))
    q = np.stack([r[1] for r in rows]).reshape(batch + (7, 4))
    motion = jm.interpolate(p, q)
    assert motion.batch_shape == batch and motion.quat_control.shape == batch + (6, 3, 4)
    assert motion.numerator_control.shape == batch + (6, 5, 3) and motion.rho1.shape == batch + (3,)
    t = jnp.array([[0.0, 0.5], [3.3, 6.0]])
    out = np.asarray(motion.position(t)).reshape((count, 2, 2, 3))
    rot = np.asarray(motion.rotation(t)).reshape((count, 2, 2, 3, 3))
    for i, (pi, qi, _) in enumerate(rows):  # need 0 (bit-identical, also with JAXMOTION_NATIVE=0): a few ulps
        single = jm.interpolate(pi, qi)
        np.testing.assert_allclose(out[i], np.asarray(single.position(t)), rtol=2e-15, atol=1e-15)
        np.testing.assert_allclose(rot[i], np.asarray(single.rotation(t)), rtol=2e-15, atol=1e-15)


def test_vmap_and_jit_match_leading_axes():
    rows = [_data(seed=s, n=9) for s in range(4)]
    p = jnp.asarray(np.stack([r[0] for r in rows]))
    q = jnp.asarray(np.stack([r[1] for r in rows]))
    direct = jm.interpolate(p, q)  # eagerly: three compiled stages
    vm = jax.vmap(jm.interpolate)(p, q)  # traced: one program
    jt = jax.jit(jm.interpolate)(p, q)
    for a, b in zip(jax.tree_util.tree_leaves(vm), jax.tree_util.tree_leaves(jt)):  # need 0: a few ulps
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-15, atol=1e-15)
    # The eager construction (the compiled kernel) and the one program round differently
    # (XLA contracts multiply-adds per fusion): they agree to the parameters' rounding error.
    # Needed here 3.0e-12 (the precision law at the median step, 5.2e-12, is of that order;
    # over 9 other sets of 4 seeds 2.2e-13-1.1e-12, and one at 2.5e-10, a near-singular pair).
    rtol = 1e-11
    np.testing.assert_array_equal(np.asarray(direct.status), np.asarray(jt.status))
    for a, b in zip(jax.tree_util.tree_leaves(direct), jax.tree_util.tree_leaves(jt)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=rtol * np.abs(np.asarray(b)).max())
    t = jnp.linspace(0, 8, 5)
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda mo: mo.position(t))(direct)),
                               np.asarray(direct.position(t)), rtol=2e-15)  # need 0


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), h=st.sampled_from([0.05, 0.1, 0.2]),
       pairs=st.integers(1, 6), batch=st.sampled_from([(), (1,), (3, 2)]))
def test_property_smooth_samples_interpolate_and_are_g1(seed, h, pairs, batch):
    rng = np.random.default_rng(seed)
    n = 2 * pairs + 1
    count = int(np.prod(batch)) if batch else 1
    data = [SmoothMotion(rng).samples(h, n) for _ in range(count)]
    p = np.stack([d[0] for d in data]).reshape(batch + (n, 3))
    q = np.stack([d[1] for d in data]).reshape(batch + (n, 4))
    motion = jm.interpolate(p, q)
    pos_err, rot_err = jm.interpolation_error(motion, p, q)
    assert float(pos_err.max()) <= 1e-14 and float(rot_err.max()) <= 5e-15  # needs 1.3e-15, 7.9e-16 (30 examples)
    assert np.isfinite(np.asarray(motion.quat_control)).all()
    assert np.isfinite(np.asarray(motion.numerator_control)).all()
    adm = np.asarray(motion.admissible)
    np.testing.assert_array_equal(adm, np.asarray(motion.status) <= PairStatus.POSES_IN_SUBSPACE)
    # G1 wherever both neighbouring pairs are admissible
    defect = np.asarray(jm.g1_check(motion).defect).reshape((count, 2 * pairs - 1))
    ok = np.repeat(adm.reshape(count, pairs), 2, axis=-1)
    knot_ok = ok[:, :-1] & ok[:, 1:]
    assert np.all(defect[knot_ok] <= 3e-13)  # need 3.4e-14


def _curve_distance(curve, points, s0, steps=6, d=1e-4):
    """Distance from each point to the curve s -> curve(s), by Newton steps on the
    foot-point condition (curve(s) - p) · curve'(s) = 0 started at s0."""
    s = s0.copy()
    for _ in range(steps):
        c, cp, cm = curve(s), curve(s + d), curve(s - d)
        d1 = (cp - cm) / (2 * d)
        d2 = (cp - 2 * c + cm) / d**2
        diff = (c - points).reshape(len(s), -1)
        d1, d2 = d1.reshape(len(s), -1), d2.reshape(len(s), -1)
        g = np.sum(diff * d1, -1)
        dg = np.sum(d1 * d1, -1) + np.sum(diff * d2, -1)
        s = s - g / dg
    return np.linalg.norm((curve(s) - points).reshape(len(s), -1), axis=-1)


def _max_errors(seed, h, exact):
    """Geometric errors (the scheme reparametrises): distances of the origin's path, of the
    rotation path (in matrix space) and of a body point's path to the true ones."""
    m = SmoothMotion(np.random.default_rng(seed))
    n = 2 * int(round(1.0 / h)) + 1
    p, q, dp, dq = m.samples(h, n)
    kw = dict(tangents=dp[::2], quat_tangents=dq[::2]) if exact else {}
    motion = jm.interpolate(p, q, **kw)
    assert motion.admissible.all()
    fine = np.linspace(0, n - 1, 10 * (n - 1) + 1)
    s0 = fine * h
    body = np.array([0.3, -0.2, 0.5])
    rot = lambda s: np.asarray(jm.rotation_matrix(m.quaternion(s)))  # noqa: E731
    pos_err = _curve_distance(m.position, np.asarray(motion.position(fine)), s0).max()
    rot_err = _curve_distance(rot, np.asarray(motion.rotation(fine)), s0).max()
    body_err = _curve_distance(lambda s: m.position(s) + rot(s) @ body,
                               np.asarray(motion.points(fine, body[None]))[:, 0], s0).max()
    return pos_err, rot_err, body_err


def test_float32_inputs_give_a_float32_motion_through_the_poses_to_float32_rounding():
    """Coarse data (h_q ~ 0.45, no PrecisionWarning). Needed: positions 0.31 eps |C| (<= 1.61
    over seeds 1-7), rotations 1.2 eps (<= 2.3), eps = float32's."""
    p, q, _ = _data(h=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        motion = jm.interpolate(np.float32(p), np.float32(q))
    assert motion.quat_control.dtype == jnp.float32 and motion.numerator_control.dtype == jnp.float32
    assert motion.admissible.all()
    eps = float(np.finfo(np.float32).eps)
    pos_err, rot_err = jm.interpolation_error(motion, p, q)
    assert float(pos_err.max()) <= 2 * eps * np.abs(p).max() and float(rot_err.max()) <= 4 * eps


def test_constant_orientation_gives_cubic_hermite_positions():
    p, q, _ = _data(n=7)
    q = np.broadcast_to(q[0], q.shape)
    motion = jm.interpolate(p, q)
    assert np.all(np.asarray(motion.status) == PairStatus.CONSTANT_ORIENTATION)
    t = jnp.linspace(0, 6, 31)
    np.testing.assert_allclose(np.asarray(motion.quaternion(t)), np.broadcast_to(q[0], (31, 4)), rtol=0,
                               atol=1e-15)  # need 2.2e-16
    pos_err, _ = jm.interpolation_error(motion, p, q)
    assert float(pos_err.max()) <= 3e-15  # need 2.5e-16
    assert float(jm.g1_check(motion).defect.max()) <= 5e-14  # need 7.3e-15
    # the closed form (docs/theory.md, §5): σ = λ = ρ1 = 1 and positions cubic in each segment: a
    # constant quaternion (equal control points, so |q|^2 constant) over a quartic numerator
    # whose control points' fourth difference vanishes (need 3.9e-16; third ones: 3e-4)
    for name in ("rho1", "sigma0", "sigma2", "lam1"):
        np.testing.assert_array_equal(np.asarray(getattr(motion, name)), 1.0)
    qc, w = np.asarray(motion.quat_control), np.asarray(motion.numerator_control)
    np.testing.assert_array_equal(qc, np.broadcast_to(qc[:, :1], qc.shape))
    assert np.abs(w[:, 0] - 4 * w[:, 1] + 6 * w[:, 2] - 4 * w[:, 3] + w[:, 4]).max() <= 4e-15


def test_fixed_axis_motion_rotates_about_that_axis():
    axis = np.array([0.2, -0.5, 0.8])
    axis /= np.linalg.norm(axis)
    alphas = 0.4 * np.arange(9) + 0.02 * np.arange(9) ** 2
    q = np.stack([qexp(0.5 * a * axis) for a in alphas])
    p = np.stack([np.sin(alphas), np.cos(alphas), alphas], -1)
    motion = jm.interpolate(p, q)
    assert np.all(np.asarray(motion.status) == PairStatus.FIXED_AXIS)
    t = jnp.linspace(0, 8, 81)
    rot = np.asarray(motion.rotation(t))
    np.testing.assert_allclose(rot @ axis, np.broadcast_to(axis, (81, 3)), rtol=0, atol=3e-15)  # need 3.3e-16
    _, rot_err = jm.interpolation_error(motion, p, q)
    assert float(rot_err.max()) <= 3e-15  # need 2.5e-16
    assert float(jm.g1_check(motion).defect.max()) <= 3e-14  # need 2.8e-15


def test_poses_in_subspace_motion():
    rng = np.random.default_rng(5)
    p, q, _, _ = SmoothMotion(rng).samples(0.15, 9)
    q[..., 3] = 0.0  # rotation axes in the xy-plane: every quaternion in {q3 = 0}
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    motion = jm.interpolate(p, q)
    assert np.all(np.asarray(motion.status) == PairStatus.POSES_IN_SUBSPACE)
    pos_err, rot_err = jm.interpolation_error(motion, p, q)
    assert float(max(pos_err.max(), rot_err.max())) <= 5e-15  # need 5e-16
    assert float(jm.g1_check(motion).defect.max()) <= 2e-14  # need 2e-15


def test_inadmissible_pair_still_interpolates_and_is_flagged():
    p, q, kw = _data(exact=True)
    u = kw["quat_tangents"].copy()
    u[1] *= -1  # a backwards tangent at pose 2
    motion = jm.interpolate(p, q, quat_tangents=u)
    assert not bool(motion.admissible[0]) and not bool(motion.admissible[1])
    assert bool(motion.admissible[2])
    pos_err, rot_err = jm.interpolation_error(motion, p, q)
    assert float(max(pos_err.max(), rot_err.max())) <= 5e-15  # need 4.9e-16
    assert np.isfinite(np.asarray(motion.position(jnp.linspace(0, 8, 41)))).all()


@pytest.mark.parametrize("exact", [False, True])
def test_convergence_orders_as_h_goes_to_zero(exact):
    """Geometric distance of the true half-step poses to the interpolant, 6 smooth motions of
    21 poses each, h = 0.1 ... 0.0125. With the default estimates the origin path converges
    like h^4 (measured 4.36), rotation and a body point's path like h^3 (3.26, 3.43).
    Exact even tangents with estimated odd ones mix accuracies: 3.34, 3.23, 3.39."""
    motions = [SmoothMotion(np.random.default_rng(40 + i)) for i in range(6)]
    tt = np.arange(0.5, 20, 1.0)
    body = np.array([0.3, -0.2, 0.5])
    hs = np.array([0.1, 0.05, 0.025, 0.0125])
    errors = []
    for h in hs:
        data = [m.samples(h, 21, start=0.3 * i) for i, m in enumerate(motions)]
        pos, quat = np.array([d[0] for d in data]), np.array([d[1] for d in data])
        kw = dict(tangents=np.array([d[2][::2] for d in data]), quat_tangents=np.array([d[3][::2] for d in data]))
        motion = jm.interpolate(pos, quat, **(kw if exact else {}))
        true_pos = np.array([m.position(0.3 * i + h * tt) for i, m in enumerate(motions)])
        true_quat = np.array([m.quaternion(0.3 * i + h * tt) for i, m in enumerate(motions)])
        true_body = true_pos + np.einsum("kpij,j->kpi", np.asarray(jm.rotation_matrix(jnp.asarray(true_quat))), body)
        sign = np.sign(np.sum(np.asarray(jax.vmap(lambda mm: mm.quaternion(tt))(motion)) * true_quat, -1))[..., None]

        def per_motion(f):
            return lambda t: jax.vmap(f)(motion, jnp.asarray(t))

        centre = np.broadcast_to(tt, true_pos.shape[:2])
        errors.append([np.median(closest_distance(per_motion(f), centre, target)) for f, target in (
            (lambda mm, t: mm.position(t), true_pos),
            (lambda mm, t: mm.quaternion(t), true_quat * sign),
            (lambda mm, t: mm.points(t, body), true_body),
        )])
    orders = np.polyfit(np.log(hs), np.log(np.array(errors)), 1)[0]
    assert orders[0] >= (3.1 if exact else 3.7), orders
    assert orders[1] >= 2.7 and orders[2] >= 2.7, orders


@pytest.mark.parametrize("data", ["estimated", "all tangents", "float32"])
def test_eager_stages_and_one_program_agree_on_every_kind_of_pair(data):
    """Called eagerly, interpolate runs as compiled stages; traced, as one program (the
    pair kernel behind a fence). Both on one batch with a generic, a fixed-axis, a constant,
    an in-subspace motion and one with a missing pose: the same status, values to rounding."""
    p, q, kw = _data(n=9, exact=True)
    axis = np.array([0.2, -0.5, 0.8]) / np.linalg.norm([0.2, -0.5, 0.8])
    alphas = 0.3 * np.arange(9)
    fixed = np.stack([qexp(0.5 * a * axis) for a in alphas])
    flat = q.copy()
    flat[..., 3] = 0.0
    flat /= np.linalg.norm(flat, axis=-1, keepdims=True)
    quats = np.stack([q, fixed, np.broadcast_to(q[0], q.shape), flat, q])
    pos = np.stack([p] * 5)
    pos[4, 3, 1] = np.nan
    args: dict = {}
    if data == "all tangents":  # position data given (the same path for all five); quaternion ones estimated
        args = {k: np.broadcast_to(kw[k], (5,) + kw[k].shape).copy() for k in ("tangents", "mid_tangents")}
    if data == "float32":
        pos, quats = np.float32(pos), np.float32(quats)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jm.PrecisionWarning)
        staged = jm.interpolate(pos, quats, throw=False, **args)
    one = jax.jit(functools.partial(jm.interpolate, throw=False))(pos, quats, **args)
    status = np.asarray(staged.status)
    np.testing.assert_array_equal(status, np.asarray(one.status))
    assert (status[1] == PairStatus.FIXED_AXIS).all() and (status[2] == PairStatus.CONSTANT_ORIENTATION).all()
    assert (status[4, 1] == PairStatus.NONFINITE_INPUT) and (status[4, [0, 2, 3]] != PairStatus.NONFINITE_INPUT).all()
    # values to rounding: the parameters' and the controls' (relative to the largest) needs
    # here, with (in brackets) the largest over seeds 1-3; the precision law at the generic
    # motion's median step (9.7e-13 in float64, 5.2e-4 in float32) is of the parameters' order
    # (the numerators, stored relative to each segment's first position, carry the
    # parameters' rounding, at the scale of a step)
    rtol, control_rtol, numerator_rtol = {
        "estimated": (1e-11, 8e-13, 5e-12),  # needs 3.4e-12 (6.5e-12), 1.9e-13 (1.9e-13), 6.6e-13 (1e-12)
        "all tangents": (3e-12, 1.5e-13, 3e-12),  # 4.9e-13 (1.9e-12), 1.1e-13 (1.1e-13), 5.4e-13 (7.1e-13)
        "float32": (5e-3, 5e-4, 3e-3),  # 1.3e-3 (4.4e-3), 7.4e-5 (7.6e-5), 3.2e-4 (7.5e-4)
    }[data]
    ok = status != PairStatus.NONFINITE_INPUT
    for name in ("rho1", "sigma0", "sigma2", "lam1"):
        np.testing.assert_allclose(np.asarray(getattr(staged, name))[ok], np.asarray(getattr(one, name))[ok], rtol=rtol)
    seg_ok = np.repeat(ok, 2, axis=-1)
    for name, tol in (("quat_control", control_rtol), ("numerator_control", numerator_rtol), ("origins", 0.0)):
        a, b = np.asarray(getattr(staged, name))[seg_ok], np.asarray(getattr(one, name))[seg_ok]
        np.testing.assert_allclose(a, b, rtol=tol, atol=tol * np.abs(b).max(), err_msg=name)
