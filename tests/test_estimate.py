"""Tangent estimators: order of accuracy, tangency to S^3, and what a missing pose spoils."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion

import jaxmotion as jm

QUATERNION_ESTIMATORS = [jm.ProjectedBessel(), jm.LogBessel()]


def _estimate_errors(estimator, which: str, h: float, motions) -> float:
    """Largest error of the estimated derivative per unit of s (the estimate is per knot,
    d/dj = h d/ds), over all samples of s in [0, 0.8], ends included."""
    n = int(round(0.8 / h)) + 1
    worst = 0.0
    for motion in motions:
        p, q, dp, dq = motion.samples(h, n)
        x, exact = (p, dp) if which == "position" else (q, dq)
        est = np.asarray(estimator(jnp.asarray(x)))
        worst = max(worst, float(np.max(np.abs(est - exact))) / h)
    return worst


@pytest.mark.parametrize(
    "estimator, which",
    [(jm.BesselPositions(), "position"), (jm.ProjectedBessel(), "quaternion"), (jm.LogBessel(), "quaternion")],
    ids=["BesselPositions", "ProjectedBessel", "LogBessel"],
)
def test_estimates_converge_at_second_order_ends_included(estimator, which):
    motions = [SmoothMotion(np.random.default_rng(seed)) for seed in range(3)]
    errors = [_estimate_errors(estimator, which, h, motions) for h in (0.04, 0.02, 0.01, 0.005)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 1.8), (errors, orders)
    assert errors[-1] < 1e-3


@pytest.mark.parametrize("estimator", QUATERNION_ESTIMATORS, ids=["ProjectedBessel", "LogBessel"])
def test_quaternion_estimates_are_tangent_to_the_sphere(estimator):
    _, q, _, _ = SmoothMotion(np.random.default_rng(4)).samples(0.1, 15)
    u = np.asarray(estimator(jnp.asarray(q)))
    np.testing.assert_allclose(np.sum(u * q, axis=-1), 0.0, atol=1e-14)


@pytest.mark.parametrize("estimator", QUATERNION_ESTIMATORS, ids=["ProjectedBessel", "LogBessel"])
@pytest.mark.parametrize("missing", [0, 4, 7, 12, 16])
def test_a_missing_quaternion_spoils_only_the_pairs_that_contain_it(estimator, missing):
    p, q, _, _ = SmoothMotion(np.random.default_rng(5)).samples(0.1, 17)  # 8 pairs
    clean = jm.interpolate(p, q, quaternion_estimator=estimator, throw=False)
    q = q.copy()
    q[missing] = np.nan
    motion = jm.interpolate(p, q, quaternion_estimator=estimator, throw=False)
    status = np.asarray(motion.status)
    containing = {k for k in range(8) if 2 * k <= missing <= 2 * k + 2}
    flagged = {k for k in range(8) if status[k] == jm.PairStatus.NONFINITE_INPUT}
    assert flagged == containing
    for k in set(range(8)) - containing:  # the others are solved from finite data
        assert np.isfinite(np.asarray(motion.quat_control[2 * k : 2 * k + 2])).all()
        assert np.isfinite(np.asarray(motion.numerator_control[2 * k : 2 * k + 2])).all()
    # pairs whose poses' estimates (windows of 5 poses) do not reach the missing one are the
    # clean data's, to the bit; the pairs beside it use one-sided estimates at their shared pose, which
    # may change their status (measured: a missing middle pose 7 leaves pairs 2 and 4
    # inadmissible with both projected estimators)
    far = [k for k in range(8) if min(abs(j - missing) for j in (2 * k, 2 * k + 1, 2 * k + 2)) > 2]
    assert far, missing
    for k in far:
        np.testing.assert_array_equal(status[k], np.asarray(clean.status)[k])
        for field in ("quat_control", "numerator_control"):
            np.testing.assert_array_equal(np.asarray(getattr(motion, field))[2 * k : 2 * k + 2],
                                          np.asarray(getattr(clean, field))[2 * k : 2 * k + 2])


def _first_finite_rows(ext: np.ndarray, rules) -> np.ndarray:
    """Row by row: the first of ``rules`` (functions of the window ext[j : j + 5]) whose
    value is all finite, else the last."""
    n = ext.shape[0] - 4
    out = []
    for j in range(n):
        window = ext[j : j + 5]
        values = [rule(window) for rule in rules]
        out.append(next((v for v in values[:-1] if np.isfinite(v).all()), values[-1]))
    return np.array(out)


def _padded(x: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
    pad = np.full_like(x[:1], np.nan)
    return np.concatenate([pad, before[None], x, after[None], pad, pad])


def _bessel_reference(x: np.ndarray) -> np.ndarray:
    """The documented rule of BesselPositions, one row at a time (NumPy)."""
    if len(x) >= 4:
        before, after = 4 * x[0] - 6 * x[1] + 4 * x[2] - x[3], 4 * x[-1] - 6 * x[-2] + 4 * x[-3] - x[-4]
    else:
        before, after = 3 * x[0] - 3 * x[1] + x[2], 3 * x[-1] - 3 * x[-2] + x[-3]
    ext = _padded(x, before, after)[:-1]  # x_j at ext[j + 2]
    return _first_finite_rows(ext, [
        lambda w: 0.5 * (w[3] - w[1]),
        lambda w: 0.5 * (-3 * w[2] + 4 * w[3] - w[4]),
        lambda w: 0.5 * (3 * w[2] - 4 * w[1] + w[0]),
    ])


def _log_bessel_reference(q: np.ndarray) -> np.ndarray:
    """The documented rule of LogBessel, one row at a time (NumPy quaternion algebra)."""

    def mul(a, b):
        w1, v1, w2, v2 = a[..., 0], a[..., 1:], b[..., 0], b[..., 1:]
        w = w1 * w2 - np.sum(v1 * v2, -1)
        return np.concatenate([w[..., None], w1[..., None] * v2 + w2[..., None] * v1 + np.cross(v1, v2)], -1)

    rel = mul(q[1:], q[:-1] * np.array([1, -1, -1, -1]))
    rel = np.where(rel[:, :1] < 0, -rel, rel)  # the shorter way
    s = np.linalg.norm(rel[:, 1:], axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        half = 2 * np.where(s > 0, rel[:, 1:] * np.arctan2(s, rel[:, :1]) / s, rel[:, 1:])
    if len(half) >= 3:
        before, after = 3 * half[0] - 3 * half[1] + half[2], 3 * half[-1] - 3 * half[-2] + half[-3]
    else:
        before, after = 2 * half[0] - half[1], 2 * half[-1] - half[-2]
    ext = _padded(half, before, after)  # ω_{j-1/2} at ext[j + 1]
    omega = _first_finite_rows(ext, [
        lambda w: 0.5 * (w[1] + w[2]),
        lambda w: 0.5 * (3 * w[2] - w[3]),
        lambda w: 0.5 * (3 * w[1] - w[0]),
    ])
    return 0.5 * mul(np.concatenate([np.zeros_like(omega[:, :1]), omega], -1), q)


@pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])
@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8, 9, 10, 13])
def test_estimators_match_their_rules_row_by_row_with_missing_samples(n, jit):
    """The estimators are computed from slices (ends apart from the interior, for speed):
    they must give the documented rule at every row, for every length and wherever samples
    are missing, including next to the ends."""
    rng = np.random.default_rng(n)
    # one compiled program per estimator for every pattern of missing samples (jax.jit of a
    # new wrapper each time traced and looked it up again: 5-11 s a length)
    positions, quaternions = ((jax.jit(e) if jit else e) for e in (jm.BesselPositions(), jm.LogBessel()))
    for missing in [None, *range(n), (1, n - 2)]:
        x = rng.normal(size=(n, 3))
        q = np.cumsum(rng.normal(size=(n, 4)), axis=0) + np.array([4.0, 0, 0, 0])
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        if missing is not None:
            x[np.atleast_1d(missing), rng.integers(0, 3)] = np.nan
            q[np.atleast_1d(missing)] = np.nan
        for estimator, data, reference in (
            (positions, x, _bessel_reference(x)),
            (quaternions, q, _log_bessel_reference(q)),
        ):
            got = np.asarray(estimator(jnp.asarray(data)))
            np.testing.assert_array_equal(np.isfinite(got), np.isfinite(reference), err_msg=f"{estimator}, {missing}")
            np.testing.assert_allclose(got, reference, rtol=1e-12, atol=1e-14, err_msg=f"{estimator}, {missing}")


@pytest.mark.parametrize("estimator", [jm.BesselPositions(), jm.ProjectedBessel(), jm.LogBessel()],
                         ids=lambda e: type(e).__name__)
def test_estimators_need_three_samples_of_the_right_width(estimator):
    """One or two samples (an empty array or a broadcasting error before), or the wrong last
    axis: a ValueError naming the argument."""
    d, name = (3, "positions") if isinstance(estimator, jm.PositionEstimator) else (4, "quaternions")
    unit = np.eye(d)[0]
    for shape in ((1, d), (2, d), (5,), (4, d + 1)):
        x = np.random.default_rng(0).normal(size=shape)
        with pytest.raises(ValueError, match=rf"^{name}: expected shape \(\.\.\., n, {d}\) with n >= 3 samples"):
            estimator(x)
    assert np.asarray(estimator(np.broadcast_to(unit, (3, d)) + 0.01 * np.arange(3)[:, None])).shape == (3, d)
