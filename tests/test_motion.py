import pickle

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CompileCounter, SmoothMotion

import jaxmotion as jm


def _motion(seed=0, n=9, h=0.2):
    p, q, _, _ = SmoothMotion(np.random.default_rng(seed)).samples(h, n)
    return jm.interpolate(p, q), p, q


def _fd(f, t, d=1e-6):
    return (np.asarray(f(t + d)) - np.asarray(f(t - d))) / (2 * d)


T = jnp.array([0.1, 0.77, 1.5, 2.9, 4.2, 5.5, 7.99])


def test_velocity_matches_finite_differences():
    motion, _, _ = _motion()
    np.testing.assert_allclose(np.asarray(motion.velocity(T)), _fd(motion.position, T), rtol=1e-7, atol=1e-9)


def test_angular_velocity_is_the_axial_vector_of_dR_RT():
    motion, _, _ = _motion()
    dr = _fd(motion.rotation, T)
    w_hat = dr @ np.swapaxes(np.asarray(motion.rotation(T)), -1, -2)
    w = np.stack([w_hat[:, 2, 1], w_hat[:, 0, 2], w_hat[:, 1, 0]], -1)
    np.testing.assert_allclose(np.asarray(motion.angular_velocity(T)), w, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(w_hat, -np.swapaxes(w_hat, -1, -2), atol=1e-8)  # skew


def test_quaternion_is_unit_and_consistent_with_rotation():
    motion, _, _ = _motion()
    q = np.asarray(motion.quaternion(T))
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, rtol=1e-15)
    np.testing.assert_allclose(np.asarray(jm.rotation_matrix(q)), np.asarray(motion.rotation(T)), atol=1e-14)


def test_point_bezier_is_the_exact_rational_form_of_point_trajectories():
    motion, _, _ = _motion()
    body = np.array([[0.0, 0.0, 0.0], [1.0, -2.0, 0.5], [0.3, 0.3, -0.7]])
    hom = np.asarray(motion.point_bezier(body))  # (P, 2m, 5, 4)
    assert hom.shape == (3, motion.num_segments, 5, 4)
    seg = np.floor(np.asarray(T)).astype(int)
    s = np.asarray(T) - seg
    from math import comb

    basis = np.stack([comb(4, k) * s**k * (1 - s) ** (4 - k) for k in range(5)], -1)  # (T, 5)
    ctrl = hom[:, seg]  # (P, T, 5, 4)
    val = np.einsum("tk,ptkc->ptc", basis, ctrl)
    rational = val[..., :3] / val[..., 3:]
    direct = np.asarray(motion.points(T, body))  # (T, P, 3)
    np.testing.assert_allclose(np.swapaxes(rational, 0, 1), direct, rtol=1e-12, atol=1e-13)
    # the weights are the coefficients of |q|^2, positive for these data
    assert np.all(hom[..., 3] > 0)


def test_weight_control_is_squared_norm_of_quaternion_piece():
    motion, _, _ = _motion()
    from jaxmotion import _bernstein as bz

    seg = jnp.floor(T).astype(jnp.int32)
    s = T - seg
    r = bz.evaluate(motion.weight_control()[seg][..., None], s)[..., 0]
    q = bz.evaluate(motion.quat_control[seg], s)
    np.testing.assert_allclose(np.asarray(r), np.asarray(jnp.sum(q * q, -1)), rtol=1e-14)


def test_evaluation_shapes_for_parameter_arrays_and_batches():
    rows = [_motion(seed=s, n=7) for s in range(6)]
    p = np.stack([r[1] for r in rows]).reshape(2, 3, 7, 3)
    q = np.stack([r[2] for r in rows]).reshape(2, 3, 7, 4)
    motion = jm.interpolate(p, q)
    t = jnp.zeros((4, 5))
    assert motion.position(t).shape == (2, 3, 4, 5, 3)
    assert motion.quaternion(t).shape == (2, 3, 4, 5, 4)
    assert motion.rotation(t).shape == (2, 3, 4, 5, 3, 3)
    assert motion.velocity(2.5).shape == (2, 3, 3)
    assert motion.angular_velocity(t).shape == (2, 3, 4, 5, 3)
    assert motion.points(t, jnp.zeros((7, 2, 3))).shape == (2, 3, 4, 5, 7, 2, 3)
    assert motion.point_bezier(jnp.zeros((7, 3))).shape == (2, 3, 7, 6, 5, 4)


@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-13), (np.float32, 2e-6)])
@pytest.mark.parametrize("pshape", [(1,), (2,), (5,), (2, 3), ()])
def test_points_are_the_moved_body_points(pshape, dtype, tol):
    """p(t) = v(t) + R(t) p̂ for each point, in NumPy from position and rotation, for one
    point (the matrix-vector route) and several (the one matrix product), batched motions
    and parameter arrays, in float64 and float32."""
    rows = [_motion(seed=s, n=7, h=0.5) for s in range(2)]  # steps float32 resolves
    p = np.stack([r[1] for r in rows]).astype(dtype)
    q = np.stack([r[2] for r in rows]).astype(dtype)
    motion = jm.interpolate(p, q)
    t = jnp.asarray(np.linspace(0.05, 5.95, 12).reshape(3, 4), dtype)
    body = np.random.default_rng(3).normal(size=pshape + (3,)).astype(dtype)
    got = np.asarray(motion.points(t, body))
    assert got.shape == (2, 3, 4) + pshape + (3,) and got.dtype == dtype
    v = np.asarray(motion.position(t), np.float64)  # (2, 3, 4, 3)
    rot = np.asarray(motion.rotation(t), np.float64)  # (2, 3, 4, 3, 3)
    flat = body.reshape(-1, 3).astype(np.float64)
    want = v[..., None, :] + np.einsum("...ij,pj->...pi", rot, flat)
    np.testing.assert_allclose(got.reshape(want.shape), want, rtol=0, atol=tol * (1 + np.abs(want).max()))


def test_motion_is_a_pytree_through_jit_and_grad():
    motion, _, _ = _motion()

    import equinox as eqx

    @eqx.filter_jit
    def energy(mo):
        return jnp.sum(mo.velocity(T) ** 2) + jnp.sum(mo.angular_velocity(T) ** 2)

    g = eqx.filter_grad(energy)(motion)  # float leaves get gradients; flags and codes do not
    assert np.isfinite(np.asarray(g.quat_control)).all() and np.abs(np.asarray(g.numerator_control)).sum() > 0


def test_eager_evaluation_takes_lists_and_compiles_once_per_shape():
    """Eager calls accept Python lists and scalars as arrays; new parameter values of a shape
    already seen trace and compile nothing (every call hits a compiled program), a new shape
    compiles."""
    motion, _, _ = _motion()
    np.testing.assert_array_equal(np.asarray(motion.position([0.5, 1.5])),
                                  np.asarray(motion.position(jnp.asarray([0.5, 1.5]))))
    np.testing.assert_array_equal(np.asarray(motion.points((0.5, 1.5), [[1.0, 0.0, 0.0]])),
                                  np.asarray(motion.points(jnp.asarray([0.5, 1.5]), jnp.asarray([[1.0, 0.0, 0.0]]))))
    np.testing.assert_array_equal(np.asarray(motion.velocity(2.5)), np.asarray(motion.velocity(jnp.asarray(2.5))))
    body = jnp.ones((2, 3))
    values = [jnp.full((3, 4), v) for v in (0.0, 0.25, 3.5, 7.0)]  # made before counting
    new_shape = jnp.full((5, 2), 0.5)
    for method, args in [(motion.position, ()), (motion.points, (body,)), (motion.pose, ()),
                         (motion.velocity, ()), (motion.angular_velocity, ())]:
        jax.block_until_ready(method(values[0], *args))
        with CompileCounter() as same:
            for t in values[1:]:
                jax.block_until_ready(method(t, *args))
        with CompileCounter() as other:
            jax.block_until_ready(method(new_shape, *args))
        assert (same.traces, same.compiles) == (0, 0), method.__name__
        assert other.compiles > 0, method.__name__  # the counter sees compiles


@pytest.mark.parametrize("shape", [(4,), (2, 2), ()])
def test_body_points_of_the_wrong_shape_are_an_error_naming_them(shape):
    motion, _, _ = _motion()
    for call in (motion.points, jax.jit(lambda t, b: motion.points(t, b))):
        with pytest.raises(ValueError, match=r"body_points: expected shape \(\.\.\., 3\)"):
            call(jnp.asarray([0.5]), jnp.zeros(shape))


def test_points_of_traced_body_points_on_an_eager_motion_are_vmapped_and_differentiated():
    """A motion and parameters held as values, body points traced (vmap over several
    bodies, the gradient in the body point): p(t) = v(t) + R(t) p̂, so the Jacobian in p̂ is
    R(t), and each vmapped body's trajectories are those of the call on it alone."""
    motion, _, _ = _motion()
    bodies = jnp.asarray(np.random.default_rng(3).normal(size=(4, 2, 3)))
    stacked = jax.vmap(lambda b: motion.points(T, b))(bodies)
    assert stacked.shape == (4, T.size, 2, 3)
    for k in range(4):
        np.testing.assert_allclose(np.asarray(stacked[k]), np.asarray(motion.points(T, bodies[k])), rtol=0, atol=1e-13)
    jacobian = jax.jacrev(lambda b: motion.points(T, b))(bodies[0, 0])  # (T, 3, 3)
    np.testing.assert_allclose(np.asarray(jacobian), np.asarray(motion.rotation(T)), rtol=0, atol=1e-13)


def test_from_fields_is_the_untuned_motion_of_its_arrays_in_field_order():
    """The kernel's nine outputs become a Motion by unflattening (_motion.from_fields):
    each array lands in the field of its position, as Motion(*arrays) puts it."""
    import dataclasses

    from jaxmotion._motion import from_fields

    arrays = tuple(jnp.full((1 + i,), float(i)) for i in range(9))
    motion = from_fields(arrays)
    names = [f.name for f in dataclasses.fields(jm.Motion)]
    assert type(motion) is jm.Motion and names[9:] == ["tuning"] and motion.tuning is None
    for name, array in zip(names, arrays):
        assert getattr(motion, name) is array, name
    assert jax.tree_util.tree_structure(motion) == jax.tree_util.tree_structure(jm.Motion(*arrays))


def test_methods_bind_as_pytrees_over_the_motion():
    """motion.position etc. are callable pytrees over the motion's arrays (pytree_method,
    a jax.tree_util.Partial, as equinox's BoundMethod was): passed into a jitted function
    they are arguments, so a second motion of the same shape reuses the compiled program.
    On the class they are the functions, with their docstrings."""
    motion, p, q = _motion()
    other = jm.interpolate(p + 1.0, q)
    call = jax.jit(lambda fn, t: fn(t))
    for name in ("position", "quaternion", "pose", "velocity", "angular_velocity", "rotation"):
        bound = getattr(motion, name)
        leaves = jax.tree_util.tree_leaves(bound)
        assert len(leaves) == 9 and all(a is b for a, b in zip(leaves, jax.tree_util.tree_leaves(motion))), name
        jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13),
                               call(bound, T), bound(T))
        size = call._cache_size()
        jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13),
                               call(getattr(other, name), T), getattr(other, name)(T))
        assert call._cache_size() == size, name
        assert getattr(jm.Motion, name).__doc__ and getattr(jm.Motion, name).__name__ == name
        assert bound.__doc__ == getattr(jm.Motion, name).__doc__ and f"Motion.{name}" in repr(bound)
    for bound in (eqx.filter_jit(motion.position), pickle.loads(pickle.dumps(motion.position))):
        np.testing.assert_allclose(np.asarray(bound(T)), np.asarray(motion.position(T)), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(jax.vmap(motion.position)(T), motion.position(T), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(
        other.position(T) - motion.position(T), np.ones((T.shape[0], 3)), rtol=0, atol=1e-12)
