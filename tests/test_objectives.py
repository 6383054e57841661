"""Objective values against references written from their definitions (reference_objectives)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion, tuning_state
from reference_objectives import (
    adaptive_integral,
    angular_acceleration,
    reference_acceleration_energy,
    reference_angular_acceleration,
    reference_barrier,
    reference_g2_defect,
    segment_jets,
)

import jaxmotion as jm
from jaxmotion._examples import load_example
from jaxmotion._quaternion import align_quaternions

# --- data ------------------------------------------------------------------------------


_state = jax.jit(tuning_state)  # one program per shape


OBJECTIVES = {
    "energy": jm.AccelerationEnergy(), "energy 7": jm.AccelerationEnergy(nodes=7),
    "energy L": jm.AccelerationEnergy(length_scale=0.3), "energy L 7": jm.AccelerationEnergy(length_scale=0.3, nodes=7),
    "energy 24": jm.AccelerationEnergy(nodes=24),
    "angular": jm.AngularAcceleration(), "angular 7": jm.AngularAcceleration(nodes=7),
    "angular 24": jm.AngularAcceleration(nodes=24),
    "g2": jm.G2Defect(), "g2 L": jm.G2Defect(length_scale=0.3),
    "barrier": jm.AdmissibilityBarrier(),
    "closeness": jm.TangentCloseness(), "closeness 2": jm.TangentCloseness(weight=0.5, radial=1.0),
}


@jax.jit
def _values(state):
    """Every objective's value on the state: one program."""
    return {name: o.value(state) for name, o in OBJECTIVES.items()}


@pytest.fixture(scope="module", params=["smooth", "tum"])
def state(request):
    """13 poses of a smooth synthetic motion, and 13 poses of the real TUM data (every 10th sample) with
    their estimated tangents: rotations of every size, speeds from 0.4 to 3 per segment."""
    if request.param == "smooth":
        p, q, dp, dq = SmoothMotion(np.random.default_rng(6)).samples(0.3, 13)
        quat, _, _ = align_quaternions(jnp.asarray(q))
        t, u = jnp.asarray(dp), jnp.asarray(dq[::2])
        state = _state(jnp.asarray(p), quat, t, u, 1.05 * t, 0.95 * u)
        return state, {k: float(v) for k, v in _values(state).items()}
    poses = load_example(10)
    p, q = np.asarray(poses.positions[:13]), np.asarray(poses.quaternions[:13])
    t = jnp.asarray(jm.BesselPositions()(jnp.asarray(p)))
    quat, _, _ = align_quaternions(jnp.asarray(q))
    u = jnp.gradient(quat, axis=0)[::2]
    state = _state(jnp.asarray(p), quat, t, u, 0.9 * t, u + 0.01)
    return state, {k: float(v) for k, v in _values(state).items()}


# --- values ----------------------------------------------------------------------------
# Measured relative agreement with the references: 0 .. 2.4e-15 (rounding, summed in another
# order), so the checks ask for 2e-14; an objective 1% off fails them by twelve orders.
TIGHT = 2e-14


def test_acceleration_energy_is_the_quadrature_of_the_image_acceleration(state):
    state, values = state
    for name, length_scale, nodes in (("energy", 1.0, 4), ("energy 7", 1.0, 7), ("energy L", 0.3, 4),
                                      ("energy L 7", 0.3, 7)):
        ref = reference_acceleration_energy(state.motion, length_scale, nodes)
        assert values[name] == pytest.approx(ref, rel=TIGHT), name


def test_angular_acceleration_is_the_quadrature_of_the_rotation_acceleration(state):
    state, values = state
    for name, nodes in (("angular", 4), ("angular 7", 7)):
        assert values[name] == pytest.approx(reference_angular_acceleration(state.motion, nodes), rel=TIGHT), name


def test_energies_with_enough_nodes_are_the_integrals(state):
    # the documented values, Σ ∫ |X''|^2 and Σ ∫ |ω'|^2: with 24 nodes the rule is the integral
    # (measured 0 .. 1.4e-15 from scipy's adaptive quadrature at epsrel 1e-13)
    state, values = state

    def energy(qc, wc, s):
        return np.sum(segment_jets(qc, wc, s, 1.0)[0][2] ** 2, axis=1)

    def angular(qc, wc, s):
        _, r, ddr = segment_jets(qc, wc, s, 1.0)
        return np.sum(angular_acceleration(r, ddr) ** 2, axis=1)

    exact = adaptive_integral(state.motion, energy)
    assert values["energy 24"] == pytest.approx(exact, rel=TIGHT)
    # the default 4 nodes: the integrands are rational, not polynomial (measured 2e-3 on the
    # synthetic motion, 2e-8 on the slower real one)
    assert values["energy"] == pytest.approx(exact, rel=1e-2)
    assert values["angular 24"] == pytest.approx(adaptive_integral(state.motion, angular), rel=TIGHT)


def test_g2_defect_is_the_jump_of_the_image_curvature(state):
    state, values = state
    for name, length_scale in (("g2", 1.0), ("g2 L", 0.3)):
        ref = reference_g2_defect(state.motion, length_scale)
        assert ref > 0
        assert values[name] == pytest.approx(ref, rel=TIGHT), name


def test_barrier_and_closeness_are_their_closed_forms(state):
    state, values = state
    assert values["barrier"] == pytest.approx(reference_barrier(state.motion), rel=TIGHT)
    s_t, s_u = float(state.tangent_scale), float(state.quat_tangent_scale)
    dt = np.asarray(state.tangents - state.tangents_reference) / s_t
    du = np.asarray(state.quat_tangents - state.quat_tangents_reference) / s_u
    q = np.asarray(state.quaternions[::2])
    along = np.sum(du * q, axis=1)
    perp = du - along[:, None] * q
    for name, weight, radial in (("closeness", 1e-2, 1e-2), ("closeness 2", 0.5, 1.0)):
        ref = weight * (np.sum(dt**2) + np.sum(perp**2) + radial * np.sum(along**2))
        assert values[name] == pytest.approx(ref, rel=TIGHT), name


# --- supports: which tangents each residual depends on ------------------------------------


@pytest.mark.parametrize("name", ["energy", "angular", "g2", "barrier", "closeness"])
def test_each_residual_depends_only_on_the_tangents_its_support_declares(name):
    # tune builds the jacobian from coloured products that are right only if the supports
    # are: every non-zero of the dense jacobian (real data, 11 poses) lies inside
    objective = {"energy": jm.AccelerationEnergy(), "angular": jm.AngularAcceleration(), "g2": jm.G2Defect(),
                 "barrier": jm.AdmissibilityBarrier(), "closeness": jm.TangentCloseness()}[name]
    poses = load_example(10)

    @jax.jit  # one program (called eagerly, the jacobian was hundreds of small ones)
    def jacobians(pos, quat):
        quat, _, _ = align_quaternions(quat)
        t = jm.BesselPositions()(pos)
        u = jm.ProjectedBessel()(quat)[::2]
        return jax.jacfwd(lambda tt, uu: objective(tuning_state(pos, quat, tt, uu, t, u)), argnums=(0, 1))(t * 1.1, u)

    jt, ju = jacobians(jnp.asarray(poses.positions[:11]), jnp.asarray(poses.quaternions[:11]))
    first, last = objective.support(5)
    assert first.shape == last.shape == (jt.shape[0],)
    uses_t = np.abs(np.asarray(jt)).sum(-1) > 0  # (k, n)
    uses_u = np.zeros_like(uses_t)
    uses_u[:, ::2] = np.abs(np.asarray(ju)).sum(-1) > 0
    pose = np.arange(11)[None]
    outside = (uses_t | uses_u) & ((pose < first[:, None]) | (pose > last[:, None]))
    assert not outside.any(), np.argwhere(outside)[:5]
    assert (uses_t | uses_u).any(axis=1).mean() > 0.5  # the check is not vacuous


def test_an_objective_without_a_support_is_tuned_with_a_dense_jacobian():
    # the default support (None: any residual may depend on any tangent) gives the same
    # tuned motion as the declared one, by the dense route
    class Undeclared(jm.TangentCloseness):
        def support(self, m):
            return None

    p, q, _, _ = SmoothMotion(np.random.default_rng(8)).samples(0.3, 9)
    declared = jm.tune(p, q, objectives=(jm.AccelerationEnergy(), jm.TangentCloseness()), max_steps=30)
    undeclared = jm.tune(p, q, objectives=(jm.AccelerationEnergy(), Undeclared()), max_steps=30)
    np.testing.assert_allclose(undeclared.quat_control, declared.quat_control, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(undeclared.numerator_control, declared.numerator_control, rtol=1e-9, atol=1e-12)


def test_a_support_of_the_wrong_shape_is_an_error():
    class Wrong(jm.TangentCloseness):
        def support(self, m):
            return np.zeros(3, int), np.zeros(3, int)

    p, q, _, _ = SmoothMotion(np.random.default_rng(8)).samples(0.3, 9)
    with pytest.raises(ValueError, match=r"Wrong.support\(4\) must give two arrays of shape \(52,\)"):
        jm.tune(p, q, objectives=(Wrong(),))
