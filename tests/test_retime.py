"""retime: through every pose at its timestamp, C1 in time, degree kept, bad times, batching,
gradients, and the C0 fallback at inadmissible pairs."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion, check_grads, qexp, qmul
from scipy.interpolate import CubicSpline

import jaxmotion as jm
from jaxmotion._examples import load_example


def _smooth(seed=0, n=13, h=0.15):
    rng = np.random.default_rng(seed)
    pos, quat, _, _ = SmoothMotion(rng).samples(h, n)
    times = np.cumsum(rng.uniform(0.05, 0.3, size=n)) + 100.0  # uneven steps, seconds
    return pos, quat, times


def _angle(q, r):
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    return 2 * np.arccos(np.clip(np.abs(np.sum(q * r, axis=-1)), 0, 1))


def _aligned(q):
    """Quaternions with signs flipped so that neighbours have positive dot products."""
    return q * np.cumprod(np.r_[1.0, np.sign(np.sum(q[1:] * q[:-1], axis=-1))])[:, None]


def test_through_every_pose_at_its_timestamp_and_c1_at_every_knot():
    pos, quat, times = _smooth()
    motion = jm.interpolate(pos, quat)
    assert bool(jnp.all(motion.admissible))
    timed = jm.retime(motion, times)
    assert bool(jnp.all(timed.c1))
    assert np.abs(np.asarray(timed.position(times)) - pos).max() <= 2e-15  # measured 2.2e-16 (one ulp at |v| ~ 1)
    assert _angle(np.asarray(timed.quaternion(times)), quat).max() <= 1e-7  # arccos: sqrt(eps) floor (measured 0)
    np.testing.assert_allclose(np.asarray(timed.rotation(times)),
                               np.asarray(jm.rotation_matrix(jnp.asarray(quat))), atol=2e-15)  # measured 2.2e-16
    tau = np.linspace(times[0] - 0.1, times[-1] + 0.1, 37)
    position, quaternion = timed.pose(tau)  # one pass, the same numbers as the two calls
    np.testing.assert_array_equal(np.asarray(position), np.asarray(timed.position(tau)))
    np.testing.assert_array_equal(np.asarray(quaternion), np.asarray(timed.quaternion(tau)))
    left, right = (np.asarray(x) for x in timed.knot_velocities())
    rel = np.linalg.norm(left - right, axis=-1) / np.linalg.norm(right, axis=-1)
    assert rel.max() <= 3e-14  # measured 3.3e-15
    # without retiming (t -> τ piecewise linear) the velocity jumps at the knots
    h = np.diff(times)
    left_t, right_t = (np.asarray(x)[..., :3] for x in motion.knot_derivatives())
    plain = np.linalg.norm(right_t / h[1:, None] - left_t / h[:-1, None], axis=-1) / np.linalg.norm(right_t, axis=-1)
    assert plain.max() > 1e-2  # measured 8.0


def test_velocities_are_time_derivatives_and_continuous_across_knots():
    """Independent of knot_velocities: central differences of position and rotation in τ."""
    pos, quat, times = _smooth(seed=1)
    timed = jm.retime(jm.interpolate(pos, quat), times)
    tau = np.sort(np.random.default_rng(2).uniform(times[0], times[-1], 50))
    d = 1e-6  # the differences' error is rounding, ~eps |v(τ)| / d (truncation, d^2 |v'''| / 6, is ~1e-12)
    fd_v = (np.asarray(timed.position(tau + d)) - np.asarray(timed.position(tau - d))) / (2 * d)
    np.testing.assert_allclose(np.asarray(timed.velocity(tau)), fd_v, rtol=0, atol=5e-8)  # measured 9.3e-9
    r = np.asarray(timed.rotation(tau))
    dr = (np.asarray(timed.rotation(tau + d)) - np.asarray(timed.rotation(tau - d))) / (2 * d)
    skew = dr @ np.swapaxes(r, -1, -2)  # Ṙ Rᵀ = [ω]x
    omega = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=-1)
    np.testing.assert_allclose(np.asarray(timed.angular_velocity(tau)), omega, rtol=0, atol=3e-8)  # measured 4.3e-9
    # just before and after each interior knot: velocities agree to first order in the offset
    # (measured 5.7e-6 and 3.6e-6 at 1e-7: the second derivative's jump over a step of 2e-7)
    eps = 1e-7
    knots = times[1:-1]
    for f in (timed.velocity, timed.angular_velocity):
        below, above = np.asarray(f(knots - eps)), np.asarray(f(knots + eps))
        assert (np.linalg.norm(above - below, axis=-1) / np.linalg.norm(above, axis=-1)).max() < 1e-5


def test_timed_motion_is_the_motion_through_monotone_rational_time_maps():
    """t = j + φ_j(u) with φ_j the rational quadratic of weights 1, w, 1 and control values
    0, c, 1 (w = (a + b)/2, c = a/(a + b)), written out here from its definition; the
    library's own time map (the knot parameter it evaluates at) is that one, and increasing."""
    pos, quat, times = _smooth(seed=3)
    motion = jm.interpolate(pos, quat)
    timed = jm.retime(motion, times)
    assert timed.motion is not motion and np.array_equal(np.asarray(timed.motion.quat_control),
                                                           np.asarray(motion.quat_control))
    u = np.linspace(0.0, 1.0, 11)[1:-1]
    slopes = np.asarray(timed.slopes)
    assert slopes.min() >= (1 - 1e-12) / 8 and slopes.max() <= 8 * (1 + 1e-12)  # MAX_SLOPE
    j = np.arange(motion.num_segments)[:, None]  # (segments, 1) against u (9,): one call for all segments
    a, b = slopes[:, :1], slopes[:, 1:]
    w, c = 0.5 * (a + b), a / (a + b)
    b0, b1, b2 = (1 - u) ** 2, 2 * u * (1 - u), u**2
    s = (w * c * b1 + b2) / (b0 + w * b1 + b2)
    tau = times[j] + u * np.diff(times)[j]
    local = jax.jit(lambda timed, tau: timed._local(tau))  # (t, dt/dτ, segment): one program, not op by op
    t, _, segment = (np.asarray(x) for x in local(timed, tau))
    assert np.all(segment == j)
    # τ rounded at ~100 moves u by ~1e-14 / h_j: measured 1.0e-13
    np.testing.assert_allclose(t, j + s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(timed.position(tau)), np.asarray(motion.position(j + s)),
                               rtol=0, atol=3e-13)  # measured 3.8e-14
    np.testing.assert_allclose(np.asarray(timed.rotation(tau)), np.asarray(motion.rotation(j + s)),
                               rtol=0, atol=1.5e-13)  # measured 1.4e-14
    # the library's map from τ to t over all segments: strictly increasing, with dt/dτ > 0
    t, rate, _ = (np.asarray(x) for x in local(timed, np.linspace(times[0], times[-1], 2001)))
    assert np.all(np.diff(t) > 0) and np.all(rate > 0)  # measured: steps >= 6.8e-4, rates >= 0.64


def test_knot_speeds_follow_the_data():
    """The speed in time at each knot fits the data's velocity there (the C2 cubic splines
    of positions and quaternions through the poses in time, here from scipy): on smooth data
    the retimed velocities, linear and angular, match them to O(h^2) relative, where the knot
    parameter scaled to each step (the piecewise-linear time map) is off by O(1) on these
    uneven steps."""
    pos, quat, times = _smooth(seed=4, n=41, h=0.05)
    motion = jm.interpolate(pos, quat)
    timed = jm.retime(motion, times)
    h = np.diff(times)
    _, right = (np.asarray(x) for x in timed.knot_velocities())
    relative = lambda got, want: np.linalg.norm(got - want, axis=-1) / np.linalg.norm(want, axis=-1)  # noqa: E731
    spline = CubicSpline(times, pos)(times[1:-1], 1)
    _, plain = (np.asarray(x) for x in motion.knot_derivatives())
    rel, plain_rel = relative(right[:, :3], spline), relative(plain[:, :3] / h[1:, None], spline)
    assert np.median(rel) < 0.03 and np.median(plain_rel) > 0.15  # measured 0.016 against 0.23
    # rotation: the spline of the sign-aligned quaternions' components, ω = 2 vec(q' q̄) / |q|^2 (world frame)
    quat_spline = CubicSpline(times, _aligned(quat))
    q, dq = quat_spline(times[1:-1]), quat_spline(times[1:-1], 1)
    omega = 2 * qmul(dq, q * np.array([1.0, -1.0, -1.0, -1.0]))[:, 1:] / np.sum(q * q, axis=-1, keepdims=True)
    plain_omega = np.asarray(motion.angular_velocity(np.arange(1.0, motion.num_segments))) / h[1:, None]
    rel, plain_rel = relative(right[:, 3:], omega), relative(plain_omega, omega)
    assert np.median(rel) < 0.012 and np.median(plain_rel) > 0.15  # measured 0.0061 against 0.23


def test_time_reversal_and_a_change_of_time_units():
    """Reversing the poses and the times (τ -> -τ) gives the same motion backwards; times in
    other units and from another origin (τ -> c τ + d) give the same poses, velocities / c.
    (|v| <= 1.7, |v'| <= 6.2, |ω| <= 7.4 here; the angles' floor is arccos's, sqrt(eps).)"""
    pos, quat, times = _smooth(seed=5)
    timed = jm.retime(jm.interpolate(pos, quat), times)
    back = jm.retime(jm.interpolate(pos[::-1], quat[::-1]), -times[::-1])
    tau = np.linspace(times[0], times[-1], 57)
    close = lambda got, want, tol: np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=0, atol=tol)  # noqa: E731
    close(back.position(-tau), timed.position(tau), 5e-14)  # measured 7.6e-15
    assert _angle(np.asarray(back.quaternion(-tau)), np.asarray(timed.quaternion(tau))).max() < 1e-7  # 3.0e-8
    close(back.velocity(-tau), -np.asarray(timed.velocity(tau)), 1.5e-12)  # measured 1.6e-13
    close(back.angular_velocity(-tau), -np.asarray(timed.angular_velocity(tau)), 1.5e-12)  # measured 1.5e-13
    close(np.asarray(back.slopes)[::-1, ::-1], timed.slopes, 4e-11)  # the time maps reversed: measured 4.3e-12
    c, d = 1e3, -5e4  # milliseconds, another origin
    scaled = jm.retime(jm.interpolate(pos, quat), c * times + d)
    np.testing.assert_allclose(np.asarray(scaled.slopes), np.asarray(timed.slopes), rtol=1e-12)  # measured 1.2e-13
    close(scaled.position(c * tau + d), timed.position(tau), 4e-13)  # measured 4.4e-14
    assert _angle(np.asarray(scaled.quaternion(c * tau + d)), np.asarray(timed.quaternion(tau))).max() < 1e-7  # 3.0e-8
    close(c * np.asarray(scaled.velocity(c * tau + d)), timed.velocity(tau), 1e-11)  # measured 1.1e-12
    close(c * np.asarray(scaled.angular_velocity(c * tau + d)), timed.angular_velocity(tau), 1e-11)  # measured 1.2e-12


@pytest.mark.parametrize("times,match", [
    (lambda t: t[::-1].copy(), "strictly increasing"),
    (lambda t: np.concatenate([t[:4], t[3:4], t[5:]]), r"times\[3\].*times\[4\]"),
    (lambda t: t[:-1], "expected 13 timestamps"),
    (lambda t: t[0], r"expected 13 timestamps .* got shape \(\)"),
    (lambda t: np.where(np.arange(t.size) == 2, np.nan, t), "finite"),
])
def test_bad_times_are_clear_errors(times, match):
    pos, quat, t = _smooth()
    motion = jm.interpolate(pos, quat)
    with pytest.raises(ValueError, match=match):
        jm.retime(motion, times(t))


def test_float64_timestamps_on_a_float32_motion():
    # epoch timestamps (~1.3e9 s, as in TUM files) are 128 s apart in float32: casting them to
    # the motion's dtype merges neighbours (an error that says so, not "repeated poses"), or,
    # less far from zero, changes the steps (a PrecisionWarning); relative times are exact
    pos, quat, t = _smooth()
    motion = jm.interpolate(pos.astype(np.float32), quat.astype(np.float32))
    epoch = 1305031098.6659 + (t - t[0])
    with pytest.raises(ValueError, match=r"strictly increasing as given \(float64\).*round to the same float32.*"
                                         r"spacing there is 128.*times - times\[\.\.\., :1\]"):
        jm.retime(motion, epoch)
    with pytest.warns(jm.PrecisionWarning, match="changes a time step by"):
        jm.retime(motion, 1e5 + (t - t[0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", jm.PrecisionWarning)
        timed = jm.retime(motion, epoch - epoch[0], warn=False)
    assert timed.times.dtype == np.float32
    np.testing.assert_allclose(np.asarray(timed.times), t - t[0], rtol=1e-6)
    # already float32 (merged before the call): the error says what rounding may have done
    with pytest.raises(ValueError, match=r"drop or merge repeated poses first \(or, if they were float64 "
                                         r"timestamps, rounding to float32 merged them"):
        jm.retime(motion, epoch.astype(np.float32))
    with pytest.raises(ValueError, match=r"repeated poses first$"):  # float64: no such hint
        jm.retime(jm.interpolate(pos, quat), np.concatenate([t[:4], t[3:4], t[5:]]))


def test_bad_times_inside_jit_are_flagged_not_nan():
    pos, quat, t = _smooth()
    motion = jm.interpolate(pos, quat)
    bad = t.copy()
    bad[5] = bad[4]
    timed = jax.jit(jm.retime)(motion, jnp.asarray(bad))
    assert not bool(timed.valid_times[4]) and bool(jnp.all(timed.valid_times.at[4].set(True)))
    assert not bool(timed.c1[3]) and not bool(timed.c1[4])
    assert np.isfinite(np.asarray(timed.slopes)).all()
    assert np.isfinite(np.asarray(timed.position(jnp.linspace(t[0], t[-1], 100)))).all()


def test_batched_equals_unbatched():
    cases = [_smooth(seed=s) for s in (6, 7, 8)]
    pos = np.stack([c[0] for c in cases])
    quat = np.stack([c[1] for c in cases])
    times = np.stack([c[2] for c in cases])
    batched = jm.retime(jm.interpolate(pos, quat), times)
    tau = np.linspace(100.0, 101.5, 37)
    for k in range(3):
        single = jm.retime(jm.interpolate(pos[k], quat[k]), times[k])
        np.testing.assert_allclose(np.asarray(batched.slopes[k]), np.asarray(single.slopes), atol=1e-13)
        for name in ("position", "quaternion", "velocity", "angular_velocity"):
            np.testing.assert_allclose(np.asarray(getattr(batched, name)(tau))[k],
                                       np.asarray(getattr(single, name)(tau)), atol=1e-11)
    # many knots (149 inner ones: TimedMotion._local binary-searches past 32, counts up to 32):
    # at random τ inside the segments, the motion at t = j + φ_j(u), φ_j written out as in
    # test_timed_motion_is_the_motion_through_monotone_rational_time_maps (a wrong segment is off by >= 1.7e-5)
    long_pos, long_quat, _, _ = SmoothMotion(np.random.default_rng(9)).samples(0.05, 151)
    long_times = np.cumsum(np.random.default_rng(10).uniform(0.05, 0.2, 151))
    long_motion = jm.interpolate(long_pos, long_quat)
    timed = jm.retime(long_motion, long_times, warn=False)
    np.testing.assert_allclose(np.asarray(timed.position(long_times)), long_pos, rtol=0, atol=1.5e-14)  # 1.8e-15
    rng = np.random.default_rng(12)
    j, u = rng.integers(0, 150, 200), rng.uniform(0.0, 1.0, 200)
    a, b = np.asarray(timed.slopes)[j].T
    w, c = 0.5 * (a + b), a / (a + b)
    s = (w * c * 2 * u * (1 - u) + u**2) / ((1 - u) ** 2 + w * 2 * u * (1 - u) + u**2)
    long_tau = long_times[j] + u * np.diff(long_times)[j]
    np.testing.assert_allclose(np.asarray(timed.position(long_tau)), np.asarray(long_motion.position(j + s)),
                               rtol=0, atol=7e-14)  # measured 7.1e-15 (|v| <= 7.4)
    np.testing.assert_allclose(np.asarray(timed.rotation(long_tau)), np.asarray(long_motion.rotation(j + s)),
                               rtol=0, atol=1.3e-13)  # measured 1.3e-14
    # methods are callable pytrees over the timed motion (pytree_method): jit arguments
    call = jax.jit(lambda fn, t: fn(t))
    for name in ("position", "quaternion", "velocity"):
        bound = getattr(batched, name)
        leaves, own = jax.tree_util.tree_leaves(bound), jax.tree_util.tree_leaves(batched)
        assert len(leaves) == len(own) and all(a is b for a, b in zip(leaves, own))
        np.testing.assert_allclose(np.asarray(call(bound, tau)), np.asarray(bound(tau)), atol=1e-12)


def test_gradients_in_times_and_positions_match_finite_differences():
    pos, quat, times = _smooth(seed=11)
    tau = jnp.asarray(np.linspace(times[0] + 0.01, times[-1] - 0.01, 7))

    def loss(times, pos):
        timed = jm.retime(jm.interpolate(pos, jnp.asarray(quat)), times, warn=False)
        return jnp.sum(timed.velocity(tau) ** 2) + jnp.sum(timed.angular_velocity(tau) ** 2)

    # the whole gradient (all 13 times, all 39 coordinates) along two random directions, with
    # steps of 1e-5 (truncation of the extrapolation and rounding of the loss, 73, balance there),
    # loss called as given (eagerly): measured relative 4.2e-12 and 1.9e-13 on slopes 972 and -755
    check_grads(loss, (times, pos), eps=1e-5, rtol=3e-11, atol=0, forward=False, compile=False)


def _c1_rule(motion, times):
    """Knots that may be C1 (the G1 factor usable, both pairs solved), and those where the factor
    is within the slopes' reach of the ratio of the time steps, from the motion's parameters."""
    factor = np.asarray(jm.knot_factors(motion))
    solved = np.repeat(~np.isin(np.asarray(motion.status), [jm.PairStatus.DEGENERATE_SUBSPACE,
                                                          jm.PairStatus.NONFINITE_INPUT]), 2)
    usable = (factor >= np.sqrt(np.finfo(float).eps)) & (factor <= 1 / np.sqrt(np.finfo(float).eps))
    h = np.diff(times)
    ratio = np.where(factor > 0, factor * h[:-1] / h[1:], 1.0)
    reachable = np.abs(np.log(ratio)) <= 2 * np.log(8.0)  # slopes in [1/8, 8] on both sides
    return usable & solved[:-1] & solved[1:], reachable


def test_inadmissible_pair_falls_back_to_c0_and_says_so():
    poses = load_example()
    n = 41
    motion = jm.interpolate(poses.positions[:n], poses.quaternions[:n])
    factor = np.asarray(jm.knot_factors(motion))
    assert (factor <= 0).any()  # real data: some knots have no positive G1 factor
    with pytest.warns(UserWarning, match="cannot be C1"):
        timed = jm.retime(motion, poses.times[:n])
    c1 = np.asarray(timed.c1)
    # (on these 41 poses no usable, solved knot is out of reach, 23 of 39 are C1: the reachable term is
    # exercised by test_whole_real_file_c1_exactly_where_the_factor_and_the_steps_allow, where it decides 44 knots)
    usable_and_solved, reachable = _c1_rule(motion, poses.times[:n])
    np.testing.assert_array_equal(c1, usable_and_solved & reachable)
    # still through every pose at its time (C0), and C1 wherever the factor allows
    np.testing.assert_allclose(np.asarray(timed.position(poses.times[:n])), poses.positions[:n],
                               rtol=0, atol=4e-15)  # measured 4.4e-16
    left, right = (np.asarray(x) for x in timed.knot_velocities())
    rel = np.linalg.norm(left - right, axis=-1) / np.linalg.norm(right, axis=-1)
    assert rel[c1].max() <= 5e-11 and rel[~c1].min() > 0.1  # measured 4.5e-12 and 1.005


def test_tuned_real_trajectory_is_c1_everywhere():
    poses = load_example(stride=10)
    n = 41  # the shape test_tune tunes too: one compilation for both
    motion = jm.tune(poses.positions[:n], poses.quaternions[:n])
    assert bool(jnp.all(motion.admissible))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        timed = jm.retime(motion, poses.times[:n])
    assert bool(jnp.all(timed.c1))
    np.testing.assert_allclose(np.asarray(timed.position(poses.times[:n])), poses.positions[:n], atol=1e-12)
    left, right = (np.asarray(x) for x in timed.knot_velocities())
    assert (np.linalg.norm(left - right, axis=-1) / np.linalg.norm(right, axis=-1)).max() <= 1e-9


def test_whole_real_file_c1_exactly_where_the_factor_and_the_steps_allow():
    """All 2999 TUM poses (degenerate pairs and G1 factors up to 1e13 among them): every knot
    reported C1 is C1, and the others are exactly the knots whose factor is unusable, next
    to an unsolved pair, or out of the slopes' reach of the steps (_c1_rule)."""
    poses = load_example()
    n = 2999
    motion = jm.interpolate(poses.positions[:n], poses.quaternions[:n])
    timed = jm.retime(motion, poses.times[:n], warn=False)
    c1 = np.asarray(timed.c1)
    usable_and_solved, reachable = _c1_rule(motion, poses.times[:n])
    np.testing.assert_array_equal(c1, usable_and_solved & reachable)  # 1712 of 2997 knots
    assert (usable_and_solved & ~reachable).sum() >= 40  # the reachable term decides some: measured 44
    left, right = (np.asarray(x) for x in timed.knot_velocities())
    rel = np.linalg.norm(left - right, axis=-1) / np.linalg.norm(right, axis=-1)
    assert rel[c1].max() <= 4e-10  # measured 3.9e-11
    np.testing.assert_allclose(np.asarray(timed.position(poses.times[:n])), poses.positions[:n],
                               rtol=0, atol=6e-15)  # measured 6.7e-16


@pytest.mark.parametrize("batch", [(), (3,)])
def test_evaluation_memory_grows_linearly_in_knots_and_samples(batch):
    """TimedMotion evaluation searches and gathers the knot times per batch row: XLA's
    temporaries grow like n + T. (Broadcasting the knot times against the T parameters,
    as before, took n · T: 128 MB for 4001 poses and 4000 samples, 320 GB at 2·10^5.)"""
    from jaxmotion import _retime

    def temp(n, quantity, samples=None):
        s = lambda *shape: jax.ShapeDtypeStruct(batch + shape, jnp.float64)  # noqa: E731
        timed = jax.eval_shape(lambda p, q, t: _retime._retime(jm.interpolate(p, q, throw=False), t),
                               s(n, 3), s(n, 4), s(n))
        tau = jax.ShapeDtypeStruct((n - 1 if samples is None else samples,), jnp.float64)
        return _retime._evaluate.lower(timed, tau, quantity).compile().memory_analysis().temp_size_in_bytes

    rows = int(np.prod(batch))
    for quantity in ("pose", "velocity"):
        # the binary search, over two doublings: XLA 0.6.1's buffer assignment adds 80-144 KB
        # at one size (4001 knots alone, 2001 in a batch of 3), linear on either side of it
        small, large = temp(2001, quantity), temp(8001, quantity)
        assert large < 5 * small, (quantity, small, large)
        assert large < 100 * rows * (8001 + 8000), (quantity, large)
    for n in (33, 65):  # few knots (counted) and just past that (searched): 50 MB at n = 65 before
        assert temp(n, "pose", 100_000) < 100 * rows * (n + 100_000), n


def _richardson(f, tau, h):
    """Central differences of f at tau from steps h and h/2, extrapolated (Richardson)."""
    d1 = (np.asarray(f(tau + h)) - np.asarray(f(tau - h))) / (2 * h)
    d2 = (np.asarray(f(tau + h / 2)) - np.asarray(f(tau - h / 2))) / h
    return (4 * d2 - d1) / 3


def test_accelerations_and_body_rates_against_differences_and_second_derivatives():
    pos, quat, times = _smooth(seed=4, n=21)
    timed = jm.retime(jm.interpolate(pos, quat), times)
    h = np.diff(times)
    tau = np.concatenate([times[:-1] + frac * h for frac in (0.13, 0.5, 0.87)])  # inside every segment
    for name, base in (("acceleration", "velocity"), ("angular_acceleration", "angular_velocity")):
        got = np.asarray(getattr(timed, name)(tau))
        want = _richardson(getattr(timed, base), tau, 1e-4)
        assert got.shape == tau.shape + (3,)
        # measured relative 3.1e-11 and 3.2e-11 (the rounding at τ ~ 100 over the step)
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-10 * np.abs(got).max(), err_msg=name)
    # the acceleration is the second derivative of the position in time (forward over reverse mode)
    second = jax.vmap(jax.hessian(lambda x: timed.position(x)))(jnp.asarray(tau))
    np.testing.assert_allclose(np.asarray(timed.acceleration(tau)), np.asarray(second), rtol=0,
                               atol=1e-12 * np.abs(np.asarray(second)).max())  # measured 2e-14 relative
    # body rates: R^T ω = 2 vec(q̄ q') with q' by differences of the unit quaternion
    q = np.asarray(timed.quaternion(tau))
    body = 2 * qmul(q * np.array([1, -1, -1, -1]), _richardson(timed.quaternion, tau, 1e-4))[..., 1:]
    got = np.asarray(timed.body_angular_velocity(tau))
    np.testing.assert_allclose(got, body, rtol=0, atol=2e-10 * np.abs(got).max())  # measured 3.3e-11
    # what a gyroscope measures: unchanged by a rotation of the world frame
    turn = qexp(np.array([0.3, -0.2, 0.5]))
    turned = jm.retime(jm.interpolate(np.einsum("ij,nj->ni", np.asarray(jm.rotation_matrix(turn)), pos),
                                      qmul(np.broadcast_to(turn, quat.shape), quat)), times)
    np.testing.assert_allclose(np.asarray(turned.body_angular_velocity(tau)), got, rtol=0,
                               atol=1e-12 * np.abs(got).max())


def test_accelerations_at_a_knot_are_the_limits_from_the_right_and_at_the_end_from_the_left():
    pos, quat, times = _smooth(seed=4, n=21)
    timed = jm.retime(jm.interpolate(pos, quat), times)
    knots, e = times[1:-1], 1e-7
    for name in ("acceleration", "angular_acceleration"):
        f = getattr(timed, name)
        at, right, left = (np.asarray(f(x)) for x in (knots, knots + e, knots - e))
        scale = np.abs(at).max()
        assert np.abs(at - right).max() < 1e-4 * scale  # e times the jerk
        assert np.abs(at - left).max() > 1e-2 * scale  # C1, not C2: the left limit differs
        np.testing.assert_allclose(np.asarray(f(times[-1])), np.asarray(f(times[-1] - e)), rtol=0, atol=1e-4 * scale)
