"""The phase-1 sweep of tune (jaxmotion._feasibility): what it changes on real data, and its
derivative, which tune's gradient goes through (the energies' normalisation at the start)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import check_grads, qexp

import jaxmotion as jm
from jaxmotion._examples import load_example
from jaxmotion._feasibility import sweep_quat_tangents
from jaxmotion._pair import solve_pairs
from jaxmotion._quaternion import align_quaternions
from jaxmotion._status import ADMISSIBLE_MAX, PairStatus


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


def _first_pair(quat, u, u_out, changed):
    """The rule for the first pair (module docstring of _feasibility): its start tangent is
    replaced exactly where the forward step left the pair inadmissible (with the end
    tangent that step gave it); changed[0] where either tangent was replaced. Returns
    (start tangent replaced, end tangent replaced)."""
    forward = _statuses(quat, jnp.asarray(u_out).at[0].set(u[0]))[0]
    start, end = (bool(np.any(u_out[k] != np.asarray(u[k]))) for k in (0, 1))
    assert start == (forward > ADMISSIBLE_MAX), (start, forward)
    assert bool(changed[0]) == (start or end)
    return start, end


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
    # The first pair, admissible as estimated, keeps both tangents.
    assert before[0] <= ADMISSIBLE_MAX and _first_pair(quat, u, u_out, changed) == (False, False)
    # With its start tangent reversed it is not; the forward step repairs it (a generic pair
    # realises any parameters through its end tangent), so the start tangent stays.
    reversed_start = u.at[0].multiply(-1.0)
    assert _statuses(quat, reversed_start)[0] > ADMISSIBLE_MAX
    u_out, changed = map(np.asarray, _sweep(quat, reversed_start))
    assert (_statuses(quat, jnp.asarray(u_out)) <= ADMISSIBLE_MAX).all()
    assert _first_pair(quat, reversed_start, u_out, changed) == (False, True)


def test_the_sweep_replaces_the_first_start_tangent_where_the_forward_step_cannot_repair():
    """One fixed axis (yaw-like data): FIXED_AXIS ties σ0 to u0 alone, so with u0 reversed
    (σ0 ≈ -1) no end tangent repairs the first pair; the reversed pair's repair replaces u0,
    resetting σ0 to 1 and keeping the σ2 and λ1 that the pair had (shape of the tests above:
    their compiled programs serve)."""
    axis = np.array([0.0, 0.6, 0.8])
    angles = 0.05 * np.arange(41) + 0.1 * np.sin(0.2 * np.arange(41))  # increasing
    quat = jnp.asarray(np.stack([qexp(0.5 * a * axis) for a in angles]))
    estimated = jm.ProjectedBessel()(quat)[::2]
    assert (_statuses(quat, estimated) == PairStatus.FIXED_AXIS).all()
    u = estimated.at[0].multiply(-1.0)
    params, _, status = _solve(quat, u[:-1], u[1:])
    assert status[0] > ADMISSIBLE_MAX and float(params["sigma0"][0]) < 0
    u_out, changed = map(np.asarray, _sweep(quat, u))
    after, _, status = _solve(quat, jnp.asarray(u_out[:-1]), jnp.asarray(u_out[1:]))
    assert (np.asarray(status) == PairStatus.FIXED_AXIS).all()
    assert _first_pair(quat, u, u_out, changed) == (True, False)
    np.testing.assert_array_equal(u_out[1:], np.asarray(u[1:]))  # the others were admissible
    np.testing.assert_allclose(float(after["sigma0"][0]), 1.0, rtol=5e-13)  # measured 8.7e-14
    for name in ("sigma2", "lam1", "rho1"):  # measured equal to the bit
        assert float(after[name][0]) == float(params[name][0]), name


def test_the_sweeps_derivative_matches_finite_differences_where_it_replaces():
    """On each side of its switches the sweep is a closed form in the quaternions and the
    tangents; its derivative matches finite differences where it replaced tangents: TUM at
    stride 50, h_q ~ 0.08, where check_grads's Richardson-extrapolated differences (step
    1e-6) agree with the jvp to 1.7e-10 and 1.2e-10 relative (plain central differences:
    8e-7, 3.2e-6). At stride 10 the system's condition (~6 h^-3) takes their error to 1.6e-4,
    too coarse a check. Forward mode along random directions (reverse mode, JAX's transpose of
    the same linearisation, took 25-47 s to compile through the scan)."""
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
    check_grads(f, (quat, u), eps=1e-6, rtol=1e-9, reverse=False)  # measured 1.7e-10
