"""Gradients of scalar functions of the motion with respect to every input."""

import jax
import jax.numpy as jnp
import numpy as np
from helpers import SmoothMotion, check_grads, qexp

import jaxmotion as jm

T = jnp.linspace(0.05, 5.95, 13)


def _objective(p, q, **kw):
    motion = jm.interpolate(p, q, **kw)
    body = jnp.array([[0.2, -0.1, 0.4]])
    return (jnp.sum(motion.points(T, body) ** 2) + jnp.sum(motion.velocity(T) ** 2)
            + jnp.sum(motion.angular_velocity(T) ** 2))


def test_gradients_against_finite_differences_generic():
    p, q, dp, dq = SmoothMotion(np.random.default_rng(1)).samples(0.4, 7)
    args = tuple(map(jnp.asarray, (p, q, dp[::2], dq[::2], dp[1::2])))

    def f(p, q, t, u, tm):
        return _objective(p, q, tangents=t, quat_tangents=u, mid_tangents=tm)

    check_grads(f, args)
    # and with the default estimates, through the estimators and the κ rule
    check_grads(lambda p, q: _objective(p, q), args[:2])


def test_gradients_finite_at_degenerate_inputs():
    rng = np.random.default_rng(2)
    p, _, _, _ = SmoothMotion(rng).samples(0.2, 7)
    axis = np.array([0.0, 0.6, 0.8])
    fixed_axis = np.stack([qexp(0.5 * a * axis) for a in 0.3 * np.arange(7)])
    constant = np.broadcast_to(fixed_axis[0], (7, 4))
    in_s = SmoothMotion(np.random.default_rng(5)).samples(0.15, 7)[1]
    in_s[..., 3] = 0.0
    in_s /= np.linalg.norm(in_s, axis=-1, keepdims=True)
    for q, code in ((fixed_axis, jm.PairStatus.FIXED_AXIS), (constant, jm.PairStatus.CONSTANT_ORIENTATION),
                    (in_s, jm.PairStatus.POSES_IN_SUBSPACE)):
        assert np.all(np.asarray(jm.interpolate(p, q).status) == code)
        gp, gq = jax.grad(_objective, argnums=(0, 1))(jnp.asarray(p), jnp.asarray(q))
        assert np.isfinite(np.asarray(gp)).all() and np.isfinite(np.asarray(gq)).all(), code


def test_gradients_within_the_fixed_axis_family_match_finite_differences():
    # Perturbing the angles keeps the data on one axis: the closed form is differentiated.
    axis = np.array([0.0, 0.6, 0.8])
    p = jnp.asarray(SmoothMotion(np.random.default_rng(2)).samples(0.2, 7)[0])

    def f(alphas):
        half = 0.5 * alphas[:, None] * jnp.asarray(axis)[None, :]
        ang = jnp.linalg.norm(half, axis=-1, keepdims=True)
        q = jnp.concatenate([jnp.cos(ang), jnp.sin(ang) * jnp.asarray(axis)[None, :]], axis=-1)
        return _objective(p, q)

    check_grads(f, (jnp.asarray(0.1 + 0.3 * np.arange(7) + 0.01 * np.arange(7) ** 2),))
