import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import qexp, qmul
from scipy.spatial.transform import Rotation

import jaxmotion as jm
from jaxmotion import _quaternion as jq


@pytest.fixture
def rots():
    return Rotation.random(50, random_state=3)


def test_scalar_last_round_trip_against_scipy(rots):
    xyzw = rots.as_quat()  # scipy is scalar-last
    wxyz = np.asarray(jm.wxyz_from_xyzw(xyzw))
    np.testing.assert_array_equal(wxyz, rots.as_quat(scalar_first=True))
    np.testing.assert_array_equal(np.asarray(jm.xyzw_from_wxyz(wxyz)), xyzw)


def test_rotation_matrix_matches_scipy_for_any_norm(rots):
    wxyz = rots.as_quat(scalar_first=True) * np.linspace(0.1, 5.0, 50)[:, None]
    # measured 4.4e-16 (both)
    np.testing.assert_allclose(np.asarray(jm.rotation_matrix(wxyz)), rots.as_matrix(), rtol=0, atol=3e-15)
    # q and -q are the same rotation
    np.testing.assert_allclose(np.asarray(jm.rotation_matrix(-wxyz)), rots.as_matrix(), rtol=0, atol=3e-15)


def test_hamilton_product_composes_rotations(rots):
    a = rots[:25].as_quat(scalar_first=True)
    b = rots[25:].as_quat(scalar_first=True)
    ab = np.asarray(jq.multiply(a, b))
    # measured 3.3e-16 off; the product itself equals the reference formula's to the bit
    # (one rounding allowed), which also fixes its sign (-ab is the same rotation)
    np.testing.assert_allclose(np.asarray(jm.rotation_matrix(ab)), (rots[:25] * rots[25:]).as_matrix(), rtol=0,
                               atol=3e-15)
    np.testing.assert_allclose(ab, qmul(a, b), rtol=0, atol=2e-16)


def test_rotate_matches_matrix(rots):
    q = rots.as_quat(scalar_first=True)
    p = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(np.asarray(jq.rotate(q, p)), rots.apply(p), rtol=0, atol=5e-15)  # measured 8.9e-16


def test_log_unit_inverts_exp_and_has_the_exact_derivative_at_identity(rots):
    # 28 of the 50 quaternions have w < 0 (the sign-canonical branch); then rotations near
    # the identity (the series branch below |v| = 1e-6), as q and -q: one call for all (jitted,
    # as the derivative: compiled once, instead of every operation eagerly)
    direction = np.random.default_rng(1).normal(size=(6, 3))
    v = direction / np.linalg.norm(direction, axis=-1, keepdims=True)
    v *= np.array([1e-12, 1e-9, 3e-7, 9e-7, 1.1e-6, 1e-4])[:, None]
    got = np.asarray(jax.jit(jq.log_unit)(np.concatenate([rots.as_quat(scalar_first=True), qexp(v), -qexp(v)])))
    np.testing.assert_allclose(got[:50], rots.as_rotvec() / 2, rtol=0, atol=2e-15)  # measured 2.2e-16
    for small in (got[50:56], got[56:]):
        np.testing.assert_allclose(small[[0, 1, 4, 5]], v[[0, 1, 4, 5]], rtol=1e-15)  # measured 1.4e-16
        # measured 4.5e-14 and 4.0e-13: the series (1 + s^2/6) / w is off by s^2 / 2 (s = |v|)
        np.testing.assert_allclose(small[2:4], v[2:4], rtol=1e-12)
    # d log(q) / dq at the identity is [0 | I] exactly (log q = v atan2(|v|, w) / |v|), by
    # reverse mode (so the gradient of the components' sum is [0, 1, 1, 1], not just finite)
    jacobian = np.asarray(jax.jit(jax.jacrev(jq.log_unit))(jnp.array([1.0, 0.0, 0.0, 0.0])))
    np.testing.assert_array_equal(jacobian, np.eye(4)[1:])


@pytest.mark.parametrize("shape", [(), (3,), (5, 3), (2, 5)])
def test_quaternion_functions_reject_a_last_axis_other_than_four(shape):
    bad = np.ones(shape)
    good = np.array([1.0, 0.0, 0.0, 0.0])
    calls = [("p", lambda: jm.quaternion_multiply(bad, good)), ("q", lambda: jm.quaternion_multiply(good, bad))]
    calls += [("q", lambda f=f: f(bad)) for f in (jm.rotation_matrix, jm.wxyz_from_xyzw, jm.xyzw_from_wxyz)]
    for name, call in calls:
        with pytest.raises(ValueError, match=rf"^{name}: expected quaternions of shape \(\.\.\., 4\)"):
            call()
