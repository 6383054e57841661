"""The compiled CPU kernel (jaxmotion/_kernel.cc) against the pure-JAX stages it transcribes."""

import os
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion, exact_off_subspace, exact_pair, qexp, stage_inputs

import jaxmotion as jm
from jaxmotion import PairStatus, _interpolate, _motion, _native, _pair
from jaxmotion._status import PARAMETER_RANGE


def test_the_kernel_is_built():
    """CI builds the extensions; a build without a C++ compiler falls back to the stages
    (docs/guides/speed.md) and to Python for the host helpers, and must say so by setting
    JAXMOTION_NATIVE=0 to run this suite (the tests of the helpers would skip otherwise)."""
    if os.environ.get("JAXMOTION_NATIVE") == "0":
        pytest.skip("JAXMOTION_NATIVE=0: the pure-JAX stages are tested instead")
    from jaxmotion import _formats, _validate

    assert _native.available()
    assert _validate._host is not None and _formats._host is not None  # jaxmotion/_host.cc


def _every_kind(n=9, seed=0):
    """Motions of n poses: generic, one fixed axis, constant orientation, quaternions in a
    3-space, a NaN position, a repeated pose, a zero quaternion, a cusp (rotation reversed
    midway), and a fast generic one (large steps)."""
    rng = np.random.default_rng(seed)
    p, q, dp, dq = SmoothMotion(rng).samples(0.15, n)
    axis = np.array([0.2, -0.5, 0.8]) / np.linalg.norm([0.2, -0.5, 0.8])
    fixed = np.stack([qexp(0.5 * a * axis) for a in 0.3 * np.arange(n)])
    flat = q.copy()
    flat[..., 3] = 0.0
    flat /= np.linalg.norm(flat, axis=-1, keepdims=True)
    repeated = q.copy()
    repeated[5] = -repeated[4]
    zero = q.copy()
    zero[2] = 0.0
    back = np.stack([qexp(0.5 * a * axis) for a in 0.3 * np.minimum(np.arange(n), 5 - np.arange(n))])
    fast_p, fast_q, _, _ = SmoothMotion(rng).samples(0.6, n)
    quats = np.stack([q, fixed, np.broadcast_to(q[0], q.shape), flat, q, repeated, zero, back, fast_q])
    pos = np.stack([p] * 8 + [fast_p])
    pos[4, 3, 1] = np.nan
    pos[5, 5] = pos[5, 4]
    return pos, quats, dp


def _stage_motion(inputs) -> dict:
    """The Motion's fields from the pure-JAX pair and motion stages on complete inputs."""
    fields = _interpolate._stage_pairs(inputs[1], inputs[3])
    qc, wc, cc, adm, status = _interpolate._stage_motion(fields, *inputs)
    return dict(quat_control=qc, numerator_control=wc, origins=cc, rho1=fields[12], sigma0=fields[13],
                sigma2=fields[14], lam1=fields[15], admissible=adm, status=status)


def _stages(pos, quat, **tangents):
    """The pure-JAX eager construction and the kernel's, on the same complete inputs."""
    inputs = stage_inputs(pos, quat, tangents.get("tangents"), tangents.get("mid_tangents"))
    xla = _stage_motion(inputs)
    native = _native.construct(*inputs)
    return xla, {name: getattr(native, name) for name in xla}, (inputs[1], inputs[3])


def _assert_agree(native, xla, quat, u_even, rtol, max_differ=1, threshold=1e-10):
    """The kernel's Motion fields against the stages': equal statuses, except on a decision
    threshold, where the two implementations may round to different sides (at most
    ``max_differ`` such pairs): a pair whose exact parameters (50 digits, from the stages'
    rounded inputs ``quat``, ``u_even``) have one within ``threshold`` of zero, or whose Q0
    and Q1 lie within a factor 2 of the classification tolerance from S (POSES_IN_SUBSPACE's
    test); equal patterns of non-finite values; values within ``rtol`` (the precision law's
    rounding) where the statuses agree."""
    status = np.asarray(xla["status"])
    differ = np.argwhere(np.asarray(native["status"]) != status)
    assert len(differ) <= max_differ, differ
    for index in differ:
        *b, k = (int(i) for i in index)
        pair = [np.asarray(x, np.float64)[(*b, i)] for x, i in
                ((quat, 2 * k), (quat, 2 * k + 1), (quat, 2 * k + 2), (u_even, k), (u_even, k + 1))]
        exact, off_s = exact_pair(*pair), exact_off_subspace(*pair).max()
        tol_c = _pair.tolerances(quat.dtype)[1]
        lo, hi = PARAMETER_RANGE  # the range's ends are thresholds too (relative rounding, 1e-9)
        at_range_end = np.min(np.abs(np.log(np.abs(exact[np.abs(exact) > 0]) / np.array([[lo], [hi]])))) < 1e-9
        assert np.min(np.abs(exact)) < threshold or at_range_end or tol_c / 2 < off_s < 2 * tol_c, (index, exact, off_s)
        assert {int(native["status"][tuple(index)]), int(status[tuple(index)])} <= {
            PairStatus.OK, PairStatus.DEGENERATE_SUBSPACE, PairStatus.LAMBDA_NONPOSITIVE,
            PairStatus.SIGMA_NONPOSITIVE, PairStatus.RHO_NONPOSITIVE, PairStatus.POSES_IN_SUBSPACE,
            PairStatus.PARAMETER_OUT_OF_RANGE}
    same = np.asarray(native["status"]) == status
    np.testing.assert_array_equal(np.asarray(native["admissible"])[same], np.asarray(xla["admissible"])[same])
    for name in ("rho1", "sigma0", "sigma2", "lam1", "quat_control", "numerator_control", "origins"):
        a, b = np.asarray(native[name]), np.asarray(xla[name])
        assert a.dtype == b.dtype, name
        pair_same = same if a.ndim == same.ndim else np.repeat(same, 2, axis=-1)
        pair_same = pair_same.reshape(pair_same.shape + (1,) * (a.ndim - pair_same.ndim))
        a, b = np.where(pair_same, a, 0.0), np.where(pair_same, b, 0.0)
        # the same non-finite entries (inf or NaN alike: next to an inf position, whether
        # inf - inf or inf + inf arises depends on the order of the operations)
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=name)
        ok = np.isfinite(b)
        np.testing.assert_allclose(a[ok], b[ok], rtol=rtol, atol=rtol * np.abs(b[ok]).max(), err_msg=name)
    return status


EVERY_KIND_RTOL = {np.float64: 1e-12, np.float32: 3e-3}
"""The kernel against the stages on _every_kind(): needed 2.0e-13 and 7.0e-4 (seeds 1-3 of
_every_kind: <= 7.7e-13, <= 9.6e-4), either data. The precision law at the generic motion's
median step, 9.6e-13 and 5.2e-4, is of that order, but scatters more against the need
(0.013-0.21 and 0.08-1.3 of it over seeds 0-3) than the need itself does."""


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("data", ["estimated", "mid tangents given"])
def test_kernel_matches_the_stages_on_every_kind_of_pair(dtype, data):
    pos, quats, dp = _every_kind()
    tangents = {}
    if data == "mid tangents given":
        tangents = dict(tangents=np.broadcast_to(dp[::2], (len(pos),) + dp[::2].shape).astype(dtype),
                        mid_tangents=np.broadcast_to(dp[1::2], (len(pos),) + dp[1::2].shape).astype(dtype))
    xla, native, (quat, u_even) = _stages(pos.astype(dtype), quats.astype(dtype), **tangents)
    # (one pair on a threshold here: the neighbour of the repeated pose, exact λ1 = 1.9e-14)
    status = _assert_agree(native, xla, quat, u_even, EVERY_KIND_RTOL[dtype])
    kinds = {int(s) for s in status.ravel()}
    expected = {PairStatus.OK, PairStatus.FIXED_AXIS, PairStatus.CONSTANT_ORIENTATION, PairStatus.NONFINITE_INPUT,
                PairStatus.REPEATED_POSE}
    assert expected <= kinds, kinds
    assert kinds - expected, kinds  # and at least one inadmissible or in-subspace kind besides


def _raw_poses(dtype, n, count, seed, clean=False):
    """``count`` motions of n poses as users pass them: quaternions of any norm and either
    sign, a NaN, inf or zero pose at the ends and inside (the estimators' one-sided rules
    and ghost poses; none if ``clean``), and the kinds of _every_kind when n = 9."""
    rng = np.random.default_rng(seed)
    rows = [SmoothMotion(rng).samples(0.2, n)[:2] for _ in range(count)]
    pos = np.stack([r[0] for r in rows])
    quat = np.stack([r[1] for r in rows]) * rng.uniform(0.5, 2.0, (count, n, 1)) * rng.choice([-1, 1], (count, n, 1))
    bad = [(1, 0, "pos", np.nan), (2, n - 1, "quat", np.nan), (3, n // 2, "pos", np.inf), (4, 1, "quat", 0.0),
           (5, n - 2, "pos", np.nan)]
    for b, j, which, value in [] if clean else bad[: count - 1]:
        (pos if which == "pos" else quat)[b, j] = value
    if n == 9:
        extra_pos, extra_quat, _ = _every_kind(n)
        pos, quat = np.concatenate([pos, extra_pos]), np.concatenate([quat, extra_quat])
    return pos.astype(dtype), quat.astype(dtype)


def _assert_in_subspace_pairs_agree(dtype, n, count):
    """n = 3 in float32, clean poses (the same shapes): where the kernel and the stages both
    find POSES_IN_SUBSPACE, their closed form's values agree to float32 rounding (needed
    3.1e-5 here, up to 7e-5 over 10 seeds); elsewhere one side or both solve a system that
    is singular but for rounding, with one of the statuses such a pair can get (the kernel
    finds the 3-space in 24 of the 49 pairs, of 60 over 10 seeds, where the stages do)."""
    pos, quat = _raw_poses(dtype, n, count, seed=2, clean=True)
    inputs = stage_inputs(pos, quat)
    xla = _stage_motion(inputs)
    native = _native.construct_estimated(jnp.asarray(pos), jnp.asarray(quat))
    a, b = np.asarray(xla["status"]), np.asarray(native.status)
    both = (a == PairStatus.POSES_IN_SUBSPACE) & (b == PairStatus.POSES_IN_SUBSPACE)
    assert both.sum() >= 2, (a, b)
    possible = [PairStatus.POSES_IN_SUBSPACE, PairStatus.OK, PairStatus.DEGENERATE_SUBSPACE,
                PairStatus.LAMBDA_NONPOSITIVE, PairStatus.SIGMA_NONPOSITIVE, PairStatus.RHO_NONPOSITIVE]
    assert np.isin(a, possible).all() and np.isin(b, possible).all(), (a, b)
    for name in ("rho1", "sigma0", "sigma2", "lam1", "quat_control", "numerator_control", "origins"):
        x, y = np.asarray(getattr(native, name)), np.asarray(xla[name])
        mask = both if x.ndim == both.ndim else np.repeat(both, 2, axis=-1)
        x, y = x[mask], y[mask]
        np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-4 * np.abs(y).max(), err_msg=name)


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("n, count", [(3, 6), (5, 7), (7, 5), (9, 6), (41, 3)])
def test_the_kernel_with_its_own_estimates_matches_the_stages(dtype, n, count):
    """Raw poses and the default estimators: the kernel's unit quaternions, sign alignment,
    ghosts and Bessel estimates (construct_estimated) against the inputs stage and the
    stages. Batches of 6 motions of m = 1 .. 20 pairs: packs of 4 or 8 pairs that cross
    motions, and partial last packs."""
    pos, quat = _raw_poses(dtype, n, count, seed=n)
    inputs = stage_inputs(pos, quat)
    xla = _stage_motion(inputs)
    motion = _native.construct_estimated(jnp.asarray(pos), jnp.asarray(quat))
    native = {name: getattr(motion, name) for name in xla}
    status = np.asarray(xla["status"])
    if n > 3 or dtype == np.float64:
        # threshold pairs: the repeated pose's neighbour (n = 9) and, in float32, pairs with
        # a parameter within float32's reach of zero. Values: needed 5.8e-14, 3.7e-13,
        # 2.2e-13, 7.6e-13, 2.9e-11 in float64 and -, 9.9e-5, 1.1e-4, 3.1e-4, 0.025 in
        # float32 (n = 3 ... 41); seeds n + 100, n + 200 needed up to 70x more where a pair
        # lies near a decision threshold, or as little
        rtol = {np.float64: {3: 5e-13, 5: 2e-12, 7: 1.5e-12, 9: 4e-12, 41: 2e-10},
                np.float32: {5: 5e-4, 7: 5e-4, 9: 2e-3, 41: 0.1}}[dtype][n]
        threshold = 1e-10 if dtype == np.float64 else 1e-3
        _assert_agree(native, xla, inputs[1], inputs[3], rtol, max_differ=2, threshold=threshold)
    else:  # n = 3 in float32: estimates from the three poses themselves put every pair
        # in a 3-space of R^4 (POSES_IN_SUBSPACE or degenerate), each side of it by rounding
        differ = np.asarray(native["status"]) != status
        assert differ.sum() <= 2, (np.asarray(native["status"]), status)
        _assert_in_subspace_pairs_agree(dtype, n, count)
    bad = {PairStatus.NONFINITE_INPUT}
    flagged = np.isin(np.asarray(native["status"]), list(bad))
    np.testing.assert_array_equal(flagged, np.isin(status, list(bad)))  # the same missing poses, either way
    clean = ~flagged
    for name in ("quat_control", "numerator_control", "origins"):
        x = np.asarray(native[name])
        pair_clean = np.repeat(clean, 2, axis=-1).reshape(clean.shape[:-1] + (-1,) + (1,) * (x.ndim - clean.ndim))
        assert np.isfinite(np.where(pair_clean, x, 0.0)).all(), name
    if dtype == np.float64:  # every pose interpolated, as by the stages' motion
        good = clean.all(axis=-1)
        norm = np.linalg.norm(quat, axis=-1, keepdims=True)
        pos_err, rot_err = jm.interpolation_error(motion, pos, quat / np.where(norm > 0, norm, 1.0))
        assert float(np.asarray(pos_err)[good].max(initial=0)) < 5e-14  # need <= 8e-15 (n = 41)
        assert float(np.asarray(rot_err)[good].max(initial=0)) < 5e-15  # need <= 7.2e-16


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_each_even_pose_estimate_is_the_same_number_wherever_the_kernel_makes_it(dtype):
    """The kernel with its own estimates makes an even pose's estimates once, in the lane
    of the pair that ends there, and hands them on to the pair that starts there (lane to
    lane, and pack to pack); afresh at the start of a motion or of a task, and in packs
    that cross motions. 17 motions of 301 pairs, at offsets 0, 301, 602, ... pairs in the
    batch (every alignment against packs of 4 and of 8; motion 8, clean, starts where a
    pack of either does), cut into 19 chunks mid-motion (which the threads take in turn):
    each bit for bit what it is alone."""
    pos, quat = _raw_poses(dtype, 603, 17, seed=3)
    batch = _native.construct_estimated(jnp.asarray(pos), jnp.asarray(quat))
    for i in range(len(pos)):
        alone = _native.construct_estimated(jnp.asarray(pos[i]), jnp.asarray(quat[i]))
        for name in _motion.FIELDS:
            np.testing.assert_array_equal(np.asarray(getattr(batch, name))[i], np.asarray(getattr(alone, name)),
                                          err_msg=f"motion {i}, {name}")


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
@pytest.mark.parametrize("batch", [(), (3, 2), (0,)])
def test_interpolate_uses_the_kernel_eagerly_and_the_switch_turns_it_off(batch, monkeypatch):
    rng = np.random.default_rng(1)
    count = int(np.prod(batch)) if batch else 1
    rows = [SmoothMotion(rng).samples(0.2, 11)[:2] for _ in range(count)]
    p = np.stack([r[0] for r in rows]).reshape(batch + (11, 3)) if count else np.zeros(batch + (11, 3))
    q = np.stack([r[1] for r in rows]).reshape(batch + (11, 4)) if count else np.ones(batch + (11, 4))
    calls = []
    for name in ("construct", "construct_estimated"):
        original = getattr(_native, name)
        monkeypatch.setattr(_native, name, lambda *a, _f=original, _n=name: calls.append(_n) or _f(*a))
    with_kernel = jm.interpolate(p, q)
    assert calls == ["construct_estimated"]  # the default estimators: estimated in the kernel
    monkeypatch.setenv("JAXMOTION_NATIVE", "0")
    stages = jm.interpolate(p, q)
    assert calls == ["construct_estimated"]
    np.testing.assert_array_equal(np.asarray(with_kernel.status), np.asarray(stages.status))
    rtol = 2e-11  # rounding: needed 4.0e-12 (one motion) and 3.6e-12 (3 x 2); seeds 2-4: <= 8.8e-12
    for name in ("quat_control", "numerator_control", "origins", "rho1", "sigma0", "sigma2", "lam1", "admissible",
                 "status"):
        a, b = getattr(with_kernel, name), getattr(stages, name)
        assert a.shape == b.shape and a.dtype == b.dtype, name
        atol = rtol * max(1.0, np.abs(b).max(initial=0))
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=atol, err_msg=name)
    if count:  # every pose interpolated (inadmissible pairs too)
        pos_err, rot_err = jm.interpolation_error(with_kernel, p, q)
        assert float(pos_err.max()) < 5e-15 and float(rot_err.max()) < 5e-15  # needs 8.3e-16, 5.1e-16


RTOL_GIVEN = {"quat_control": 2e-14, "numerator_control": 1e-13, "origins": 0.0, "rho1": 2e-13, "sigma0": 2e-13,
              "sigma2": 2e-13, "lam1": 2e-13}
"""The kernel against the stages from the same complete inputs (tangent data or other
estimators), relative to each field's largest value: needed <= 8.8e-15 for the quaternion
controls, <= 2.9e-14 for the numerators (relative to the segment's first position: their
largest value is a step, not a position) and <= 2.8e-14 for the parameters over the five
cases (seeds 5 and 6 of the same data: up to 5.9e-13, 4e-13 and 9e-13, where a pair is
worse conditioned); the origins are the positions, copied."""


class _ShiftedBessel(jm.BesselPositions):
    """A user's estimator that subclasses a default one: not the kernel's own estimates."""

    def __call__(self, positions):
        return 1.5 * super().__call__(positions)


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
@pytest.mark.parametrize("case", ["tangents", "quat_tangents", "mid_tangents", "LogBessel", "subclass"])
def test_tangent_data_or_other_estimators_use_the_inputs_stage_and_then_the_kernel(case, monkeypatch):
    p, q, dp, dq = SmoothMotion(np.random.default_rng(4)).samples(0.2, 9)
    kwargs = {"tangents": dict(tangents=dp[::2]), "quat_tangents": dict(quat_tangents=dq[::2]),
              "mid_tangents": dict(mid_tangents=dp[1::2]), "LogBessel": dict(quaternion_estimator=jm.LogBessel()),
              "subclass": dict(position_estimator=_ShiftedBessel())}[case]
    calls = []
    for name in ("construct", "construct_estimated"):
        original = getattr(_native, name)
        monkeypatch.setattr(_native, name, lambda *a, _f=original, _n=name: calls.append(_n) or _f(*a))
    with_kernel = jm.interpolate(p, q, **kwargs)
    assert calls == ["construct"]
    monkeypatch.setenv("JAXMOTION_NATIVE", "0")
    stages = jm.interpolate(p, q, **kwargs)
    np.testing.assert_array_equal(np.asarray(with_kernel.status), np.asarray(stages.status))
    for name in ("quat_control", "numerator_control", "origins", "rho1", "sigma0", "sigma2", "lam1"):
        a, b = np.asarray(getattr(with_kernel, name)), np.asarray(getattr(stages, name))
        np.testing.assert_allclose(a, b, rtol=0, atol=RTOL_GIVEN[name] * np.abs(b).max(), err_msg=name)


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
def test_traced_and_non_cpu_float_inputs_do_not_use_the_kernel():
    p, q, _, _ = SmoothMotion(np.random.default_rng(2)).samples(0.2, 7)
    assert _native.usable(jnp.asarray(p), jnp.asarray(q))
    assert not _native.usable(jnp.asarray(p), jnp.asarray(q, jnp.float32))  # mixed dtypes
    assert not _native.usable(jnp.asarray(p, jnp.bfloat16))
    seen = []
    jax.jit(lambda a, b: seen.append(_native.usable(a, b)) or jm.interpolate(a, b))(p, q)
    assert seen == [False]


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
@pytest.mark.parametrize("estimated", [False, True])
def test_one_bad_motion_leaves_its_neighbours_alone_in_the_kernel(estimated):
    """A NaN pose, a zero quaternion and (given tangents) an inf tangent in one motion of a
    batch change nothing in the others, bit for bit, in either kernel."""
    pos, quats, dp = _every_kind()
    good = [0, 1, 3, 8]
    tangents = np.broadcast_to(dp[::2], (len(pos),) + dp[::2].shape).copy()
    tangents[2, 1, 0] = np.inf
    kwargs = (lambda i: {}) if estimated else (lambda i: dict(tangents=tangents[i]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jm.PrecisionWarning)
        batch = jm.interpolate(pos, quats, throw=False, **kwargs(slice(None)))
        for i in good:
            alone = jm.interpolate(pos[i], quats[i], throw=False, **kwargs(i))
            for name in ("quat_control", "numerator_control", "origins", "lam1", "status"):
                np.testing.assert_array_equal(np.asarray(getattr(batch, name))[i], np.asarray(getattr(alone, name)))
    status = np.asarray(batch.status)
    if not estimated:
        assert status[2, 0] == status[2, 1] == PairStatus.NONFINITE_INPUT  # both pairs of the inf tangent's pose
    assert status[4, 1] == PairStatus.NONFINITE_INPUT  # the NaN position (pose 3)
    assert status[6, 1] == PairStatus.NONFINITE_INPUT  # the zero quaternion (pose 2)


def test_a_kernel_that_the_runtime_rejects_falls_back_with_a_warning(monkeypatch):
    """If the trial call at registration fails (e.g. an older XLA runtime), the kernel is
    not used, a RuntimeWarning says so, and interpolate still works (the stages)."""
    if _native._kernel is None:
        pytest.skip("kernel not built")

    def rejected(*args):
        raise RuntimeError("UNIMPLEMENTED: no such FFI context")

    monkeypatch.setattr(_native, "_construct", rejected)
    _native._registered.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="could not be used.*pure-JAX stages"):
            assert not _native.available()
        p, q, _, _ = SmoothMotion(np.random.default_rng(3)).samples(0.2, 7)
        motion = jm.interpolate(p, q)
        assert np.isfinite(np.asarray(motion.numerator_control)).all()
        assert float(jm.interpolation_error(motion, p, q)[0].max()) < 5e-15  # need 5.6e-16
    finally:
        monkeypatch.undo()
        _native._registered.cache_clear()
    assert _native.available()


def _agree(a, b, tol, name):
    """Leaf by leaf: the same shape and dtype, NaN in the same places, and equal within
    ``tol`` times the largest finite value of ``b``."""
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert x.shape == y.shape and x.dtype == y.dtype, (name, x.shape, y.shape, x.dtype, y.dtype)
        x, y = np.asarray(x), np.asarray(y)
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=name)
        scale = np.abs(y[np.isfinite(y)]).max(initial=1.0)
        np.testing.assert_allclose(x, y, rtol=0, atol=tol * scale, equal_nan=True, err_msg=name)


def _evaluations(t, body):
    """Each method the evaluation kernel serves, on (t, body), with its reference: the same
    from the jitted JAX programs of ``_motion`` (called directly: traced Motion methods run
    the kernel too), body points as v + R p̂ from the programs' position and rotation (one
    NaN coordinate of v stays in its coordinate; the programs' matrix product spreads it
    over all three)."""
    def ref_points(points):
        def f(m):
            v, rot = _motion._position_at(m.quat_control, m.numerator_control, m.origins, t), m.rotation(t)
            flat = points.reshape(-1, 3)
            out = v[..., None, :] + jnp.einsum("...ij,pj->...pi", rot, flat, precision="highest")
            return out.reshape(out.shape[:-2] + points.shape[:-1] + (3,))
        return f

    cases = {
        "position": (lambda m: m.position(t),
                     lambda m: _motion._position_at(m.quat_control, m.numerator_control, m.origins, t)),
        "quaternion": (lambda m: m.quaternion(t), lambda m: _motion._quaternion_at(m.quat_control, t)),
        "pose": (lambda m: m.pose(t), lambda m: _motion._pose_at(m.quat_control, m.numerator_control, m.origins, t)),
    }
    for name, points in (("points", body), ("one point", body[0, 0]), ("no points", body[:, :0])):
        cases[name] = (lambda m, p=points: m.points(t, p), ref_points(points))
    return cases


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("samples", [1, 7, 9, 2501])
def test_the_evaluation_kernel_matches_the_jitted_programs(dtype, samples, monkeypatch):
    """Eager position, quaternion, pose and points run the kernel. It agrees with the
    jitted JAX programs to rounding everywhere: inside segments, on the knots and the
    ends, outside [0, 2m] (extrapolated), at NaN and inf parameters (NaN rows), on motions
    with inadmissible and non-finite pairs, with packs of samples that cross motions and a
    batch split over threads (3 x 2 motions x 2501 samples)."""
    pos, quats, _ = _every_kind()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jm.PrecisionWarning)
        motion = jm.interpolate(pos[:6].reshape(3, 2, 9, 3).astype(dtype), quats[:6].reshape(3, 2, 9, 4).astype(dtype),
                                throw=False)
    special = np.array([0.0, 1.0, 8.0, -0.7, 8.6, np.nan, np.inf, -np.inf, 3.5])
    t = np.concatenate([special, np.linspace(-0.2, 8.2, samples)])[:samples].astype(dtype)
    body = np.random.default_rng(5).normal(size=(2, 3, 3)).astype(dtype)
    calls = []
    original = _native.evaluate
    monkeypatch.setattr(_native, "evaluate", lambda *a: calls.append(a[4]) or original(*a))
    tol = 5e-15 if dtype == np.float64 else 2e-6  # needs 5.2e-16, 3.2e-7 (of the largest value)
    for name, (method, reference) in _evaluations(t, body).items():
        eager = method(motion)
        assert all(x.dtype == dtype for x in jax.tree.leaves(eager)), name
        _agree(eager, jax.jit(reference)(motion), tol, name)
    assert calls == ["position", "quaternion", "pose", "points", "points", "points"]
    traced = np.asarray(_motion._points_at(motion.quat_control, motion.numerator_control, motion.origins, t,
                                           body))  # where finite
    eager = np.asarray(motion.points(t, body))
    both = np.isfinite(traced)
    assert both.any()
    np.testing.assert_allclose(eager[both], traced[both], rtol=0, atol=tol * np.abs(traced[both]).max())
    position, quaternion = motion.pose(t)  # one pass, the same numbers as the two calls
    np.testing.assert_array_equal(np.asarray(position), np.asarray(motion.position(t)))
    np.testing.assert_array_equal(np.asarray(quaternion), np.asarray(motion.quaternion(t)))


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
def test_eager_evaluation_casts_parameters_and_body_points_inside_its_one_program(monkeypatch):
    """The eager kernel call is one jitted program a mode: parameters given as a list, a
    Python float, integers, float64 device or host arrays, and float64 body points of any
    leading shape reach a float32 motion cast to float32 in it, with the programs' results."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jm.PrecisionWarning)
        pos, quat = SmoothMotion(np.random.default_rng(8)).samples(0.3, 9)[:2]
        motion = jm.interpolate(pos.astype(np.float32), quat.astype(np.float32))
    qc, wc, cc = motion.quat_control, motion.numerator_control, motion.origins
    calls = []
    original = _native.evaluate
    monkeypatch.setattr(_native, "evaluate", lambda *a: calls.append(a[4]) or original(*a))
    body = np.random.default_rng(9).normal(size=(2, 1, 3))  # float64, (*p, 3)
    for t in ([0.5, 2.25, 7.0], 3.75, np.arange(8), jnp.asarray([1.5, 6.5], jnp.float64), np.asarray(4.125)):
        t32 = np.asarray(t, np.float32)
        _agree(motion.pose(t), _motion._pose_at(qc, wc, cc, t32), 1e-6, repr(t))  # need 1.7e-7
        points = motion.points(t, body)
        assert points.dtype == np.float32 and points.shape == t32.shape + (2, 1, 3), points.shape
        _agree(points, _motion._points_at(qc, wc, cc, t32, body.astype(np.float32)), 1e-6, repr(t))
    assert calls == ["pose", "points"] * 5


def _runs_kernel(fn, *args) -> bool:
    """Whether ``jax.jit(fn)`` on ``args`` lowers to a program that calls the evaluation kernel."""
    fresh = lambda *a: fn(*a)  # noqa: E731 (a new function, traced anew: jit caches per function)
    return "jaxmotion_evaluate" in jax.jit(fresh).lower(*args).as_text()


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
def test_evaluation_runs_the_kernel_eagerly_and_traced_and_the_switch_turns_it_off(monkeypatch):
    """Eagerly the methods call ``_native.evaluate``; traced (jit, vmap over the parameters,
    over the motions, over both, over body points) the kernel's custom call is in the
    caller's program; derivatives, vmap over body points with parameters, a batch of
    parameters alone around motions at parameters of their own, and JAXMOTION_NATIVE=0
    (read when the caller's function is traced) give programs without it."""
    rng = np.random.default_rng(6)
    motion = jm.interpolate(*SmoothMotion(rng).samples(0.2, 9)[:2])
    batch = jm.interpolate(*[np.stack(x) for x in zip(*[SmoothMotion(rng).samples(0.2, 9)[:2] for _ in range(2)])])
    calls = []
    original = _native.evaluate
    monkeypatch.setattr(_native, "evaluate", lambda *a: calls.append(a[4]) or original(*a))
    t = np.linspace(0.0, 8.0, 5)
    eager = motion.position(t)
    assert calls == ["position"]
    ts = jnp.asarray(np.linspace(0.0, 8.0, 10).reshape(2, 5))
    body = jnp.ones((2, 3))
    kernel = {
        "jit position": (lambda m, s: m.position(s), motion),
        "jit quaternion": (lambda m, s: m.quaternion(s), motion),
        "jit pose": (lambda m, s: m.pose(s), batch),
        "jit points": (lambda m, s: m.points(s, body), motion),
        "vmap over body points": (lambda m, s: jax.vmap(lambda c: m.points(s, c))(body), motion),
        "vmap over t": (lambda m, s: jax.vmap(m.position)(s), motion),
        "vmap over motions": (lambda m, s: jax.vmap(lambda one: one.pose(s))(m), batch),
        "vmap over motions and t": (lambda m, s: jax.vmap(lambda one, x: one.position(x))(m, s), batch),
    }
    programs = {
        "grad in t": (lambda m, s: jax.grad(lambda x: m.position(x).sum())(s[0, 0]), motion),
        "jvp in the motion": (lambda m, s: jax.jvp(lambda c: m.points(s, c), (body,), (body,)), motion),
        "vmap over body points and t": (lambda m, s: jax.vmap(lambda c, x: m.points(x, c))(body, s), motion),
        "per motion, then over t alone": (  # the controls would have to be repeated for each t
            lambda m, s: jax.vmap(lambda x: jax.vmap(lambda one, y: one.position(y))(m, x))(jnp.stack([s, s])), batch),
    }
    for name, (fn, m) in kernel.items():
        assert _runs_kernel(fn, m, ts), name
    for name, (fn, m) in programs.items():
        assert not _runs_kernel(fn, m, ts), name
    assert calls == ["position"]  # traced calls do not go through the eager entry
    monkeypatch.setenv("JAXMOTION_NATIVE", "0")
    for name, (fn, m) in kernel.items():
        assert not _runs_kernel(fn, m, ts), name
    np.testing.assert_allclose(np.asarray(motion.position(t)), np.asarray(eager), rtol=0, atol=1e-15)  # need 0
    assert calls == ["position"]


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_traced_evaluation_matches_the_programs_under_every_transformation(dtype):
    """The kernel inside the caller's program, under jit, vmap over the parameters, over the
    motions, over both (shared parameters within, or each motion its own), nested, in either
    order, and over body points, against the jitted JAX programs of
    ``_motion`` on every kind of motion (inadmissible and non-finite pairs) and at knots,
    ends, extrapolated, NaN and inf parameters; derivatives (jvp, grad, vmapped grad) are
    the programs' own."""
    pos, quats, _ = _every_kind()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jm.PrecisionWarning)
        motion = jm.interpolate(pos.astype(dtype), quats.astype(dtype), throw=False)  # batch (9,)
    qc, wc, cc = motion.quat_control, motion.numerator_control, motion.origins
    t = jnp.asarray(np.array([0.0, 1.0, 8.0, -0.7, 8.6, np.nan, np.inf, 3.5, 2.25, 7.5, 5.0, 0.3]).reshape(3, 4), dtype)
    body = jnp.asarray(np.random.default_rng(5).normal(size=(2, 3)), dtype)
    bodies = jnp.asarray(np.random.default_rng(8).normal(size=(4, 2, 1, 3)), dtype)  # 4 sets of (2, 1) points
    tol = 1e-14 if dtype == np.float64 else 1e-6  # needs 1.4e-15, 5e-7 (of the largest value)
    first, three = jax.tree.map(lambda a: a[0], motion), jax.tree.map(lambda a: a[:3], motion)
    nine = jax.tree.map(lambda a: a.reshape((3, 3) + a.shape[1:]), motion)  # batch (3, 3)
    qc9, wc9, cc9 = nine.quat_control, nine.numerator_control, nine.origins
    per_motion = jnp.asarray(np.random.default_rng(6).uniform(-0.5, 8.5, (3, 3, 4)), dtype).at[0, 1, 2].set(np.nan)
    many = jnp.asarray(np.random.default_rng(7).uniform(-0.5, 8.5, (3, 3, 2501)), dtype)
    q0, w0, c0 = first.quat_control, first.numerator_control, first.origins

    def points(a, b, c, s, p):  # v + R p̂ (the programs' matrix product spreads a NaN of v over x, y, z)
        rot = _motion._rotation_at(a, s)
        return _motion._position_at(a, b, c, s)[..., None, :] + jnp.einsum("...ij,pj->...pi", rot, p,
                                                                            precision="highest")

    def with_controls(a, b):
        return eqx.tree_at(lambda m: (m.quat_control, m.numerator_control), first, (a, b))

    cases = {
        "jit pose": (lambda: jax.jit(lambda m, s: m.pose(s))(motion, t), lambda: _motion._pose_at(qc, wc, cc, t)),
        "jit points": (lambda: jax.jit(lambda m, s: m.points(s, body))(motion, t),
                       lambda: points(qc, wc, cc, t, body)),
        "vmap over t": (lambda: jax.vmap(first.pose)(t),
                        lambda: jax.vmap(lambda s: _motion._pose_at(q0, w0, c0, s))(t)),
        "vmap over t, batch of motions": (lambda: jax.jit(jax.vmap(motion.quaternion))(t),
                                          lambda: jax.vmap(lambda s: _motion._quaternion_at(qc, s))(t)),
        "vmap over motions": (lambda: jax.vmap(lambda m: m.points(t, body))(motion),
                              lambda: points(qc, wc, cc, t, body)),
        "vmap over motions and t": (lambda: jax.vmap(lambda m, s: m.position(s))(three, t),
                                    lambda: jax.vmap(_motion._position_at)(qc[:3], wc[:3], cc[:3], t)),
        "nested vmap": (lambda: jax.vmap(jax.vmap(first.position))(t), lambda: _motion._position_at(q0, w0, c0, t)),
        "nested vmap over motions and t": (  # as TimedMotion evaluates a batch: each motion its own times
            lambda: jax.vmap(jax.vmap(lambda m, s: m.pose(s)))(nine, per_motion),
            lambda: jax.vmap(jax.vmap(lambda a, b, c, s: _motion._pose_at(a, b, c, s)))(qc9, wc9, cc9, per_motion)),
        "the same, 2501 parameters a motion (packs across motions, tasks over threads)": (
            lambda: jax.jit(jax.vmap(jax.vmap(lambda m, s: m.position(s))))(nine, many),
            lambda: jax.vmap(jax.vmap(lambda a, b, c, s: _motion._position_at(a, b, c, s)))(qc9, wc9, cc9, many)),
        "t outside, motions inside": (lambda: jax.vmap(lambda s: jax.vmap(lambda m: m.quaternion(s))(motion))(t),
                                      lambda: jax.vmap(lambda s: _motion._quaternion_at(qc, s))(t)),
        "vmap over motions, t shared within": (
            lambda: jax.vmap(lambda m, s: m.points(s, body))(nine, t[:, :3]),
            lambda: jax.vmap(lambda a, b, c, s: points(a, b, c, s, body))(qc9, wc9, cc9, t[:, :3])),
        "vmap over body points": (lambda: jax.vmap(lambda b: first.points(t, b))(body),
                                  lambda: jnp.moveaxis(_motion._points_at(q0, w0, c0, t, body), -2, 0)),
        "vmap over sets of body points, batch of motions": (
            lambda: jax.vmap(lambda b: nine.points(t, b))(bodies),
            lambda: jax.vmap(lambda b: points(qc9, wc9, cc9, t, b.reshape(-1, 3)).reshape((3, 3, 3, 4) + b.shape))(
                bodies)),
        "vmap over body points and t (the programs)": (
            lambda: jax.vmap(lambda b, s: first.points(s, b))(body, t[:2]),
            lambda: jax.vmap(lambda b, s: _motion._points_at(q0, w0, c0, s, b))(body, t[:2])),
        "jvp in t": (lambda: jax.jvp(first.pose, (t,), (jnp.ones_like(t),)),
                     lambda: jax.jvp(lambda s: _motion._pose_at(q0, w0, c0, s), (t,), (jnp.ones_like(t),))),
        "vmapped grad": (lambda: jax.vmap(jax.grad(lambda s: first.position(s).sum()))(t[0]),
                         lambda: jax.vmap(jax.grad(lambda s: _motion._position_at(q0, w0, c0, s).sum()))(t[0])),
        "grad in the controls": (
            lambda: jax.grad(lambda a, b: jnp.nansum(with_controls(a, b).points(t[:2], body)), argnums=(0, 1))(q0, w0),
            lambda: jax.grad(lambda a, b: jnp.nansum(_motion._points_at(a, b, c0, t[:2], body)),
                             argnums=(0, 1))(q0, w0)),
    }
    for name, (ours, programs) in cases.items():
        _agree(ours(), programs(), tol, name)


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
def test_jax_export_needs_the_switch_or_the_disabled_check(monkeypatch):
    """A traced evaluation holds the kernel's custom call, which ``jax.export`` refuses (no
    compatibility guarantee); traced with JAXMOTION_NATIVE=0, or exported with that check
    disabled for the kernel's target, it exports and its call equals the eager one."""
    export = pytest.importorskip("jax.export", reason="jax.export needs absl on older jax (0.6.1)")

    motion = jm.interpolate(*SmoothMotion(np.random.default_rng(7)).samples(0.2, 9)[:2])
    t = jnp.linspace(0.0, 8.0, 7)
    expected = np.asarray(motion.position(t))
    with pytest.raises(ValueError, match="custom calls whose targets have no compatibility guarantees"):
        export.export(jax.jit(lambda m, s: m.position(s)))(motion, t)
    allowed = export.export(jax.jit(lambda m, s: m.position(s)),
                            disabled_checks=[export.DisabledSafetyCheck.custom_call("jaxmotion_evaluate_f64")])
    np.testing.assert_allclose(np.asarray(allowed(motion, t).call(motion, t)), expected, rtol=0, atol=1e-15)  # need 0
    monkeypatch.setenv("JAXMOTION_NATIVE", "0")
    exported = export.export(jax.jit(lambda m, s: m.position(s)))(motion, t)
    assert "jaxmotion_evaluate" not in exported.mlir_module()
    np.testing.assert_allclose(np.asarray(exported.call(motion, t)), expected, rtol=0, atol=1e-15)  # need 1.1e-16


@pytest.mark.skipif(not _native.available(), reason="kernel not built")
def test_lowered_for_a_gpu_the_programs_run_instead_of_the_kernel():
    """The GPU path without a GPU: lowered for CUDA (jax.export cross-lowers on this CPU
    machine), traced evaluation, its vmap and the construction hold no custom call, so they
    export without disabled checks; lowered for CPU and CUDA at once, the program keeps the
    kernel for CPU behind the platform switch and its call here equals the eager one."""
    export = pytest.importorskip("jax.export", reason="jax.export needs absl on older jax (0.6.1)")

    pos, quat = SmoothMotion(np.random.default_rng(7)).samples(0.2, 9)[:2]
    motion = jm.interpolate(pos, quat)
    t = jnp.linspace(-0.5, 8.5, 7)
    body = jnp.asarray([[0.1, 0.2, 0.3], [-1.0, 0.5, 2.0]])
    calls = {
        "pose": lambda m, s: m.pose(s),
        "points": lambda m, s: m.points(s, body),
        "vmap over parameters": lambda m, s: jax.vmap(m.position)(jnp.stack([s, s[::-1]])),
    }
    for name, f in calls.items():
        gpu = export.export(jax.jit(f), platforms=("cuda",))(motion, t)
        assert gpu.platforms == ("cuda",)
        assert "custom_call" not in gpu.mlir_module(), name
        both = export.export(jax.jit(f), platforms=("cpu", "cuda"), disabled_checks=[
            export.DisabledSafetyCheck.custom_call("jaxmotion_evaluate_f64")])(motion, t)
        assert "jaxmotion_evaluate_f64" in both.mlir_module(), name
        jax.tree_util.tree_map(lambda a, b: np.testing.assert_array_equal(np.asarray(a), np.asarray(b)),
                               both.call(motion, t), f(motion, t))
    built = export.export(jax.jit(lambda p, q: jm.interpolate(p, q, throw=False)), platforms=("cuda",))(pos, quat)
    assert "custom_call" not in built.mlir_module()
