"""Precision: float32 and float64 accuracy against the sampling step, and the float32 warning.

The documented law (jaxmotion._precision, docs/guides/precision.md): the median relative error of
the pair parameters is about 65 eps h_q^-2.4, h_q = |Q_{j+1} - Q_j|. These tests measure it.
"""

import re
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion, exact_default_inputs, exact_pair, qexp, qmul, stage_inputs

import jaxmotion as jm
from jaxmotion import _interpolate, _native
from jaxmotion._examples import load_example
from jaxmotion._precision import FLOAT32_WARN_ERROR
from jaxmotion._quaternion import align_quaternions

NAMES = ("rho1", "sigma0", "sigma2", "lam1")
EPS32 = float(np.finfo(np.float32).eps)

SHAPE = (40, 13)
"""Every law test's batch, 40 motions of 13 poses (240 pairs): one compiled shape a dtype."""

LAW_BAND = (1 / 4, 4)
"""The range of measured median / predicted that the law tests accept. The law was fitted
(benchmarks/precision.py) to seed 0, 40 motions of 21 poses, h = 0.4 ... 0.002; these
tests use other seeds, another motion length, other steps and real data. Measured out of
sample on SHAPE, median / predicted was 0.35-1.33 in float32 (16 seeds each of the float32
test's three steps), 0.31-2.06 for the float64 step and 0.37-2.87 end to end (12 seeds
each at h = 0.07, 0.03, 0.01): a 9x spread, which this 16x band holds with 1.2-1.4x to
spare. Beyond the tests' range the law is less good: at h_q 0.5-1.0 the median is 1.2-14x
the law; on real, noisy data 4e-6-5e-4 of it (test_on_real_data_...)."""


def _data(h, motions=20, n=21, seed=1):
    rng = np.random.default_rng(seed)
    rows = [SmoothMotion(rng).samples(h, n, start=rng.uniform(0, 5))[:2] for _ in range(motions)]
    p = np.stack([r[0] for r in rows]).astype(np.float32)
    q = np.stack([r[1] for r in rows]).astype(np.float32)
    return p, q  # float32 data: both precisions see the same numbers


def _params(motion):
    return np.stack([np.asarray(getattr(motion, k), np.float64) for k in NAMES], -1)


def _step(q):
    qa = np.asarray(align_quaternions(jnp.asarray(q, jnp.float64))[0])
    return float(np.median(np.linalg.norm(np.diff(qa, axis=-2), axis=-1)))


def _assert_within_the_law(median, predicted, what):
    lo, hi = LAW_BAND
    assert lo * predicted <= median <= hi * predicted, (what, median, predicted, median / predicted)


def _float32_and_float64(p, q):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jm.PrecisionWarning)
        m32 = jm.interpolate(p, q, throw=False)
    m64 = jm.interpolate(p.astype(np.float64), q.astype(np.float64), throw=False)
    assert m32.quat_control.dtype == jnp.float32 and m64.quat_control.dtype == jnp.float64
    return m32, m64


def _relative_errors(m32, m64):
    """Worst relative parameter error of each float64-admissible pair, float32 against float64."""
    ok = np.asarray(m64.admissible)
    return (np.abs(_params(m32) - _params(m64)) / np.abs(_params(m64))).max(-1)[ok]


@pytest.mark.parametrize("h, seed", [(0.15, 1), (0.07, 2), (0.1, 3)], ids=["h_q 0.29", "h_q 0.14", "h_q 0.19"])
def test_float32_error_follows_the_documented_law_out_of_sample(h, seed):
    """Out of sample (LAW_BAND), on SHAPE. Measured here: median / predicted 0.61, 0.86,
    0.59; admissibility decisions that differ from float64's 0, 2 and 0 of 240; the
    motions' median distance 6.6e-4, 9.5e-4, 3.9e-4 of the predicted error times the
    extent; the poses to 1.11, 1.16, 0.92 eps |C| and 2.25, 2.24, 2.09 eps in rotation."""
    n = SHAPE[1]
    p, q = _data(h, *SHAPE, seed)
    m32, m64 = _float32_and_float64(p, q)
    predicted = float(jm.precision_estimate(_step(q), np.float32))
    _assert_within_the_law(float(np.median(_relative_errors(m32, m64))), predicted, "float32")
    # admissibility decisions: the guide's 1.5% wrong at h_q = 0.1 (0-2.9% here over 16 seeds)
    differ = np.asarray(m32.admissible) != np.asarray(m64.admissible)
    assert differ.mean() <= 0.04, differ.sum()
    # what a user sees: the float32 motion's distance from the float64 one follows the
    # parameters' error (3.9-9.5e-4 of it times the extent, above; 2.8e-4-1.6e-3 over 16 seeds)
    t = np.linspace(0.0, n - 1.0, 201)
    extent = np.ptp(p, axis=1).max()
    dist = np.abs(np.asarray(m32.position(t.astype(np.float32)), np.float64) - np.asarray(m64.position(t)))
    assert np.median(dist) <= 3e-3 * predicted * extent, (np.median(dist) / extent, predicted)
    # every pose interpolated to float32's rounding (over 16 seeds: <= 1.9 eps |C|, <= 3.2 eps)
    pos_err, rot_err = jm.interpolation_error(m32, p, q)
    assert float(pos_err.max()) <= 4 * EPS32 * np.abs(p).max() and float(rot_err.max()) <= 6 * EPS32


def test_on_real_data_the_errors_are_far_below_the_law_which_describes_smooth_motions():
    """The bundled TUM recording (every fifth pose, its first 520 as SHAPE: h_q = 6.9e-3):
    the law predicts a float32 parameter error of 1.2 and every pair warns, but the measured
    median is 2.0e-5 and no admissibility decision differs from float64's; float64's step
    4.9e-14 where the law says 2.2e-9 (at strides 1-40, as one motion: float32 6e-6-1.6e-4,
    4e-6-5e-4 of the law, no decision differing; float64 7.5e-15-1.9e-13 against 3e-11-8e-8).
    The data's four-digit quaternions (rounding 5e-5) are far from the smooth curve whose
    near-degenerate systems the law describes (their defect is of order h_q^3: 3e-7 here),
    and that noise keeps the systems well conditioned. So the law and the warning are for
    smooth data; on such real data they are conservative by orders of magnitude."""
    poses = load_example(5)
    count = SHAPE[0] * SHAPE[1]
    q = poses.quaternions[:count].reshape(SHAPE + (4,)).astype(np.float32)
    p = (poses.positions[:count] - poses.positions[0]).reshape(SHAPE + (3,)).astype(np.float32)
    steps, rotating = _pair_steps(q)
    warns = int((rotating & (jm.precision_estimate(steps, np.float32) > FLOAT32_WARN_ERROR)).sum())
    assert warns == steps.size  # by the rule, every pair
    with pytest.warns(jm.PrecisionWarning, match=rf"float32: {warns} of {warns} pairs rotate too little"):
        jm.interpolate(p, q, throw=False)
    m32, m64 = _float32_and_float64(p, q)
    predicted = float(jm.precision_estimate(_step(q), np.float32))
    median = float(np.median(_relative_errors(m32, m64)))
    assert predicted > 1 and median <= 1e-4, (median, predicted)  # 2.0e-5 measured
    np.testing.assert_array_equal(np.asarray(m32.admissible), np.asarray(m64.admissible))
    # float64's step on the inputs stage's numbers, against their 50-digit solution
    inputs = stage_inputs(p.astype(np.float64), q.astype(np.float64))
    qa, u_even = np.asarray(inputs[1]), np.asarray(inputs[3])
    fields = _interpolate._stage_pairs(inputs[1], inputs[3])
    step = np.stack([np.asarray(fields[12 + i]) for i in range(4)], -1)
    exact = np.array([[exact_pair(qa[i, k], qa[i, k + 1], qa[i, k + 2], u_even[i, k // 2], u_even[i, k // 2 + 1])
                       for k in range(0, qa.shape[1] - 2, 2)] for i in range(qa.shape[0])])
    median = float(np.median((np.abs(step - exact) / np.abs(exact)).max(-1)))
    assert median <= 2e-13, median  # 4.9e-14 measured; the law: 2.2e-9


@pytest.fixture(scope="module")
def float64_cases():
    """Out-of-sample float64 data (SHAPE) at h = 0.07 and 0.01 (h_q 0.13 and 0.017), seed
    3, with the inputs stage's complete inputs."""
    cases = {}
    for h in (0.07, 0.01):
        p, q = (x.astype(np.float64) for x in _data(h, *SHAPE, seed=3))
        cases[h] = (p, q, stage_inputs(p, q))
    return cases


@pytest.mark.parametrize("h", [0.07, 0.01])
def test_float64_error_follows_the_documented_law_out_of_sample(float64_cases, h):
    """The law is the rotation step's error on its system as given: the reference solves
    the very numbers the step is given (the inputs stage's), so that no rounding of the
    inputs enters. Both implementations of the step: the compiled kernel and the stages.
    Measured here: median / predicted 0.51 and 0.48 (h = 0.07), 1.40 and 0.86 (h = 0.01)."""
    p, q, inputs = float64_cases[h]
    qa, u_even = np.asarray(inputs[1]), np.asarray(inputs[3])
    fields = _interpolate._stage_pairs(inputs[1], inputs[3])
    paths = {"stages": np.stack([np.asarray(fields[12 + i]) for i in range(4)], -1)}
    if _native.available():
        paths["kernel"] = _params(_native.construct(*inputs))
    exact = np.array([[exact_pair(qa[i, k], qa[i, k + 1], qa[i, k + 2], u_even[i, k // 2], u_even[i, k // 2 + 1])
                       for k in range(0, qa.shape[1] - 2, 2)] for i in range(qa.shape[0])])
    predicted = float(jm.precision_estimate(_step(q), np.float64))
    for name, params in paths.items():
        _assert_within_the_law(float(np.median((np.abs(params - exact) / np.abs(exact)).max(-1))), predicted, name)


@pytest.mark.parametrize("h", [0.07, 0.01])
def test_float64_from_the_data_the_kernels_estimates_are_as_accurate_as_the_stages(float64_cases, h):
    """End to end, from the data: the parameters against the 50-digit solution of the
    50-digit default inputs. The estimates' rounding enters a system of condition ~h^-3, so
    this error exceeds the step's alone (docs/guides/precision.md), alike for the compiled
    kernel's own estimates and the inputs stage's. Measured here: kernel / stages 0.83 and
    0.83, median / predicted 0.57 and 0.69 (h = 0.07), 1.44 and 1.74 (h = 0.01); over 12
    seeds kernel / stages was 0.71-1.11."""
    p, q, _ = float64_cases[h]
    exact = []
    for i in range(q.shape[0]):
        qe, ue = exact_default_inputs(q[i])
        exact.append([exact_pair(qe[k], qe[k + 1], qe[k + 2], ue[k], ue[k + 2]) for k in range(0, len(qe) - 2, 2)])
    exact = np.array(exact)
    errors = {}
    for native in ("1", "0"):
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("JAXMOTION_NATIVE", native)
            motion = jm.interpolate(p, q, throw=False)  # (the float32 test's compiled float64 construction)
        errors[native] = float(np.median((np.abs(_params(motion) - exact) / np.abs(exact)).max(-1)))
    predicted = float(jm.precision_estimate(_step(q), np.float64))
    assert errors["1"] <= 1.5 * errors["0"] and errors["0"] <= 1.5 * errors["1"], errors
    for native, error in errors.items():
        _assert_within_the_law(error, predicted, f"end to end, JAXMOTION_NATIVE={native}")


def _pair_steps(q):
    """The documented rule's step of each pair of ``q (..., n, 4)`` (the mean of its two
    chords |Q_{j+1} - f Q_j| of unit quaternions, f = ±1 the sign that aligns them) and
    whether the pair rotates (a chord above 64 float32 eps), from the data in NumPy."""
    u = np.asarray(q, np.float64) / np.linalg.norm(np.asarray(q, np.float64), axis=-1, keepdims=True)
    a, b = u[..., :-1, :], u[..., 1:, :]
    chord = np.minimum(np.linalg.norm(b - a, axis=-1), np.linalg.norm(b + a, axis=-1))
    return 0.5 * (chord[..., 0::2] + chord[..., 1::2]), np.maximum(chord[..., 0::2], chord[..., 1::2]) > 64 * EPS32


def test_float32_warns_where_it_cannot_deliver_and_only_there():
    """The rule (jaxmotion._precision): a pair warns where it rotates and its predicted
    error, precision_estimate(step, float32), passes FLOAT32_WARN_ERROR. At h = 0.07 some
    pairs of these two motions do and some do not (no step within 3% of the threshold); the
    warning counts them, names the one with the smallest step and its predicted error."""
    p, q = _data(0.07, motions=2, seed=2)
    steps, rotating = _pair_steps(q)
    warns = rotating & (jm.precision_estimate(steps, np.float32) > FLOAT32_WARN_ERROR)
    assert 0 < warns.sum() < warns.size
    with pytest.warns(jm.PrecisionWarning, match=r"Use float64") as caught:
        jm.interpolate(p, q)
    (text,) = [str(w.message) for w in caught]
    found = re.search(r"float32: (\d+) of (\d+) pairs .* pair \((\d+), (\d+)\), quaternion step (\S+), predicted "
                      r"relative error of its parameters (\S+);", text)
    count, total, i, k = (int(x) for x in found.groups()[:4])
    step, predicted = (float(x) for x in found.groups()[4:])
    assert (count, total) == (int(warns.sum()), warns.size), text
    worst = np.unravel_index(np.argmin(np.where(rotating, steps, np.inf)), steps.shape)
    assert (i, k) == tuple(int(x) for x in worst), text
    np.testing.assert_allclose(step, steps[worst], rtol=0.05)  # printed to 2 digits
    np.testing.assert_allclose(predicted, jm.precision_estimate(steps[worst], np.float32), rtol=0.5)  # 1 digit
    p, q = _data(0.8, motions=2, seed=0)
    assert (jm.precision_estimate(_pair_steps(q)[0], np.float32) < FLOAT32_WARN_ERROR / 2).all()  # by the rule: none
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jm.interpolate(p, q)  # coarse data: no warning
        still = np.broadcast_to(q[:, :1], q.shape).copy()  # no rotation: the constant closed form
        jm.interpolate(p, still)
        jm.interpolate(p.astype(np.float64), jnp.asarray(_data(0.02, motions=2)[1], jnp.float64))  # float64: none


def _position_rounding(pos):
    """The documented rule's relative rounding eps·|C|/|ΔC| of each pair of ``pos (n, 3)``
    (|ΔC| the mean of its two chords, |C| the largest distance of its three poses), in NumPy."""
    pos = np.asarray(pos, np.float64)
    a, b, c = pos[0:-2:2], pos[1::2], pos[2::2]
    step = 0.5 * (np.linalg.norm(b - a, axis=-1) + np.linalg.norm(c - b, axis=-1))
    dist = np.max([np.linalg.norm(x, axis=-1) for x in (a, b, c)], axis=0)
    return EPS32 * dist / step


def test_float32_positions_far_from_the_origin_warn_and_an_origin_near_the_data_does_not():
    """Positions 1.3e5 from the origin with steps of 0.07-0.6 (median 0.32): float32 spaces
    numbers 0.0078 apart there; the warning counts the pairs whose rounding passes
    FLOAT32_WARN_ERROR (all 10 here; 3 of 10 at 1.6e3, below), names the worst with its
    step, distance and eps·distance/step (the steps' relative rounding), and gives the
    remedy. The same data less an origin near them, float64, a traced call, and a pose held
    still (zero steps) at the same distance do not warn."""
    p, q, _, _ = SmoothMotion(np.random.default_rng(0)).samples(0.16, 21)  # quaternion steps ~0.3: no rotation warning
    offset = np.array([1e5, -7e4, 3e4])
    far = (p + offset).astype(np.float32)
    rule = _position_rounding(far)
    with pytest.warns(jm.PrecisionWarning, match=rf"float32: {(rule > FLOAT32_WARN_ERROR).sum()} of {rule.size} pairs "
                      "move too little") as caught:
        jm.interpolate(far, q.astype(np.float32))
    (warning,) = [w for w in caught if "move too little" in str(w.message)]
    assert warning.filename == __file__
    text = str(warning.message)
    assert "Subtract an origin near the data first (positions - positions[..., :1, :]" in text
    pair = int(re.search(r"worst: pair \((\d+),\)", text).group(1))
    assert pair == np.argmax(rule), text
    found = re.search(r"step (\S+) at distance (\S+): rounding changes its steps by (\S+),", text)
    step, dist, rel = (float(x) for x in found.groups())
    poses = far[2 * pair: 2 * pair + 3].astype(np.float64)
    np.testing.assert_allclose(step, np.linalg.norm(np.diff(poses, axis=0), axis=-1).mean(), rtol=0.05)  # 2 digits
    np.testing.assert_allclose(dist, np.linalg.norm(poses, axis=-1).max(), rtol=0.05)
    np.testing.assert_allclose(rel, rule[pair], rtol=0.35)  # printed to 1 digit: off by up to 1/3
    # the steps float32 gives are off by about that much: 0.32 of it here (0.14-0.32 over 4 seeds)
    exact = np.linalg.norm(np.diff(p + offset, axis=0), axis=-1)
    rounded = np.linalg.norm(np.diff(far.astype(np.float64), axis=0), axis=-1)
    assert 0.1 * rule[pair] < np.abs(rounded / exact - 1).max() < rule[pair]
    nearer = (p + offset / 80).astype(np.float32)  # 1.6e3 from the origin: only some pairs pass
    rule = _position_rounding(nearer)
    assert 0 < (rule > FLOAT32_WARN_ERROR).sum() < rule.size and np.abs(rule / FLOAT32_WARN_ERROR - 1).min() > 0.05
    with pytest.warns(jm.PrecisionWarning, match=rf"float32: {(rule > FLOAT32_WARN_ERROR).sum()} of 10 pairs move"):
        jm.interpolate(nearer, q.astype(np.float32))
    still = np.broadcast_to(far[:1], far.shape).copy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jm.interpolate((p - p[0]).astype(np.float32), q.astype(np.float32))
        jm.interpolate(p + offset, q)  # float64
        jax.jit(jm.interpolate)(far, q.astype(np.float32))
        jm.interpolate(still, q.astype(np.float32))


def test_exactly_degenerate_float32_data_keep_their_closed_forms():
    """Float32 data that are exactly degenerate get their closed forms' statuses, and the
    closed forms' motions: through the poses (needed <= 0.45 eps |C| and 1.41 eps), about
    the fixed axis (1.1 eps), at the one orientation (exactly)."""
    p = SmoothMotion(np.random.default_rng(0)).samples(0.2, 9)[0].astype(np.float32)
    axis = np.array([0.0, 0.6, 0.8])
    ref = np.full(4, 0.5)
    fixed = np.stack([qmul(qexp(0.5 * a * axis), ref) for a in 0.3 * np.arange(9)]).astype(np.float32)
    in_s = SmoothMotion(np.random.default_rng(5)).samples(0.15, 9)[1]
    in_s[:, 3] = 0.0
    in_s = (in_s / np.linalg.norm(in_s, axis=-1, keepdims=True)).astype(np.float32)
    t = np.linspace(0.0, 8.0, 33, dtype=np.float32)
    for q, code in ((fixed, jm.PairStatus.FIXED_AXIS), (np.broadcast_to(fixed[:1], (9, 4)).copy(),
                    jm.PairStatus.CONSTANT_ORIENTATION), (in_s, jm.PairStatus.POSES_IN_SUBSPACE)):
        motion = jm.interpolate(p, q)
        np.testing.assert_array_equal(np.asarray(motion.status), code)
        pos_err, rot_err = jm.interpolation_error(motion, p, q)
        assert float(pos_err.max()) <= 2 * EPS32 * np.abs(p).max() and float(rot_err.max()) <= 4 * EPS32, code
        if code == jm.PairStatus.FIXED_AXIS:  # Q(t) = exp(a(t) axis / 2) ref: R(t) R(ref)^T keeps the axis
            turned = np.asarray(motion.rotation(t), np.float64) @ np.asarray(jm.rotation_matrix(ref)).T @ axis
            np.testing.assert_allclose(turned, np.broadcast_to(axis, turned.shape), rtol=0, atol=4 * EPS32)
        if code == jm.PairStatus.CONSTANT_ORIENTATION:
            np.testing.assert_allclose(np.asarray(motion.quaternion(t)), np.broadcast_to(q[0], (33, 4)), rtol=0,
                                       atol=2 * EPS32)


UTM_SHIFT = np.array([5.4e6, 4.2e5, 120.0])
"""A geo-referenced origin: the scale of UTM easting and northing (metres), where float64
spaces numbers 9.3e-10 apart."""


@pytest.mark.parametrize("build", ["interpolate", "interpolate, pure JAX", "tune with times", "tune, ragged batch"])
def test_far_from_the_origin_a_motion_is_as_precise_as_at_it(build, monkeypatch):
    """The bundled TUM trajectory moved by UTM_SHIFT (``far``) against the same numbers moved
    back, exactly (``near``): each segment's numerator is stored relative to its first
    position (``Motion.origins``) and the estimators see the positions relative to the
    first, so the G1 defects, the velocities and the accelerations in time are the same
    (equal to the bit here; the targets are 10x and 1e-10 relative), and positions differ
    by the rounding of the far coordinates only. With the numerators in world coordinates
    (as before) the defect was 4.3e-8 at the median knot against 1.9e-14 near the origin
    and velocities differed by 2e-8 relative; with the estimators on world coordinates
    velocities still differed by 5e-10 (the end ghosts, 4 C_0 - 6 C_1 + ..., round at |C|),
    and in a ragged batch the padding's ghost did the same at the last pose of a shorter
    motion (3e-7 relative in its tangent)."""
    poses = load_example()
    if build == "tune, ragged batch":  # test_tune's ragged batch: 3 x 41 poses, the second 21 of them
        _far_ragged_batch(poses)
        return
    if build == "tune with times":  # every fifth pose: the shape of test_timing's tuned excerpt
        times, pos, quat = poses.times[::5][:101], poses.positions[::5][:101], poses.quaternions[::5][:101]
    else:  # 100 Hz: steps of about 1 mm, the hardest for rounding at 5.4e6 m
        times, pos, quat = poses.times[:999], poses.positions[:999], poses.quaternions[:999]
    if build == "interpolate, pure JAX":
        monkeypatch.setenv("JAXMOTION_NATIVE", "0")
    far = pos + UTM_SHIFT
    near = far - UTM_SHIFT  # exact (Sterbenz): the same data at the origin
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # untuned: retime reports its C0 knots
        if build == "tune with times":
            motions = [jm.tune(x, quat, times=times) for x in (near, far)]
        else:
            motions = [jm.interpolate(x, quat) for x in (near, far)]
        timed = [jm.retime(m, times) for m in motions]
    (g_near, g_far) = (np.asarray(jm.g1_check(m).defect) for m in motions)
    g1 = g_near <= 1e-9  # the knots that are G1 at the origin
    assert g1.mean() > 0.6, g1.mean()
    assert g_far[g1].max() <= 10 * g_near[g1].max() and g_far[g1].max() <= 1e-9, (g_far[g1].max(), g_near[g1].max())
    tau = np.linspace(times[0], times[-1], 1501)
    for name in ("velocity", "angular_velocity", "acceleration", "body_angular_velocity"):
        a, b = (np.asarray(getattr(tm, name)(tau)) for tm in timed)
        scale = np.linalg.norm(a, axis=-1).max()
        assert np.linalg.norm(b - a, axis=-1).max() <= 1e-14 * scale, name  # need 0 (the target is 1e-10)
    ulp = np.spacing(np.abs(UTM_SHIFT))
    moved = np.asarray(timed[1].position(tau)) - UTM_SHIFT
    assert (np.abs(moved - np.asarray(timed[0].position(tau))) <= 2 * ulp).all()
    assert np.array_equal(np.asarray(motions[1].origins), far[:-1])  # the data themselves, not rounded
    pos_err, _ = jm.interpolation_error(motions[1], far, quat)
    assert float(pos_err.max()) <= ulp.max()  # need 0 at the segments' first poses, rounding at the last


def _far_ragged_batch(poses):
    """tune(lengths=) far from the origin and near it: the same tangents and velocities."""
    excerpts = [(poses.positions[::10][:41], poses.quaternions[::10][:41]),
                (poses.positions[::50][:21], poses.quaternions[::50][:21]),
                (poses.positions[:41], poses.quaternions[:41])]
    pad = lambda x: np.concatenate([x, np.full((41 - len(x), x.shape[1]), np.nan)])  # noqa: E731
    far = np.stack([pad(p + UTM_SHIFT) for p, _ in excerpts])
    near = far - UTM_SHIFT
    quat = np.stack([pad(q) for _, q in excerpts])
    lengths = np.array([41, 21, 41])
    motions = [jm.tune(x, quat, lengths=lengths) for x in (near, far)]
    t = np.linspace(0.0, 40.0, 801)
    a, b = (np.asarray(m.velocity(t)) for m in motions)
    for k, length in enumerate(lengths):  # each motion over its own poses
        inside = t <= length - 1
        scale = np.linalg.norm(a[k, inside], axis=-1).max()
        assert np.linalg.norm(b[k, inside] - a[k, inside], axis=-1).max() <= 1e-14 * scale, k  # need 0
