"""tune: admissibility on real data, exactness, objective decrease, batching, gradients."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from helpers import SmoothMotion, check_grads, tuning_state
from reference_objectives import reference_acceleration_energy, reference_barrier

import jaxmotion as jm
from jaxmotion import _tune
from jaxmotion._examples import load_example
from jaxmotion._quaternion import align_quaternions

N = 41  # poses per excerpt: one compiled shape for every stride
STRIDES = (1, 10, 50)


def _excerpt(stride: int):
    poses = load_example(stride)
    return np.asarray(poses.positions[:N]), np.asarray(poses.quaternions[:N])


@pytest.fixture(scope="module")
def tum():
    data = [_excerpt(s) for s in STRIDES]
    p = np.stack([d[0] for d in data])
    q = np.stack([d[1] for d in data])
    return p, q, jm.tune(p, q)


@pytest.fixture(scope="module")
def tum_single():
    p, q = _excerpt(10)
    return p, q, jm.tune(p, q)


def test_real_data_becomes_admissible_and_stays_exact(tum):
    p, q, mo = tum
    before = np.asarray(jm.interpolate(p, q).admissible)
    after = np.asarray(mo.admissible)
    assert before.mean() < 0.8  # the raw estimates fail on this real data ...
    assert after.mean(axis=-1).min() >= 0.99, after.mean(axis=-1)  # ... tuning fixes it, at every stride
    pos_err, rot_err = jm.interpolation_error(mo, p, q)
    assert float(jnp.max(pos_err)) <= 1e-9 and float(jnp.max(rot_err)) <= 1e-9
    defect = np.asarray(jm.g1_check(mo).defect)
    assert defect.max() <= 1e-8, defect.max()


def test_tuning_keeps_admissible_pairs_and_reduces_its_objective(tum):
    p, q, mo = tum
    before = np.asarray(jm.interpolate(p, q).admissible)
    after = np.asarray(mo.admissible)
    assert not np.any(before & ~after)
    rep = mo.tuning
    np.testing.assert_allclose(np.asarray(rep.admissible_estimates), before.mean(axis=-1))
    assert np.all(np.asarray(rep.objective_final) < np.asarray(rep.objective_initial))
    assert np.all(np.asarray(rep.step_fraction) > 0)


def test_reported_tangents_rebuild_the_tuned_motion_in_the_signs_passed_in(tum):
    p, q, mo = tum
    rep = mo.tuning
    again = jm.interpolate(p, q, tangents=rep.tangents, quat_tangents=rep.quat_tangents,
                           mid_tangents=rep.mid_tangents)
    for field in ("quat_control", "numerator_control", "sigma0", "lam1", "rho1"):
        np.testing.assert_allclose(getattr(again, field), getattr(mo, field), rtol=1e-9, atol=1e-12)
    # The report speaks of the quaternions as passed in: flip some (the first, even and odd
    # ones), and the same rotations get the same motion, with the flipped poses' reported
    # tangents flipped too, which rebuild it from the flipped data.
    flip = np.ones(N)
    flip[[0, 3, 10, 11, 24]] = -1
    flipped = jm.tune(p, q * flip[None, :, None])
    frep = flipped.tuning
    np.testing.assert_allclose(flipped.quat_control, -mo.quat_control, rtol=1e-9, atol=1e-12)  # pose 0 flipped
    np.testing.assert_allclose(flipped.numerator_control, mo.numerator_control, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(frep.quat_tangents, rep.quat_tangents * flip[None, ::2, None], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(frep.tangents, rep.tangents, rtol=1e-9, atol=1e-12)
    rebuilt = jm.interpolate(p, q * flip[None, :, None], tangents=frep.tangents, quat_tangents=frep.quat_tangents,
                             mid_tangents=frep.mid_tangents)
    np.testing.assert_allclose(rebuilt.quat_control, flipped.quat_control, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rebuilt.numerator_control, flipped.numerator_control, rtol=1e-9, atol=1e-12)


def test_batched_tuning_equals_tuning_each_motion_alone(tum, tum_single):
    _, _, batched = tum
    _, _, single = tum_single
    i = STRIDES.index(10)
    np.testing.assert_allclose(batched.quat_control[i], single.quat_control, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(batched.numerator_control[i], single.numerator_control, rtol=1e-10, atol=1e-12)
    assert int(batched.tuning.steps[i]) == int(single.tuning.steps)



def test_chunked_and_traced_plumbing_equal_the_default_with_one_cheap_objective(tum):
    # chunk > 1 (the default off CPU): windows solved vmapped, chunks of 4 with the last one
    # padded with copies (6 and 9 windows in the two passes); under jit: all one program,
    # the windows in a loop. The plumbing does not depend on the objective: closeness alone
    # keeps the three extra compiles short.
    p, q, _ = tum
    cheap = dict(objectives=(jm.TangentCloseness(),), max_steps=3)
    mo = jm.tune(p, q, **cheap)
    assert np.all(np.asarray(mo.tuning.steps) > 0)
    for other in (jm.tune(p, q, chunk=4, **cheap), jax.jit(lambda p, q: jm.tune(p, q, throw=False, **cheap))(p, q)):
        np.testing.assert_allclose(other.quat_control, mo.quat_control, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(other.numerator_control, mo.numerator_control, rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(other.tuning.steps, mo.tuning.steps)


def test_the_solver_is_compiled_once_for_every_motion_shape(tum, monkeypatch):
    # the solver's stage, most of the compile, depends on the window size and the options
    # only: a motion of another length compiles its own set-up and final check, not it.
    # (21 poses: a shape this module first tunes here, in file order; the ragged test
    # below reuses it.)
    traced = []
    solve_window = _tune._solve_window
    monkeypatch.setattr(_tune, "_solve_window", lambda *a, **k: traced.append(a[0].shape) or solve_window(*a, **k))
    p21, q21 = _excerpt(50)
    mo = jm.tune(p21[:21], q21[:21])
    assert traced == []
    np.testing.assert_allclose(jm.interpolation_error(mo, p21[:21], q21[:21])[0], 0.0, atol=1e-9)


def test_fixed_derivative_data_is_kept(tum_single):
    p, q, _ = tum_single
    t_fixed = np.asarray(jm.BesselPositions()(jnp.asarray(p)))[::2] * 1.1
    mo = jm.tune(p, q, tangents=t_fixed, passes=1)  # default max_steps: the fixtures' compiled solver
    np.testing.assert_array_equal(np.asarray(mo.tuning.tangents), t_fixed)


def test_smooth_data_gets_smoother():
    # noise-free data where the estimates are already admissible: the smoothness energy drops,
    # measured by the reference written from its definition (tests/reference_objectives.py)
    # (9 poses: windows of 4 pairs, whose solver the yaw fixture below compiles too)
    rng = np.random.default_rng(3)
    p, q, _, _ = SmoothMotion(rng).samples(0.2, 9)
    estimates = jm.interpolate(p, q)
    assert np.all(np.asarray(estimates.admissible))
    mo = jm.tune(p, q, objectives=(jm.AccelerationEnergy(), jm.AdmissibilityBarrier(), jm.TangentCloseness()))
    assert np.all(np.asarray(mo.admissible))
    energy = [reference_acceleration_energy(m, 1.0, 4) for m in (estimates, mo)]
    assert energy[1] < 0.9 * energy[0], energy  # measured 0.85
    # the report's objective, unnormalised: energy + barrier + closeness, the last >= 0 and
    # small here (the start's mid tangents differ from the estimates by the construction's
    # choice: 5e-4 of the total at the start, 2.5e-3 at the end)
    rep = mo.tuning
    for value, motion, e, closeness in ((rep.objective_initial, estimates, energy[0], 1e-3),
                                        (rep.objective_final, mo, energy[1], 5e-3)):
        known = e + reference_barrier(motion)
        assert known <= float(value) <= (1 + closeness) * known, (float(value), known)
    assert float(rep.objective_final) < 0.9 * float(rep.objective_initial)


def test_minimisers_plug_in():
    # (9 poses: the set-up and final check that the test above compiles)
    rng = np.random.default_rng(4)
    p, q, _, _ = SmoothMotion(rng).samples(0.3, 9)
    estimates = jm.interpolate(p, q)
    mo = jm.tune(p, q, solver=optx.BFGS(rtol=1e-6, atol=1e-8), max_steps=20)
    assert np.all(np.asarray(mo.admissible))
    # BFGS moved, and downhill: objective 0.973x and energy 0.973x the start's in 20 steps
    # (Levenberg-Marquardt reaches 0.87x in 20)
    assert int(mo.tuning.steps) == 20 and float(mo.tuning.step_fraction) == 1.0
    assert float(mo.tuning.objective_final) < 0.99 * float(mo.tuning.objective_initial)
    energy = [reference_acceleration_energy(m, 1.0, 4) for m in (estimates, mo)]
    assert energy[1] < 0.99 * energy[0], energy


def _yaw_motions(count: int, n: int = 9, seed: int = 0):
    """Rotations about one fixed axis (a ground robot's yaw): quaternions in a 2-plane of
    R^4, where the pair's closed form (FIXED_AXIS) fixes σ0 by u0 alone."""
    rng = np.random.default_rng(seed)
    p, theta = [], []
    for _ in range(count):
        p.append(SmoothMotion(rng).samples(0.3, n)[0])
        theta.append(np.cumsum(rng.uniform(0.05, 1.0, size=n)) * rng.choice([-1, 1]))
    theta = np.stack(theta)
    zero = np.zeros_like(theta)
    return np.stack(p), np.stack([np.cos(theta / 2), zero, zero, np.sin(theta / 2)], -1)


@pytest.fixture(scope="module")
def yaw_and_extreme_scales():
    """16 yaw-only motions and one smooth motion at positions scaled by 1e200 and 1e-200,
    tuned in one batch (one compilation)."""
    p, q = _yaw_motions(16)
    ps, qs, _, _ = SmoothMotion(np.random.default_rng(8)).samples(0.2, 9)
    p = np.concatenate([p, 1e200 * ps[None], 1e-200 * ps[None]])
    q = np.concatenate([q, qs[None], qs[None]])
    return p, q, jm.interpolate(p, q), jm.tune(p, q)


def test_one_axis_rotations_keep_their_admissible_pairs(yaw_and_extreme_scales):
    p, q, est, mo = yaw_and_extreme_scales
    before, after = np.asarray(est.admissible)[:16], np.asarray(mo.admissible)[:16]
    status = np.asarray(est.status)[:16]
    # the data reach the case: a first pair made inadmissible by its start tangent
    # (σ0 < 0, which no end tangent changes) followed by admissible FIXED_AXIS pairs
    assert np.any((status[:, 0] == jm.PairStatus.SIGMA_NONPOSITIVE) & before[:, 1:].all(-1))
    assert (status[before] == jm.PairStatus.FIXED_AXIS).all()
    assert not np.any(before & ~after), np.argwhere(before & ~after)
    # and every pair is repaired: last pairs by their end tangent, first pairs by their start tangent
    assert after.all(), np.asarray(mo.status)[:16]


def test_extreme_position_scales_tune_like_any_other(yaw_and_extreme_scales):
    # objectives are normalised by their start values with the square root taken first,
    # and typical sizes scaled before squaring: nothing overflows at 1e200 or underflows at 1e-200
    p, q, _, mo = yaw_and_extreme_scales
    for i in (16, 17):
        assert np.asarray(mo.admissible[i]).all(), np.asarray(mo.status[i])
        assert np.isfinite(np.asarray(mo.numerator_control[i])).all()
        pos_err, rot_err = jm.interpolation_error(jax.tree_util.tree_map(lambda x: x[i], mo), p[i], q[i])
        assert float(jnp.max(pos_err)) <= 1e-12 * np.abs(p[i]).max() and float(jnp.max(rot_err)) <= 1e-12
    assert np.isfinite(np.asarray(mo.tuning.tangents[16:])).all()
    assert (np.asarray(mo.tuning.step_fraction[16:]) > 0).all()


def test_bad_options_are_rejected():
    p, q, _, _ = SmoothMotion(np.random.default_rng(5)).samples(0.3, 7)
    with pytest.raises(TypeError, match="objectives"):
        jm.tune(p, q, objectives=("smooth",))
    with pytest.raises(TypeError, match="solver"):
        jm.tune(p, q, solver="lm")
    with pytest.raises(ValueError, match="window"):
        jm.tune(p, q, window=0)
    for name, value in (("window", "a"), ("passes", 1.5), ("max_steps", None), ("chunk", True), ("passes", -1),
                        ("window", jnp.int32(0))):
        with pytest.raises(ValueError, match=rf"^{name}: expected an integer >= [01], got {re.escape(repr(value))}$"):
            jm.tune(p, q, **{name: value})


# --- gradients of the tuning objectives, through the construction ------------------------

def _window(seed=6, n=9, h=0.3):
    p, q, dp, dq = SmoothMotion(np.random.default_rng(seed)).samples(h, n)
    quat, _, _ = align_quaternions(jnp.asarray(q))
    return jnp.asarray(p), quat, jnp.asarray(dp), jnp.asarray(dq[::2])


def _total(objectives, pos, quat, t, u, t_ref, u_ref):
    state = tuning_state(pos, quat, t, u, t_ref, u_ref)
    return sum(o.value(state) for o in objectives), state.motion


OBJECTIVES = (jm.AccelerationEnergy(length_scale=0.5), jm.AngularAcceleration(), jm.G2Defect(),
              jm.AdmissibilityBarrier(), jm.TangentCloseness())


@pytest.mark.parametrize("objective", OBJECTIVES, ids=lambda o: type(o).__name__)
def test_objective_gradients_match_finite_differences(objective):
    pos, quat, t, u = _window()
    t_ref, u_ref = t * 1.05, u * 0.95

    def f(t, u):
        return _total((objective,), pos, quat, t, u, t_ref, u_ref)[0]

    check_grads(f, (t, u), rtol=1e-4)


def test_barrier_is_finite_with_finite_gradient_across_the_boundary():
    pos, quat, t, u = _window()
    barrier = (jm.AdmissibilityBarrier(),)
    # u2 -> u2 + μ Q2 shifts c = -λ1 of pair 1 linearly (docs/theory.md, §3): λ1 crosses zero at some μ > 0
    direction = jnp.zeros_like(u).at[1].set(quat[2])

    def along(e):
        return _total(barrier, pos, quat, t, u + e * direction, t, u)

    es = np.linspace(0.0, 8.0, 81)
    admissible = jax.jit(jax.vmap(lambda e: jnp.all(along(e)[1].admissible)))  # one program, not 81 eager calls
    adm = np.asarray(admissible(jnp.asarray(es)))
    assert adm[0] and not adm[-1]
    cross = es[np.argmin(adm)]
    value_and_grad = jax.jit(jax.value_and_grad(lambda x: along(x)[0]))
    for e in (cross - 0.25, cross, cross + 0.25, es[-1]):
        val, grad = value_and_grad(e)
        assert np.isfinite(float(val)) and np.isfinite(float(grad)), e
    # near the boundary, inside, the gradient still matches finite differences
    check_grads(lambda x: along(x)[0], (jnp.asarray(cross - 0.5),), rtol=1e-4)


def test_ragged_batch_equals_each_motion_alone():
    # three motions of 41 poses (the tum fixture's batch shape: its compiled stages), the
    # second of them 21 poses padded with NaN
    p41, q41 = _excerpt(10)
    p21, q21 = _excerpt(50)
    p21, q21 = p21[:21], q21[:21]
    pad_p = np.concatenate([p21, np.full((20, 3), np.nan)])
    pad_q = np.concatenate([q21, np.full((20, 4), np.nan)])
    p1, q1 = _excerpt(1)
    batch = jm.tune(np.stack([p41, pad_p, p1]), np.stack([q41, pad_q, q1]), lengths=np.array([41, 21, 41]))
    alone = jm.tune(p21, q21)
    np.testing.assert_allclose(batch.quat_control[1, :20], alone.quat_control, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(batch.numerator_control[1, :20], alone.numerator_control, rtol=1e-9, atol=1e-12)
    status = np.asarray(batch.status[1])
    assert np.all(status[10:] == jm.PairStatus.PADDING) and not np.any(np.asarray(batch.admissible[1, 10:]))
    np.testing.assert_array_equal(status[:10], np.asarray(alone.status))
    assert np.isfinite(np.asarray(batch.quat_control)).all()
    full = jm.tune(p41, q41)
    np.testing.assert_allclose(batch.quat_control[0], full.quat_control, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match=r"lengths\[1\] = 20"):
        jm.tune(np.stack([p41, pad_p, p1]), np.stack([q41, pad_q, q1]), lengths=np.array([41, 20, 41]))
