import jax.numpy as jnp
import numpy as np
import pytest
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
    np.testing.assert_allclose(np.asarray(jm.rotation_matrix(wxyz)), rots.as_matrix(), atol=1e-14)
    # q and -q are the same rotation
    np.testing.assert_allclose(np.asarray(jm.rotation_matrix(-wxyz)), rots.as_matrix(), atol=1e-14)


def test_hamilton_product_composes_rotations(rots):
    a = rots[:25].as_quat(scalar_first=True)
    b = rots[25:].as_quat(scalar_first=True)
    ab = np.asarray(jq.multiply(a, b))
    np.testing.assert_allclose(np.asarray(jm.rotation_matrix(ab)), (rots[:25] * rots[25:]).as_matrix(), atol=1e-14)


def test_rotate_matches_matrix(rots):
    q = rots.as_quat(scalar_first=True)
    p = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(np.asarray(jq.rotate(q, p)), rots.apply(p), atol=1e-14)


def test_log_unit_inverts_exp_and_is_gradient_safe(rots):
    import jax

    rv = rots.as_rotvec()
    np.testing.assert_allclose(np.asarray(jq.log_unit(rots.as_quat(scalar_first=True))), rv / 2, atol=1e-13)
    g = jax.grad(lambda q: jnp.sum(jq.log_unit(q)))(jnp.array([1.0, 0.0, 0.0, 0.0]))
    assert np.all(np.isfinite(np.asarray(g)))
