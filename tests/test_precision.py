"""Precision: float32 and float64 accuracy against the sampling step, and the float32 warning.

The documented law (jaxmotion._precision, README "Precision"): the median relative error of
the pair parameters is about 65 eps h_q^-2.4, h_q = |Q_{j+1} - Q_j|. These tests measure it.
"""

import re
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion, exact_default_inputs, exact_pair, qexp, qmul, stage_inputs

import jaxmotion as jm
from jaxmotion import _interpolate, _native
from jaxmotion._quaternion import align_quaternions

NAMES = ("rho1", "sigma0", "sigma2", "lam1")


def _data(h, motions=20, n=21, seed=0):
    rng = np.random.default_rng(seed)
    rows = [SmoothMotion(rng).samples(h, n, start=rng.uniform(0, 5))[:2] for _ in range(motions)]
    p = np.stack([r[0] for r in rows]).astype(np.float32)
    q = np.stack([r[1] for r in rows]).astype(np.float32)
    return p, q  # float32 data: both precisions see the same numbers


def _params(motion):
    return np.stack([np.asarray(getattr(motion, k), np.float64) for k in NAMES], -1)


def _step(q):
    qa = np.asarray(align_quaternions(jnp.asarray(q, jnp.float64))[0])
    return float(np.median(np.linalg.norm(np.diff(qa, axis=-2), axis=-1)))


@pytest.mark.parametrize("h", [0.2, 0.1, 0.05])
def test_float32_error_follows_the_documented_law(h):
    p, q = _data(h)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jm.PrecisionWarning)
        m32 = jm.interpolate(p, q)
    m64 = jm.interpolate(p.astype(np.float64), q.astype(np.float64))
    assert m32.quat_control.dtype == jnp.float32
    ok = np.asarray(m64.admissible)
    err = (np.abs(_params(m32) - _params(m64)) / np.abs(_params(m64))).max(-1)[ok]
    predicted = float(jm.precision_estimate(_step(q), np.float32))
    median = float(np.median(err))
    assert predicted / 5 <= median <= 5 * predicted, (median, predicted)
    if _step(q) >= 0.2:  # documented: no admissibility decision differs there
        np.testing.assert_array_equal(np.asarray(m32.admissible), ok)
    # what a user sees: the float32 motion within 1e-4 of the float64 one (relative to its extent)
    t = np.linspace(0.0, 20.0, 201)
    extent = np.ptp(p, axis=1).max()
    dist = np.abs(np.asarray(m32.position(t.astype(np.float32)), np.float64) - np.asarray(m64.position(t)))
    assert np.median(dist) <= 1e-4 * extent
    pos_err, rot_err = jm.interpolation_error(m32, p, q)
    assert float(pos_err.max()) <= 1e-5 * extent and float(rot_err.max()) <= 1e-5


def test_float64_error_follows_the_documented_law():
    """The law is the rotation step's error on its system as given: the reference solves
    the very numbers the step is given (the inputs stage's), so that no rounding of the
    inputs enters. Both implementations of the step: the compiled kernel and the stages."""
    for h in (0.1, 0.01):
        p, q = _data(h, motions=5)
        inputs = stage_inputs(p.astype(np.float64), q.astype(np.float64))
        qa, u_even = np.asarray(inputs[1]), np.asarray(inputs[3])
        fields = _interpolate._stage_pairs(inputs[1], inputs[3])
        paths = {"stages": np.stack([np.asarray(fields[12 + i]) for i in range(4)], -1)}
        if _native.available():
            paths["kernel"] = _params(_native.construct(*inputs))
        exact = np.array([[exact_pair(qa[i, k], qa[i, k + 1], qa[i, k + 2], u_even[i, k // 2], u_even[i, k // 2 + 1])
                           for k in range(0, qa.shape[1] - 2, 2)] for i in range(qa.shape[0])])
        predicted = float(jm.precision_estimate(_step(q), np.float64))
        for name, params in paths.items():
            median = float(np.median((np.abs(params - exact) / np.abs(exact)).max(-1)))
            assert median <= 5 * predicted and median >= predicted / 20, (name, h, median, predicted)


@pytest.mark.parametrize("h", [0.1, 0.01])
def test_float64_from_the_data_the_kernels_estimates_are_as_accurate_as_the_stages(h):
    """End to end, from the data: the parameters against the 50-digit solution of the
    50-digit default inputs. The estimates' rounding enters a system of condition ~h^-3, so
    this error exceeds the law (the step alone) on dense data, alike for the compiled
    kernel's own estimates and the inputs stage's (README, "Precision")."""
    p, q = _data(h, motions=5)
    p, q = p.astype(np.float64), q.astype(np.float64)
    exact = []
    for i in range(q.shape[0]):
        qe, ue = exact_default_inputs(q[i])
        exact.append([exact_pair(qe[k], qe[k + 1], qe[k + 2], ue[k], ue[k + 2]) for k in range(0, len(qe) - 2, 2)])
    exact = np.array(exact)
    errors = {}
    for native in ("1", "0"):
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("JAXMOTION_NATIVE", native)
            motion = jm.interpolate(p, q)
        errors[native] = float(np.median((np.abs(_params(motion) - exact) / np.abs(exact)).max(-1)))
    predicted = float(jm.precision_estimate(_step(q), np.float64))
    assert errors["1"] <= 2 * errors["0"] and errors["0"] <= 2 * errors["1"], errors
    assert predicted / 5 <= errors["0"] <= 20 * predicted, (errors, predicted)


def test_float32_warns_where_it_cannot_deliver_and_only_there():
    p, q = _data(0.02, motions=2)
    with pytest.warns(jm.PrecisionWarning, match=r"float32: 20 of 20 pairs .* Use float64"):
        jm.interpolate(p, q)
    p, q = _data(0.8, motions=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jm.interpolate(p, q)  # coarse data: no warning
        still = np.broadcast_to(q[:, :1], q.shape).copy()  # no rotation: the constant closed form
        jm.interpolate(p, still)
        jm.interpolate(p.astype(np.float64), jnp.asarray(_data(0.02, motions=2)[1], jnp.float64))  # float64: none


def test_float32_positions_far_from_the_origin_warn_and_an_origin_near_the_data_does_not():
    """Positions 1.3e5 from the origin with steps of 0.07-0.6 (median 0.32): float32 spaces
    numbers 0.0078 apart there; the warning counts the pairs, names the worst with its step,
    distance and eps·distance/step (the steps' relative rounding), and gives the remedy. The
    same data less an origin near them, float64, a traced call, and a pose held still (zero
    steps) at the same distance do not warn."""
    p, q, _, _ = SmoothMotion(np.random.default_rng(0)).samples(0.16, 21)  # quaternion steps ~0.3: no rotation warning
    offset = np.array([1e5, -7e4, 3e4])
    far = (p + offset).astype(np.float32)
    with pytest.warns(jm.PrecisionWarning, match=r"float32: (\d+) of 10 pairs move too little") as caught:
        jm.interpolate(far, q.astype(np.float32))
    (warning,) = [w for w in caught if "move too little" in str(w.message)]
    assert warning.filename == __file__
    text = str(warning.message)
    assert "Subtract an origin near the data first (positions - positions[..., :1, :]" in text
    pair = int(re.search(r"worst: pair \((\d+),\)", text).group(1))
    found = re.search(r"step (\S+) at distance (\S+): rounding changes its steps by (\S+),", text)
    step, dist, rel = (float(x) for x in found.groups())
    poses = far[2 * pair: 2 * pair + 3].astype(np.float64)
    np.testing.assert_allclose(step, np.linalg.norm(np.diff(poses, axis=0), axis=-1).mean(), rtol=0.05)
    np.testing.assert_allclose(dist, np.linalg.norm(poses, axis=-1).max(), rtol=0.05)
    np.testing.assert_allclose(rel, np.finfo(np.float32).eps * dist / step, rtol=0.1)
    # the steps float32 gives are off by about that much
    exact = np.linalg.norm(np.diff(p + offset, axis=0), axis=-1)
    rounded = np.linalg.norm(np.diff(far.astype(np.float64), axis=0), axis=-1)
    assert 0.05 * rel < np.abs(rounded / exact - 1).max() < 3 * rel
    still = np.broadcast_to(far[:1], far.shape).copy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jm.interpolate((p - p[0]).astype(np.float32), q.astype(np.float32))
        jm.interpolate(p + offset, q)  # float64
        jax.jit(jm.interpolate)(far, q.astype(np.float32))
        jm.interpolate(still, q.astype(np.float32))


def test_exactly_degenerate_float32_data_keep_their_closed_forms():
    p = SmoothMotion(np.random.default_rng(0)).samples(0.2, 9)[0].astype(np.float32)
    axis = np.array([0.0, 0.6, 0.8])
    fixed = np.stack([qmul(qexp(0.5 * a * axis), np.full(4, 0.5)) for a in 0.3 * np.arange(9)]).astype(np.float32)
    in_s = SmoothMotion(np.random.default_rng(5)).samples(0.15, 9)[1]
    in_s[:, 3] = 0.0
    in_s = (in_s / np.linalg.norm(in_s, axis=-1, keepdims=True)).astype(np.float32)
    for q, code in ((fixed, jm.PairStatus.FIXED_AXIS), (np.broadcast_to(fixed[:1], (9, 4)).copy(),
                    jm.PairStatus.CONSTANT_ORIENTATION), (in_s, jm.PairStatus.POSES_IN_SUBSPACE)):
        np.testing.assert_array_equal(np.asarray(jm.interpolate(p, q).status), code)
