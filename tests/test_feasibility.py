"""The phase-1 sweep of tune (jaxmotion._feasibility): what it changes on real data, and its
derivative, which tune's gradient goes through (the energies' normalisation at the start)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import check_grads

import jaxmotion as jm
from jaxmotion._examples import load_example
from jaxmotion._feasibility import sweep_quat_tangents
from jaxmotion._pair import solve_pairs
from jaxmotion._quaternion import align_quaternions
from jaxmotion._status import ADMISSIBLE_MAX


def _tum(stride: int, n: int):
    """Unit, sign-aligned TUM quaternions and their projected Bessel tangents at even poses."""
    quat, _, _ = align_quaternions(jnp.asarray(load_example(stride).quaternions[:n]))
    return quat, jm.ProjectedBessel()(quat)[::2]


@jax.jit
def _solve(quat, u0, u2):
    return solve_pairs(quat[0:-1:2], quat[1::2], quat[2::2], u0, u2)


def _statuses(quat, u):
    """The status of every pair with even-pose tangents u."""
    return np.asarray(_solve(quat, u[:-1], u[1:])[2])


_sweep = jax.jit(sweep_quat_tangents)


@pytest.mark.parametrize("stride", [10, 50])
def test_the_sweep_makes_real_data_admissible_changing_only_inadmissible_pairs(stride):
    quat, u = _tum(stride, 41)
    before = _statuses(quat, u)
    u_out, changed = _sweep(quat, u)
    u_out, changed = np.asarray(u_out), np.asarray(changed)
    after = _statuses(quat, jnp.asarray(u_out))
    assert (before > ADMISSIBLE_MAX).sum() >= 5  # the estimates leave many pairs inadmissible
    assert (after <= ADMISSIBLE_MAX).all()
    # Forward: pair k's end tangent is replaced exactly where pair k, with the start tangent
    # the sweep gave it, was inadmissible with the estimated end tangent.
    _, _, seen = _solve(quat, jnp.asarray(u_out[:-1]), u[1:])
    replaced = np.any(u_out[1:] != np.asarray(u[1:]), axis=-1)
    np.testing.assert_array_equal(replaced[1:], np.asarray(seen)[1:] > ADMISSIBLE_MAX)
    np.testing.assert_array_equal(changed[1:], replaced[1:])
    # The first pair: its start tangent is replaced only where the forward step could not
    # make it admissible; an admissible first pair keeps both.
    if before[0] <= ADMISSIBLE_MAX:
        assert np.array_equal(u_out[:2], np.asarray(u[:2])) and not changed[0]


def test_the_sweeps_derivative_matches_finite_differences_where_it_replaces():
    """On each side of its switches the sweep is a closed form in the quaternions and the
    tangents; its derivative matches central differences where it replaced tangents (TUM at
    stride 50, h_q ~ 0.08; at stride 10 the differences' own error, through a system of
    condition ~6 h^-3, is 1.2e-5 relative). Forward mode along random directions (reverse
    mode, JAX's transpose of the same linearisation, took 25-47 s to compile through the
    scan)."""
    stride = 50
    quat, u = _tum(stride, 41)  # the shape of the test above: its compiled programs serve
    assert (_statuses(quat, u) > ADMISSIBLE_MAX).any()
    weights = jnp.asarray(np.random.default_rng(stride).normal(size=u.shape))

    def f(q, v):
        return jnp.sum(sweep_quat_tangents(q, v)[0] * weights)

    u_out, changed = _sweep(quat, u)
    (replaced,) = np.nonzero(np.asarray(changed)[1:])
    assert replaced.size >= 2
    # a replaced end tangent moves with its pair's middle pose (it is not the estimate)
    nudged = quat.at[2 * replaced[0] + 3].add(1e-6)
    assert np.abs(np.asarray(_sweep(nudged, u)[0] - u_out)[replaced[0] + 2]).max() > 1e-9
    check_grads(f, (quat, u), eps=1e-6, rtol=1e-5, reverse=False)
