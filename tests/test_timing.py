"""Right in time: the data's velocities (spline derivatives), the time maps, tune with times,
held-out accuracy against scipy on real data, convergence order on smooth motions, and
slow, quantised data."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion, check_grads
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline, Slerp

import jaxmotion as jm
from jaxmotion._examples import load_example
from jaxmotion._spline import spline_derivatives
from jaxmotion._status import PARAMETER_RANGE
from jaxmotion._timing import MAX_SLOPE, time_map


def _angle(q, r):
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    return 2 * np.arctan2(np.linalg.norm(q * np.sum(q * r, -1, keepdims=True) - r * np.sum(q * q, -1, keepdims=True)
                                         * np.sign(np.sum(q * r, -1, keepdims=True)), axis=-1),
                          np.abs(np.sum(q * r, axis=-1)))


@pytest.mark.parametrize("n", [3, 4, 5, 12])
def test_spline_derivatives_are_scipys_cubic_spline(n):
    rng = np.random.default_rng(n)
    times = np.cumsum(rng.uniform(0.01, 1.0, size=(2, 3, n)), axis=-1) + 1e3  # batch (2, 3), uneven steps
    values = rng.normal(size=(2, 3, n, 4))
    got = np.asarray(spline_derivatives(jnp.asarray(times), jnp.asarray(values)))
    want = np.stack([[CubicSpline(times[i, j], values[i, j])(times[i, j], 1) for j in range(3)] for i in range(2)])
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
    # and differentiable: the derivative is linear in the values, so its jvp is itself
    _, jvp = jax.jvp(lambda v: spline_derivatives(jnp.asarray(times), v), (jnp.asarray(values),),
                     (jnp.asarray(values),))
    np.testing.assert_allclose(np.asarray(jvp), got, rtol=1e-10, atol=1e-12)


def test_time_maps_are_monotone_with_the_given_end_slopes():
    u = np.linspace(0.0, 1.0, 2001)
    for a, b in ((1.0, 1.0), (1 / MAX_SLOPE, MAX_SLOPE), (MAX_SLOPE, 1 / MAX_SLOPE), (0.3, 2.5), (5.0, 4.0)):
        phi, dphi = (np.asarray(x) for x in time_map(jnp.asarray(u), jnp.asarray(a), jnp.asarray(b)))
        assert phi[0] == 0.0 and abs(phi[-1] - 1.0) < 1e-15
        assert np.all(np.diff(phi) > 0) and np.all(dphi > 0)
        np.testing.assert_allclose([dphi[0], dphi[-1]], [a, b], rtol=1e-12)
        d = 1e-6
        inner = jnp.asarray(u[1:-1])
        fd = (np.asarray(time_map(inner + d, a, b)[0]) - np.asarray(time_map(inner - d, a, b)[0])) / (2 * d)
        np.testing.assert_allclose(dphi[1:-1], fd, rtol=1e-7, atol=1e-8)
        # continued linearly, with its end slopes, outside [0, 1]
        out, dout = (np.asarray(x) for x in time_map(jnp.asarray([-0.5, 1.5]), jnp.asarray(a), jnp.asarray(b)))
        np.testing.assert_allclose(out, [-0.5 * a, 1.0 + 0.5 * b], rtol=1e-12)
        np.testing.assert_allclose(dout, [a, b], rtol=1e-12)


def _excerpt(stride: int, count: int):
    poses = load_example()
    t, c, q = poses.times[::stride][:count], poses.positions[::stride][:count], poses.quaternions[::stride][:count]
    return t - t[0], c, q


@pytest.fixture(scope="module")
def tuned_in_time():
    """A 101-pose excerpt at 20 Hz (every fifth TUM pose), tuned with its timestamps."""
    times, pos, quat = _excerpt(5, 101)
    return times, pos, quat, jm.tune(pos, quat, times=times)


def test_tuned_with_times_moves_at_the_splines_velocity_and_is_c1(tuned_in_time):
    times, pos, quat, motion = tuned_in_time
    assert bool(jnp.all(motion.admissible))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no C0 knot to warn about
        timed = jm.retime(motion, times)
    assert bool(jnp.all(timed.c1))
    np.testing.assert_allclose(np.asarray(timed.position(times)), pos, rtol=0, atol=4e-15)  # measured 4.4e-16
    left, right = (np.asarray(x) for x in timed.knot_velocities())
    scale = np.linalg.norm(right, axis=-1)
    assert (np.linalg.norm(left - right, axis=-1) / scale).max() <= 3e-12  # C1: measured 3.2e-13
    # the velocity in time at every knot is the C2 cubic spline's (scipy's, through the same poses)
    spline = CubicSpline(times, pos)
    velocity = np.asarray(timed.velocity(times[1:-1]))
    want = spline(times[1:-1], 1)
    np.testing.assert_allclose(velocity, want, rtol=0, atol=5e-13)  # measured 6.0e-14 (|V| <= 0.39 m/s)
    # and halfway through every segment in time the motion is where that spline is
    mid = 0.5 * (times[1:] + times[:-1])
    np.testing.assert_allclose(np.asarray(timed.position(mid)), spline(mid), rtol=0, atol=1e-14)  # measured 1.1e-15
    # the report rebuilds the same motion (through the construction, which rounds differently)
    report = motion.tuning
    rebuilt = jm.interpolate(pos, quat, tangents=report.tangents, quat_tangents=report.quat_tangents,
                             mid_tangents=report.mid_tangents, numerator_offsets=report.numerator_offsets)
    t = np.linspace(0, 100, 777)
    np.testing.assert_allclose(np.asarray(rebuilt.position(t)), np.asarray(motion.position(t)),
                               rtol=0, atol=1e-12)  # measured 1.1e-13
    np.testing.assert_allclose(np.asarray(rebuilt.quaternion(t)), np.asarray(motion.quaternion(t)),
                               rtol=0, atol=3e-12)  # measured 3.2e-13


def _peers(build, at):
    tb, cb, qb = build
    rot = Rotation.from_quat(qb[:, [1, 2, 3, 0]])
    j = np.clip(np.searchsorted(tb, at, side="right") - 1, 0, len(tb) - 2)
    u = ((at - tb[j]) / (tb[j + 1] - tb[j]))[:, None]
    return ((CubicSpline(tb, cb)(at), RotationSpline(tb, rot)(at).as_quat()[:, [3, 0, 1, 2]]),
            (cb[j] + u * (cb[j + 1] - cb[j]), Slerp(tb, rot)(at).as_quat()[:, [3, 0, 1, 2]]))


def test_held_out_poses_at_their_timestamps_against_scipy(tuned_in_time):
    """benchmarks/bench_accuracy.py's protocol on the excerpt: build on the even poses,
    predict the odd ones at their timestamps. Measured: positions 0.998x scipy's median
    (p95 1.03x, max 0.52x lerp's); rotations 1.10x scipy's median (p95 1.05x)."""
    times, pos, quat, _ = tuned_in_time
    build = (times[::2], pos[::2], quat[::2])
    at, want_p, want_q = times[1::2], pos[1::2], quat[1::2]
    timed = jm.retime(jm.tune(*build[1:], times=build[0]), build[0])
    p, q = (np.asarray(x) for x in timed.pose(at))
    (sp, sq), (lp, lq) = _peers(build, at)
    err = lambda a, b: np.linalg.norm(a - b, axis=-1)  # noqa: E731
    ours_p, scipy_p, lerp_p = err(p, want_p), err(sp, want_p), err(lp, want_p)
    ours_r, scipy_r = _angle(q, want_q), _angle(sq, want_q)
    assert np.median(ours_p) <= 1.02 * np.median(scipy_p)
    assert np.percentile(ours_p, 95) <= 1.1 * np.percentile(scipy_p, 95)
    assert ours_p.max() <= 2.0 * lerp_p.max()
    assert np.median(ours_r) <= 1.2 * np.median(scipy_r)
    assert np.percentile(ours_r, 95) <= 1.2 * np.percentile(scipy_r, 95)
    # before this design (tune without times, one Möbius chain): 4-20x scipy's positions


def test_convergence_order_in_time_on_smooth_motions():
    """retime(tune(C, Q, times=s), s) at the time midpoints, smooth noise-free motions:
    measured orders 3.97, 4.00 (positions) and 4.06, 2.80 (rotations) per halving of h,
    median over 5 curves; here one curve, h = 0.1, 0.05, 0.025."""
    curve = SmoothMotion(np.random.default_rng(0))
    errors = []
    for h in (0.1, 0.05, 0.025):
        n = int(round(2.0 / h)) + 1
        pos, quat, _, _ = curve.samples(h / 2, 2 * n - 1)
        times = 0.5 * h * np.arange(2 * n - 1)
        motion = jm.tune(pos[::2], quat[::2], times=times[::2])
        timed = jm.retime(motion, times[::2])
        p, q = (np.asarray(x) for x in timed.pose(times[1::2]))
        errors.append((np.median(np.linalg.norm(p - pos[1::2], axis=-1)), np.median(_angle(q, quat[1::2]))))
    e = np.asarray(errors)
    orders = np.log2(e[:-1] / e[1:])
    assert np.all(orders[:, 0] >= 3.5), orders  # positions: O(h^4), as scipy's cubic spline
    assert np.all(orders[:, 1] >= 2.6), orders  # rotations: O(h^3), the order of the quadratic quaternion path


def test_slow_quantised_data_give_no_stopping_pair():
    """A camera almost at rest, logged at 100 Hz with 4 decimals (steps of about 1e-4 m and
    1e-4 rad, one quantum, as at the start of many TUM recordings). Before PARAMETER_RANGE,
    tune called pairs with σ ~ 1e-11 admissible, where the motion stops and the G1 check
    fails: such pairs are in these data (σ down to 2e-13, a parameter at 2e-14 after
    tuning), and are PARAMETER_OUT_OF_RANGE. Pairs whose middle quaternion repeats one of
    its neighbours (the rotation stops there; here quaternions 201 = 200 and 251 = 252,
    positions moving) cannot be G1 at all and stay DEGENERATE_SUBSPACE; what is called
    admissible must be usable."""
    times = 0.01 * np.arange(401)
    pos = np.array([1.3, 0.6, 1.6]) + 0.01 * np.stack([times, 0.5 * np.sin(times), 0.2 * times**2], axis=-1)
    angle = 0.01 * times + 0.3
    axis = np.stack([np.cos(0.3 * times), np.sin(0.3 * times), np.ones_like(times)], axis=-1) / np.sqrt(2.0)
    quat = np.concatenate([np.cos(angle / 2)[:, None], np.sin(angle / 2)[:, None] * axis], axis=-1)
    pos, quat = np.round(pos, 4), np.round(quat, 4)
    quat[201], quat[251] = quat[200], quat[252]  # the middles of pairs 100 and 125
    lo, hi = PARAMETER_RANGE
    # measured per motion: admissible pairs 78 and 174 of 200, segments between two of them
    # 110 and 322 of 399, stopping pairs (all positive, some out of range) 8 and 13, G1 defect
    # 3.5e-12 and 1.7e-10
    for motion, least, least_between, least_stopping, defect in (
            (jm.interpolate(pos, quat, throw=False), 75, 105, 6, 3e-11),
            (jm.tune(pos, quat, times=times), 170, 315, 10, 1.5e-9)):
        status, adm = np.asarray(motion.status), np.asarray(motion.admissible)
        assert np.all(status[[100, 125]] == jm.PairStatus.DEGENERATE_SUBSPACE)
        x = np.stack([np.asarray(getattr(motion, k)) for k in ("rho1", "sigma0", "sigma2", "lam1")])
        in_range = np.all((x >= lo) & (x <= hi), axis=0)
        stopping = np.all(x > 0, axis=0) & ~in_range
        assert stopping.sum() >= least_stopping and np.all(status[stopping] == jm.PairStatus.PARAMETER_OUT_OF_RANGE)
        assert adm.sum() >= least and np.all(in_range[adm])
        seg = np.repeat(adm, 2)
        between = seg[1:] & seg[:-1]
        assert between.sum() >= least_between
        assert np.asarray(jm.g1_check(motion).defect)[between].max() <= defect
    timed = jm.retime(motion, times, warn=False)
    assert np.all(np.asarray(timed.c1)[between])


def test_the_position_step_in_time_is_differentiable():
    """The step tune takes after tuning the rotation (rates from the rotation, position
    tangents, midpoint offsets), differentiated through in positions and times, against
    central differences."""
    from jaxmotion._interpolate import assemble
    from jaxmotion._quaternion import align_quaternions
    from jaxmotion._timing import data_velocities, midpoint_offsets, rotation_timing, timed_tangents

    rng = np.random.default_rng(8)
    pos, quat, t_deriv, u_deriv = SmoothMotion(rng).samples(0.1, 9)
    times = np.cumsum(rng.uniform(0.05, 0.15, size=9))
    q, _, _ = align_quaternions(jnp.asarray(quat))
    u_even = jnp.asarray(u_deriv[::2])

    def loss(pos, times):
        data = data_velocities(times, pos, q)
        motion, t_mid = assemble(pos, q, jnp.asarray(t_deriv[::2]), u_even, jnp.asarray(t_deriv[1::2]))
        slopes, _ = rotation_timing(motion, times, data)
        t_even, t_mid = timed_tangents(motion, times, data[:, :3], slopes, jnp.asarray(t_deriv[::2]), t_mid)
        motion, _ = assemble(pos, q, t_even, u_even, t_mid)
        offsets = midpoint_offsets(motion, times, pos, data[:, :3], slopes)
        timed = jm.TimedMotion(motion=eqx_replace(motion, offsets), times=times, slopes=slopes,
                               c1=jnp.ones(7, bool))
        return jnp.sum(timed.position(jnp.asarray([0.33, 0.61])) ** 2) + jnp.sum(timed.velocity(jnp.asarray([0.4])))

    def eqx_replace(motion, offsets):
        import equinox as eqx
        return eqx.tree_at(lambda m: m.numerator_control, motion, motion.numerator_control.at[:, 2, :].add(offsets))

    # the whole gradient (all 27 coordinates, all 9 times) along two random directions, jvp and
    # vjp, against central differences with steps of 1e-4 extrapolated (Richardson), from the
    # points as rounded: measured relative 8.4e-12 and 1.6e-11 (the rounding of the loss, 14,
    # over the step)
    check_grads(loss, (pos, times), eps=1e-4, rtol=1e-10, atol=0)
