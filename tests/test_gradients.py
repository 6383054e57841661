"""Gradients of scalar functions of the motion with respect to every input."""

import jax
import jax.numpy as jnp
import numpy as np
from helpers import SmoothMotion, check_grads, gradient_programs, qexp

import jaxmotion as jm

T = jnp.linspace(0.05, 5.95, 13)


def _objective(p, q, **kw):
    motion = jm.interpolate(p, q, **kw)
    body = jnp.array([[0.2, -0.1, 0.4]])
    return (jnp.sum(motion.points(T, body) ** 2) + jnp.sum(motion.velocity(T) ** 2)
            + jnp.sum(motion.angular_velocity(T) ** 2))


def _with_tangents(p, q, t, u, tm):
    return _objective(p, q, tangents=t, quat_tangents=u, mid_tangents=tm)


def test_gradients_against_finite_differences_generic():
    p, q, dp, dq = SmoothMotion(np.random.default_rng(1)).samples(0.4, 7)
    args = tuple(map(jnp.asarray, (p, q, dp[::2], dq[::2], dp[1::2])))
    check_grads(_with_tangents, args, rtol=5e-7)  # measured 5.9e-8
    # and with the default estimates, through the estimators and the κ rule
    check_grads(_objective, args[:2], rtol=1e-6)  # measured 1.4e-7


def test_gradients_at_degenerate_inputs_finite_and_match_finite_differences_in_the_positions():
    # Perturbing the positions keeps the quaternions in their degenerate family: there the
    # gradient in p is the derivative of the function; the one in q (of the family's closed
    # form, not of the function across families) is only required finite.
    rng = np.random.default_rng(2)
    p, _, _, _ = SmoothMotion(rng).samples(0.2, 7)
    axis = np.array([0.0, 0.6, 0.8])
    fixed_axis = np.stack([qexp(0.5 * a * axis) for a in 0.3 * np.arange(7)])
    constant = np.broadcast_to(fixed_axis[0], (7, 4))
    in_s = SmoothMotion(np.random.default_rng(5)).samples(0.15, 7)[1]
    in_s[..., 3] = 0.0
    in_s /= np.linalg.norm(in_s, axis=-1, keepdims=True)
    _, grad = gradient_programs(_objective, 2)  # one program for the three cases, and the test above
    # relative errors of the jvp and vjp in p measured 6.9e-9, 3.7e-9, 1.8e-9 on one CPU and
    # 8.3e-9 for the last on another: the differences' rounding, not the derivative, sets it
    for q, code, rtol in ((fixed_axis, jm.PairStatus.FIXED_AXIS, 5e-8),
                          (constant, jm.PairStatus.CONSTANT_ORIENTATION, 3e-8),
                          (in_s, jm.PairStatus.POSES_IN_SUBSPACE, 3e-8)):
        assert np.all(np.asarray(jm.interpolate(p, q).status) == code)
        gp, gq = grad(jnp.asarray(p), jnp.asarray(q))
        assert np.isfinite(np.asarray(gp)).all() and np.isfinite(np.asarray(gq)).all(), code
        check_grads(_objective, (jnp.asarray(p), jnp.asarray(q)), rtol=rtol, fixed=(1,))


def test_gradients_within_the_fixed_axis_family_match_finite_differences():
    # Perturbing the angles keeps the data on one axis: the closed form is differentiated.
    axis = np.array([0.0, 0.6, 0.8])
    p = jnp.asarray(SmoothMotion(np.random.default_rng(2)).samples(0.2, 7)[0])

    def f(alphas):
        half = 0.5 * alphas[:, None] * jnp.asarray(axis)[None, :]
        ang = jnp.linalg.norm(half, axis=-1, keepdims=True)
        q = jnp.concatenate([jnp.cos(ang), jnp.sin(ang) * jnp.asarray(axis)[None, :]], axis=-1)
        return _objective(p, q)

    check_grads(f, (jnp.asarray(0.1 + 0.3 * np.arange(7) + 0.01 * np.arange(7) ** 2),), rtol=5e-8)  # measured 9.6e-9


TUNE_RTOL = 1e-6  # measured 1.1e-7


def test_gradient_through_tune_matches_finite_differences():
    """tune as a function of the positions: optimistix's implicit adjoint at the solver's
    optimum, plus the dependence of the energies' normalisation (their value at the start)
    on the data. Solved tightly; the whole gradient along three random directions against
    central differences Richardson-extrapolated from steps h and h/2, h = 8e-3 (the solver's
    noise, ~4e-9 in the loss, is amplified as 1/h; the truncation error cancels): measured
    relative 1.1e-7. With the normalisation held fixed (stop_gradient on its norm) the error
    is 1.2e-5, 12x the tolerance. Closeness weighted like the energy, so that the optimum
    depends on their ratio."""
    import lineax as lx
    import optimistix as optx

    rng = np.random.default_rng(0)
    pos, quat, *_ = SmoothMotion(rng).samples(0.35, 9)
    weights = rng.normal(size=(17, 4))

    solver = optx.LevenbergMarquardt(rtol=1e-13, atol=1e-15, linear_solver=lx.Normal(lx.Cholesky()))  # default_solver

    def loss(p):
        motion = jm.tune(p, quat, passes=1, max_steps=200, solver=solver,
                         objectives=(jm.AccelerationEnergy(), jm.TangentCloseness(weight=1.0)), throw=False)
        t = jnp.linspace(0.1, 7.9, 17)
        return jnp.sum(motion.position(t) ** 2) + jnp.sum(motion.quaternion(t) * weights)

    # one compiled program for the gradient and the values the differences are taken of (the
    # reverse pass is part of it anyway; a second, forward-only program would cost a compile)
    value_and_grad = jax.jit(jax.value_and_grad(loss))
    grad = np.asarray(value_and_grad(jnp.asarray(pos))[1])
    assert np.abs(grad).max() > 1.0
    jvp_err, vjp_err = check_grads(lambda p: value_and_grad(p)[0], (pos,), eps=8e-3, rtol=TUNE_RTOL, atol=0, count=3,
                                   forward=False, compile=False, grads=(grad,))
    print("relative error of the tune gradient along 3 random directions", vjp_err)


def test_scaled_norm_has_a_finite_gradient_at_zero():
    """tune differentiates the energies' start values through scaled_norm; an energy of 0
    (a motion without acceleration) must give derivative 0, not NaN (sqrt at 0)."""
    from jaxmotion._small import scaled_norm

    x = jnp.asarray([3.0, -4.0, 12.0])
    np.testing.assert_allclose(np.asarray(jax.grad(scaled_norm)(x)), np.asarray(x) / 13.0, rtol=1e-15)
    np.testing.assert_array_equal(np.asarray(jax.grad(scaled_norm)(jnp.zeros(3))), np.zeros(3))
    np.testing.assert_allclose(float(scaled_norm(jnp.asarray([1e200, 1e200]))), np.sqrt(2) * 1e200, rtol=1e-15)
    assert np.isnan(float(scaled_norm(jnp.asarray([1.0, np.nan])))) and float(scaled_norm(jnp.zeros(2))) == 0.0
