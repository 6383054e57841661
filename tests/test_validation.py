import functools
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion

import jaxmotion as jm
from jaxmotion import _validate
from jaxmotion._native import switched_off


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


def test_non_finite_numerator_offsets_are_an_error_or_a_status():
    p, q = _poses()
    offsets = np.zeros((p.shape[0] - 1, 3))
    offsets[3, 2] = np.nan  # segment 3: pair 1
    with pytest.raises(ValueError, match=r"numerator_offsets: non-finite value nan at index \(3, 2\)"):
        jm.interpolate(p, q, numerator_offsets=offsets)
    clean = jm.interpolate(p, q)
    for motion in (jm.interpolate(p, q, numerator_offsets=offsets, throw=False),
                   jax.jit(lambda o: jm.interpolate(p, q, numerator_offsets=o))(offsets)):
        status = np.asarray(motion.status)
        assert status[1] == jm.PairStatus.NONFINITE_INPUT and not bool(motion.admissible[1])
        others = np.arange(status.shape[0]) != 1
        np.testing.assert_array_equal(status[others], np.asarray(clean.status)[others])
        np.testing.assert_array_equal(np.asarray(motion.admissible)[others], np.asarray(clean.admissible)[others])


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
    p_bad[1, 4, 0] = np.nan  # an even pose: pairs 1 and 2 contain it
    q_bad[2, 7] = 0.0  # an odd pose: pair 3 only
    dirty = jax.jit(jm.interpolate)(p_bad, q_bad)
    status = np.asarray(dirty.status)
    bad = status == jm.PairStatus.NONFINITE_INPUT
    np.testing.assert_array_equal(bad[1], [False, True, True, False])
    np.testing.assert_array_equal(bad[2], [False, False, False, True])
    for i in (0, 3):  # untouched motions: bit-identical
        for a, b in zip(jax.tree_util.tree_leaves(clean), jax.tree_util.tree_leaves(dirty)):
            np.testing.assert_array_equal(np.asarray(a)[i], np.asarray(b)[i])
    for i in (1, 2):  # NaN stays inside the flagged pairs of the bad motions
        finite = np.isfinite(np.asarray(dirty.quat_control[i])).all(axis=(-1, -2)).reshape(4, 2).all(-1)
        finite &= np.isfinite(np.asarray(dirty.numerator_control[i])).all(axis=(-1, -2)).reshape(4, 2).all(-1)
        np.testing.assert_array_equal(finite, ~bad[i])


def _many_motions(count: int, n: int, seed: int = 0):
    """count random smooth motions of n poses (vectorised): quadratic paths, rotation vectors
    with a quadratic term (not one fixed axis)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n)[None, :, None]
    p = rng.normal(size=(count, 1, 3)) * s + rng.normal(size=(count, 1, 3)) * s**2
    rotvec = rng.normal(size=(count, 1, 3)) * 0.8 * s + rng.normal(size=(count, 1, 3)) * 0.5 * s**2
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    q = np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * rotvec / np.maximum(angle, 1e-300)], axis=-1)
    return p, q


@pytest.mark.parametrize("path", ["jit", "eager"])
def test_one_bad_motion_in_1e5_leaves_every_other_bit_identical_to_running_it_alone(path):
    count, bad = 100_000, 54_321
    p, q = _many_motions(count, 5)
    p[bad, 2, 1] = np.nan
    q[bad + 1, 3] = 0.0
    # under jit one program; eagerly (throw=False, no error) the compiled stages
    build = jax.jit(jm.interpolate) if path == "jit" else functools.partial(jm.interpolate, throw=False)
    batch = build(p, q)
    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(batch)]
    status = np.asarray(batch.status)
    np.testing.assert_array_equal(status[bad], [jm.PairStatus.NONFINITE_INPUT] * 2)
    np.testing.assert_array_equal(status[bad + 1] == jm.PairStatus.NONFINITE_INPUT, [False, True])
    others = np.delete(status, [bad, bad + 1], axis=0)
    assert not (others == jm.PairStatus.NONFINITE_INPUT).any()
    # every other motion equals the batch without the bad rows, bit for bit ...
    p_clean, q_clean = p.copy(), q.copy()
    p_clean[bad], q_clean[bad:bad + 2] = p_clean[bad - 1], q_clean[bad - 2:bad]
    clean = [np.asarray(x) for x in jax.tree_util.tree_leaves(build(p_clean, q_clean))]
    keep = np.ones(count, bool)
    keep[[bad, bad + 1]] = False
    for a, b in zip(leaves, clean):
        np.testing.assert_array_equal(a[keep], b[keep])
    # ... and each motion run alone, checked on a sample incl. the neighbours of the bad rows
    rng = np.random.default_rng(1)
    for i in [0, bad - 1, bad + 2, count - 1, *rng.integers(0, count, 12)]:
        if not keep[i]:
            continue
        alone = jax.tree_util.tree_leaves(build(p[i], q[i]))
        for a, b in zip(alone, leaves):
            np.testing.assert_array_equal(np.asarray(a), b[i])


def test_throw_false_gives_status_eagerly():
    p, q = _poses()
    q[3] = np.nan
    motion = jm.interpolate(p, q, throw=False)
    # pose 3 (odd) belongs to pair 1 alone
    np.testing.assert_array_equal(np.asarray(motion.status) == jm.PairStatus.NONFINITE_INPUT, [False, True, False])
    assert jm.describe_status(motion.status)[1] == "NONFINITE_INPUT"



def test_describe_status_names_codes_and_rejects_anything_else():
    """Integer codes (any integer dtype, or floats holding integers) get their names; a
    fraction, a bool or a value outside 0-11 is an error naming the entry and its index
    (int(1.7) would have named code 1)."""
    assert jm.describe_status(np.array([[0, 3], [11, 4]], np.int8)) == [
        "OK", "POSES_IN_SUBSPACE", "PARAMETER_OUT_OF_RANGE", "NONFINITE_INPUT"]
    assert jm.describe_status(np.array([2.0, 11.0])) == ["CONSTANT_ORIENTATION", "PARAMETER_OUT_OF_RANGE"]
    for bad, shown in ((1.7, "1.7 at index ()"), (np.array([[0, 12]]), "12 at index (0, 1)"),
                       (True, "True at index ()"), ([0, -1], "-1 at index (1,)")):
        with pytest.raises(ValueError, match=re.escape(f"status: entry {shown} is not a PairStatus code")):
            jm.describe_status(bad)


def test_integer_inputs_are_promoted():
    p, q = _poses()
    motion = jm.interpolate(np.round(p * 10).astype(int), q)
    assert motion.quat_control.dtype == jnp.float64
    same = jm.interpolate(np.round(p * 10), q)  # the same numbers as floats: the same motion
    for a, b in zip(jax.tree_util.tree_leaves(motion), jax.tree_util.tree_leaves(same)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_half_precision_bool_complex_and_text_are_rejected():
    p, q = _poses()
    with pytest.raises(TypeError, match="positions: expected float32 or float64, got float16"):
        jm.interpolate(p.astype(np.float16), q)
    with pytest.raises(TypeError, match="quaternions: expected real floating-point numbers, got dtype complex"):
        jm.interpolate(p, q.astype(complex))
    with pytest.raises(TypeError, match="positions: expected real floating-point numbers, got dtype bool"):
        jm.interpolate(p > 0, q)
    with pytest.raises(TypeError, match="positions: expected an array of numbers, got ndarray"):
        jm.interpolate(np.full((7, 3), "x"), q)


def test_quaternion_norm_tolerance():
    p, q = _poses()
    ref = jm.interpolate(p, q)
    q_off = q.copy()
    q_off[2] *= 1.005  # within the default 1e-2: normalised
    np.testing.assert_allclose(np.asarray(jm.interpolate(p, q_off).quat_control),
                               np.asarray(ref.quat_control), atol=1e-15)
    q_off[5] *= 1.5
    with pytest.raises(ValueError, match=r"quaternions: norm 1\.5 at index \(5,\).*quat_norm_tolerance = 0\.01"):
        jm.interpolate(p, q_off)
    with pytest.raises(ValueError, match=r"norm 1\.005 at index \(2,\)"):
        jm.interpolate(p, q_off, quat_norm_tolerance=1e-3)
    loose = jm.interpolate(p, q_off, quat_norm_tolerance=None)
    np.testing.assert_allclose(np.asarray(loose.quat_control), np.asarray(ref.quat_control), atol=1e-15)


@pytest.mark.parametrize("scale", [1e-300, 1e-7, 1e200])
def test_quaternions_of_extreme_norm_under_jit(scale):
    p, q = _poses()
    q_s = q.copy()
    q_s[3] *= scale
    motion = jax.jit(jm.interpolate)(p, q_s)
    status = np.asarray(motion.status)
    if scale < 1e-6:  # a zero quaternion: its pair is flagged, as the eager check rejects it
        assert status[1] == jm.PairStatus.NONFINITE_INPUT
        assert (np.delete(status, 1) <= jm.PairStatus.POSES_IN_SUBSPACE).all()
    else:  # normalised without overflow
        ref = jm.interpolate(p, q)
        np.testing.assert_allclose(np.asarray(motion.quat_control), np.asarray(ref.quat_control), atol=1e-15)


def test_repeated_pose_is_an_error_or_a_status():
    p, q = _poses(9)
    p[5], q[5] = p[4], -q[4]  # the same pose (q and -q are one rotation)
    with pytest.raises(ValueError, match=r"positions, quaternions: pose 5 repeats pose 4 \(index \(5,\)"):
        jm.interpolate(p, q)
    motion = jm.interpolate(p, q, throw=False)
    status = np.asarray(motion.status)
    assert status[2] == jm.PairStatus.REPEATED_POSE
    assert not motion.admissible[2]
    assert np.isfinite(np.asarray(motion.quat_control)).all()
    assert np.isfinite(np.asarray(motion.numerator_control)).all()
    # Eagerly (the compiled kernel) and under jit (XLA) the statuses agree, except pair 1: its
    # u2 is estimated across the repeat, and its exact λ1 is 1.9e-14 (50 digits), on the
    # threshold of D2 = 0, where the two round to different sides (OK with λ1 ~ 1e-12, or
    # DEGENERATE_SUBSPACE).
    jitted = jax.jit(jm.interpolate)(p, q)
    np.testing.assert_array_equal(np.asarray(jitted.status)[[0, 2, 3]], status[[0, 2, 3]])
    for m in (motion, jitted):
        assert m.status[1] == jm.PairStatus.DEGENERATE_SUBSPACE or 0 < m.lam1[1] < 1e-10
    mask = np.asarray(jm.repeated_poses(p, q))
    np.testing.assert_array_equal(np.flatnonzero(mask), [5])
    p2, q2 = p[~mask][:-1], q[~mask][:-1]  # the documented repair (then an odd count)
    assert jm.interpolate(p2, q2).admissible.all()
    p[5] += 1e-9  # a near-repeat is not a repeat
    assert not np.asarray(jm.repeated_poses(p, q)).any()
    jm.interpolate(p, q)


def _repeats_by_hand(p, q):
    """The repeat rule written out: unit quaternions sign-aligned along each motion by a
    loop, then equal positions and components within 4 eps (NumPy, float64)."""
    unit = q / np.linalg.norm(q, axis=-1, keepdims=True)
    for j in range(1, unit.shape[-2]):
        flip = np.sum(unit[..., j, :] * unit[..., j - 1, :], axis=-1) < 0
        unit[..., j, :] = np.where(flip[..., None], -unit[..., j, :], unit[..., j, :])
    same_q = (np.abs(unit[..., 1:, :] - unit[..., :-1, :]) <= 4 * np.finfo(float).eps).all(-1)
    return (p[..., 1:, :] == p[..., :-1, :]).all(-1) & same_q


def test_repeat_check_on_random_signs_and_rotations_in_place():
    # The check takes no running product of signs (a flip changes the sign of both
    # neighbours of a difference): it must agree with the rule written out, after any number
    # of flips, in any row of a batch; equal positions alone (a rotation in place) are fine.
    rng = np.random.default_rng(3)
    p, q = _poses(9)
    p, q = np.repeat(p[None], 3, 0), np.repeat(q[None], 3, 0)
    q = q * rng.choice([-1.0, 1.0], size=(3, 9, 1))
    p[1, 7], q[1, 7] = p[1, 6], -3.0 * q[1, 6]  # a repeat of pose 6 after several flips
    p[2, 3] = p[2, 2]  # row 2: the body turns in place
    mask = np.asarray(jm.repeated_poses(p, q))
    np.testing.assert_array_equal(mask[:, 1:], _repeats_by_hand(p, q))
    np.testing.assert_array_equal(np.argwhere(mask), [[1, 7]])
    with pytest.raises(ValueError, match=r"pose 7 repeats pose 6 \(index \(1, 7\)"):
        jm.interpolate(p, q, quat_norm_tolerance=None)
    jm.interpolate(p[[0, 2]], q[[0, 2]], quat_norm_tolerance=None)
    assert jm.interpolate(p, q, quat_norm_tolerance=None, throw=False).status[1, 3] == jm.PairStatus.REPEATED_POSE


def test_norm_check_takes_numpys_norm():
    rng = np.random.default_rng(4)
    for scale in (1e-7, 1.0, 1e150):
        q = scale * rng.normal(size=(5, 33, 4))
        np.testing.assert_array_equal(_validate._norms(q), np.linalg.norm(q, axis=-1))
        if scale < 1e30:
            q32 = q.astype(np.float32)
            np.testing.assert_array_equal(_validate._norms(q32), np.linalg.norm(q32.astype(np.float64), axis=-1))
    for scale in (1e-300, 1e-160, 1e160, 1e300):  # where the squares overflow or underflow: scaled first
        q = rng.normal(size=(5, 33, 4))
        np.testing.assert_allclose(_validate._norms(scale * q), scale * np.linalg.norm(q, axis=-1), rtol=1e-14)
    assert _validate._norms(np.zeros((2, 4))).tolist() == [0.0, 0.0]


def _bad_inputs(dtype):
    """(name, positions (3, 9, 3), quaternions (3, 9, 4)) of every kind the eager checks
    reject, and of kinds on their edges that they accept, in ``dtype``."""
    p, q = _poses(9)
    p, q = np.repeat(p[None], 3, 0).astype(dtype), np.repeat(q[None], 3, 0).astype(dtype)
    cases = [("clean", p, q)]

    def case(name, where, value, target="q"):
        pp, qq = p.copy(), q.copy()
        (qq if target == "q" else pp)[where] = value
        cases.append((name, pp, qq))

    for v in (np.nan, np.inf, -np.inf):
        case(f"position {v}", (2, 8, 2), v, "p")
        case(f"first position {v}", (1, 0, 0), v, "p")
        case(f"quaternion {v}", (1, 4, 3), v)
    case("zero quaternion", (2, 3), 0.0)
    case("tiny quaternion", (0, 5), 1e-7 * q[0, 5])
    huge = 1e200 if dtype == np.float64 else 1e30
    case("huge quaternion", (1, 6), huge * q[1, 6])
    case("subnormal-sized quaternion", (1, 6), (1e-310 if dtype == np.float64 else 1e-40) * q[1, 6])
    for scale in (1.01, 0.99, 1.01 * (1 + 1e-12), 1.01 * (1 - 1e-12), 0.99 * (1 + 1e-12), 0.99 * (1 - 1e-12),
                  1.5, 0.5, 1.0 + 1e-13):
        case(f"norm x {scale!r}", (0, 7), scale * q[0, 7])
    case("repeat", (2, 5), p[2, 4], "p")
    cases[-1][2][2, 5] = -q[2, 4]
    case("rotation in place", (1, 2), p[1, 1], "p")
    case("first poses equal in row 2", (2, 1), p[2, 0], "p")
    cases[-1][2][2, 1] = q[2, 0]
    return cases


def _first_error(p, q, tolerance):
    try:
        jm.interpolate(p, q, quat_norm_tolerance=tolerance)
    except ValueError as err:
        return str(err)
    return None


_needs_the_scan = pytest.mark.skipif(_validate._host is None or switched_off(),
                                     reason="the compiled scan is not built, or switched off (JAXMOTION_NATIVE=0)")


@_needs_the_scan
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_scan_flags_what_the_checks_reject_and_keeps_their_errors(dtype, monkeypatch):
    # The compiled scan (_host.scan_poses) decides which exact checks run: it must flag
    # every input that one of them rejects, flag nothing on clean data, and leave every
    # error as it was (each case through interpolate with the scan and without it).
    checks = {
        _validate.POSITIONS_NONFINITE: lambda p, q, tol: _validate.check_finite(jnp.asarray(p), "positions", ""),
        _validate.QUATERNIONS_NONFINITE: lambda p, q, tol: _validate.check_finite(jnp.asarray(q), "quaternions", ""),
        _validate.NORM_OUTSIDE: lambda p, q, tol: _validate._check_norms([((0, 0), q)], tol),
        _validate.POSITION_REPEATS: lambda p, q, tol: _validate._check_repeats(_validate._repeats(p, q)),
    }
    flagged_by = {}
    warnings = pytest.warns(jm.PrecisionWarning) if dtype == np.float32 else None
    for name, p, q in _bad_inputs(dtype):
        for tol in (1e-2, None, 0.5, 2.0, 0.0):
            flags = _validate.scan_poses(p, q, tol)
            for bit, check in checks.items():
                try:
                    check(p, q, tol)
                except ValueError:
                    assert flags & bit, (name, tol, bit, flags)
            flagged_by[name, tol] = flags
            if tol in (1e-2, None):
                with monkeypatch.context() as patch:
                    if warnings is not None:
                        patch.setattr(_validate, "warn_float32", lambda *a, **k: None)
                    with_scan = _first_error(p, q, tol)
                    patch.setattr(_validate, "_host", None)
                    assert _validate.scan_poses(p, q, tol) is None
                    assert _first_error(p, q, tol) == with_scan, (name, tol)
    assert flagged_by["clean", 1e-2] == flagged_by["clean", None] == 0
    assert flagged_by["rotation in place", 1e-2] == _validate.POSITION_REPEATS
    assert flagged_by["norm x 1.0000000000001", 1e-2] == 0  # well inside the band


@_needs_the_scan
def test_the_scan_in_parts_on_threads_sees_every_pose_and_no_repeat_across_motions():
    # From 2 x 2^17 poses the compiled scan runs in parts on up to 4 threads (_host.cc): a
    # defect at or next to any boundary of 2, 3 or 4 parts is flagged, and a position equal to
    # the last one of the motion before (a part boundary can be a motion boundary) is not.
    rng = np.random.default_rng(5)
    # (3, 180_001): the cuts of 2 and 4 parts fall mid-motion, of 3 parts at a motion's start;
    # (2, 150_000): the cut of 2 parts at a motion's start
    for motions, n in [(3, 180_001), (2, 150_000)]:
        total = motions * n
        p = np.cumsum(rng.normal(size=(motions, n, 3)), axis=1)
        q = rng.normal(size=(motions, n, 4))
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        assert _validate.scan_poses(p, q, 1e-2) == 0
        across = p.copy()
        across[1:, 0] = across[:-1, -1]
        assert _validate.scan_poses(across, q, 1e-2) == 0
        cuts = {total * k // parts + d for parts in (2, 3, 4) for k in range(1, parts) for d in (-1, 0, 1)}
        for i in sorted(cuts | {0, total - 1}):
            b, j = divmod(i, n)
            edits = [  # (name, flags expected, which array, where, new value)
                ("position NaN", _validate.POSITIONS_NONFINITE, "p", (b, j, 1), np.nan),
                ("quaternion inf", _validate.QUATERNIONS_NONFINITE | _validate.NORM_OUTSIDE, "q", (b, j, 2), np.inf),
                ("norm 1.5", _validate.NORM_OUTSIDE, "q", (b, j), 1.5 * q[b, j]),
            ]
            if j > 0:
                edits.append(("repeat", _validate.POSITION_REPEATS, "p", (b, j), p[b, j - 1]))
            for name, expected, which, where, value in edits:
                edited = {"p": p.copy(), "q": q.copy()}
                edited[which][where] = value
                assert _validate.scan_poses(edited["p"], edited["q"], 1e-2) == expected, (name, motions, n, i)


def test_retime_and_contact_name_a_wrong_motion_argument():
    with pytest.raises(TypeError, match="motion: expected a jaxmotion.Motion"):
        jm.retime(np.zeros((3, 3)), [0.0, 1.0, 2.0])
    with pytest.raises(TypeError, match="motion: expected a jaxmotion.Motion"):
        jm.first_contact("motion", [[0.0, 0.0, 0.0]], [0.0, 0.0, 1.0], 0.0)


def test_contact_through_missing_data_is_unknown_not_absent():
    p, q = _poses(9)
    motion = jm.interpolate(p, q)
    t = np.linspace(0.0, 8.0, 8001)
    z = np.asarray(motion.position(t))[:, 2]
    points, up = np.zeros((1, 3)), [0.0, 0.0, 1.0]
    # the origin's height rises until t ~ 3.5 and then falls below its start: the level it
    # has at t = 2.5 is first reached there, that of the middle of its range after t = 5
    before = float(np.asarray(motion.position(np.array([2.5])))[0, 2])
    assert np.all(z[t < 2.5] < before) and np.all(np.diff(z[(t > 2.0) & (t < 3.0)]) > 0)
    level = 0.5 * (z.min() + z.max())
    after = float(jm.first_contact(motion, points, up, level)[0])
    assert np.all(z[t < 5.0] > level) and 5.0 < after < 8.0
    assert abs(float(jm.first_contact(motion, points, up, before)[0]) - 2.5) <= 1e-14  # measured 1.8e-15
    p[6, 2] = np.nan  # pair 3 (segments 6, 7) unknown, and segment 5 with it
    holey = jm.interpolate(p, q, throw=False)
    # a contact before the hole is still found: segments 0-3 are the clean motion's, bit for bit
    for a, b in ((holey.quat_control, motion.quat_control), (holey.numerator_control, motion.numerator_control)):
        np.testing.assert_array_equal(np.asarray(a)[:4], np.asarray(b)[:4])
    np.testing.assert_array_equal(np.asarray(jm.first_contact(holey, points, up, before)),
                                  np.asarray(jm.first_contact(motion, points, up, before)))
    # ... and one after it is unknown (NaN), as is "never" (not +inf: segments 5-7 are unknown)
    assert np.isnan(np.asarray(jm.first_contact(holey, points, up, level))).all()
    never = np.asarray(jm.first_contact(holey, points, up, 1e3))
    assert np.isnan(never).all()
    assert np.isinf(np.asarray(jm.first_contact(motion, points, up, 1e3))).all()
    found = jm.crossings(holey, points, up, before)
    np.testing.assert_array_equal(np.asarray(found.valid)[0], [True] * 5 + [False] * 3)  # segment 4 is finite
    crossed = np.asarray(found.t)[0]
    assert np.isnan(crossed[5:]).all()
    np.testing.assert_array_equal(crossed[:4], np.asarray(jm.crossings(motion, points, up, before).t)[0, :4])
    assert np.sum(np.abs(crossed[:4] - 2.5) <= 1e-14) == 1


def test_tune_checks_its_inputs_like_interpolate_before_compiling():
    p, q = _poses(9)
    p[5], q[5] = p[4], q[4]
    with pytest.raises(ValueError, match="pose 5 repeats pose 4"):
        jm.tune(p, q)
    p, q = _poses(9)
    q[2] *= 2.0
    with pytest.raises(ValueError, match=r"quaternions: norm 2 at index \(2,\)"):
        jm.tune(p, q)
    p[3, 0] = np.inf
    with pytest.raises(ValueError, match=r"positions: non-finite value inf at index \(3, 0\)"):
        jm.tune(p, q, quat_norm_tolerance=None)


def test_functions_of_a_motion_name_a_wrong_argument():
    """Each public function that takes a motion says so when given something else (it was
    an AttributeError), and the checks and plots name arrays of the wrong shape."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxmotion import plot

    p, q = _poses()
    motion = jm.interpolate(p, q)
    not_a_motion = {"quat_control": motion.quat_control}
    _, ax = plt.subplots()
    try:
        for call in (lambda: jm.g1_check(not_a_motion), lambda: jm.interpolation_error(not_a_motion, p, q),
                     lambda: jm.write_motion("never.npz", not_a_motion), lambda: plot.plot_status(ax, not_a_motion),
                     lambda: plot.plot_speeds(ax, not_a_motion), lambda: plot.plot_bodies(ax, not_a_motion, [0.5])):
            with pytest.raises(TypeError, match=r"^motion: expected a jaxmotion.Motion \(from interpolate or tune\), "
                                                r"got dict$"):
                call()
        n = motion.num_segments + 1
        with pytest.raises(ValueError, match=rf"^positions: expected shape \(\.\.\., {n}, 3\)"):
            jm.interpolation_error(motion, p[:-1], q)
        with pytest.raises(ValueError, match=rf"^quaternions: expected shape \(\.\.\., {n}, 4\)"):
            jm.interpolation_error(motion, p, q[..., :3])
        with pytest.raises(ValueError, match=r"^positions, quaternions: batch shapes \(2,\), \(3,\) do not broadcast"):
            jm.interpolation_error(motion, np.stack([p] * 2), np.stack([q] * 3))
        with pytest.raises(ValueError, match=r"^body_points: expected shape \(\.\.\., 3\), got \(4,\)"):
            motion.point_bezier(np.zeros(4))
        with pytest.raises(ValueError, match=rf"^times: expected the {n} timestamps of the poses"):
            plot.plot_speeds(ax, motion, times=np.arange(n - 1.0))
    finally:
        plt.close("all")
    assert not os.path.exists("never.npz")


def test_estimators_and_offsets_of_the_wrong_kind_are_named():
    """A string or an estimator of the other kind is a TypeError naming the argument, in
    interpolate and tune (it was "'str' object is not callable", or no error at all for a
    position estimator given as the quaternion estimator); offsets that are not numbers name
    numerator_offsets."""
    p, q = _poses()
    for build in (jm.interpolate, jm.tune):
        with pytest.raises(TypeError, match=r"^position_estimator: expected a jaxmotion.PositionEstimator .*got str$"):
            build(p, q, position_estimator="bessel")
        with pytest.raises(TypeError, match=r"^quaternion_estimator: expected a jaxmotion.QuaternionEstimator "
                                            r".*got BesselPositions$"):
            build(p, q, quaternion_estimator=jm.BesselPositions())
    with pytest.raises(TypeError, match=r"^numerator_offsets: expected an array of numbers, got str"):
        jm.interpolate(p, q, numerator_offsets="x")
