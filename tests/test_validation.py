import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion

import jaxmotion as jm


def _poses(n=7):
    p, q, _, _ = SmoothMotion(np.random.default_rng(0)).samples(0.2, n)
    return p, q


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(positions=np.zeros((7, 2))), r"positions: expected shape \(\.\.\., n, 3\)"),
        (dict(quaternions=np.zeros((7, 3))), r"quaternions: expected shape \(\.\.\., n, 4\)"),
        (dict(quaternions=np.ones((5, 4))), "quaternions: expected 7 poses"),
        (dict(tangents=np.zeros((3, 3))), r"tangents: expected shape \(\.\.\., 4, 3\)"),
        (dict(quat_tangents=np.zeros((4, 3))), r"quat_tangents: expected shape \(\.\.\., 4, 4\)"),
        (dict(mid_tangents=np.zeros((4, 3))), r"mid_tangents: expected shape \(\.\.\., 3, 3\)"),
    ],
)
def test_shape_errors_name_the_argument(kwargs, match):
    p, q = _poses()
    args = dict(positions=p, quaternions=q)
    args.update(kwargs)
    pos, quat = args.pop("positions"), args.pop("quaternions")
    with pytest.raises(ValueError, match=match):
        jm.interpolate(pos, quat, **args)


@pytest.mark.parametrize("n", [1, 2, 6])
def test_pose_count_must_be_odd_and_at_least_three(n):
    p, q = _poses(7)
    with pytest.raises(ValueError, match=f"odd number n = 2m\\+1 >= 3 of poses, got n = {n}"):
        jm.interpolate(p[:n], q[:n])


def test_nan_and_zero_quaternion_errors_give_the_index():
    p, q = _poses()
    p[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"positions: non-finite value nan at index \(4, 1\)"):
        jm.interpolate(p, q)
    p, q = _poses()
    q[3] = 0.0
    with pytest.raises(ValueError, match=r"quaternions: zero quaternion .* at index \(3,\)"):
        jm.interpolate(p, q)


def test_batch_axes_that_do_not_broadcast():
    p, q = _poses()
    with pytest.raises(ValueError, match="batch axes do not broadcast"):
        jm.interpolate(np.stack([p, p]), np.stack([q, q, q]))


def test_bad_rows_inside_jit_get_a_status_and_leave_other_motions_bit_identical():
    rows = [SmoothMotion(np.random.default_rng(s)).samples(0.2, 9)[:2] for s in range(4)]
    p = np.stack([r[0] for r in rows])
    q = np.stack([r[1] for r in rows])
    clean = jax.jit(jm.interpolate)(p, q)
    p_bad, q_bad = p.copy(), q.copy()
    p_bad[1, 4, 0] = np.nan
    q_bad[2, 7] = 0.0
    dirty = jax.jit(jm.interpolate)(p_bad, q_bad)
    status = np.asarray(dirty.status)
    assert np.all(status[1, 1:3] == jm.PairStatus.NONFINITE_INPUT)
    assert np.all(status[2, 3] == jm.PairStatus.NONFINITE_INPUT)
    for i in (0, 3):  # untouched motions: bit-identical
        for a, b in zip(jax.tree_util.tree_leaves(clean), jax.tree_util.tree_leaves(dirty)):
            np.testing.assert_array_equal(np.asarray(a)[i], np.asarray(b)[i])
    # NaN stays inside the flagged pairs of the bad motion
    finite = np.isfinite(np.asarray(dirty.quat_control[1])).all(axis=(-1, -2)).reshape(4, 2).all(-1)
    finite &= np.isfinite(np.asarray(dirty.numerator_control[1])).all(axis=(-1, -2)).reshape(4, 2).all(-1)
    np.testing.assert_array_equal(finite, status[1] != jm.PairStatus.NONFINITE_INPUT)


def test_throw_false_gives_status_eagerly():
    p, q = _poses()
    q[3] = np.nan
    motion = jm.interpolate(p, q, throw=False)
    assert np.asarray(motion.status)[1] == jm.PairStatus.NONFINITE_INPUT
    assert jm.describe_status(motion.status)[1] == "NONFINITE_INPUT"


def test_integer_inputs_are_promoted():
    p, q = _poses()
    motion = jm.interpolate(np.round(p * 10).astype(int), q)
    assert motion.quat_control.dtype == jnp.float64
