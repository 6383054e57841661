"""Fuzzing with hypothesis: adversarial poses through interpolate (under jit and eagerly),
tune, retime and the readers. Examples per test: the ``ci`` profile (tests/conftest.py) here,
``HYPOTHESIS_PROFILE=long`` for the long runs quoted in docs/guides/bad-input.md.

What every example asserts: no crash; no NaN outside a pair flagged NONFINITE_INPUT, and
that flag only where the pair's own data are non-finite or a quaternion is zero; the status
of every pair is consistent with its parameters (admissible iff all four are positive, each
inadmissible code names a parameter that is not); every pose is interpolated, admissible or
not; a valid motion batched with the adversarial one is bit-identical to it alone (tune:
equal to 1e-14). For tune also: pairs that the estimates make clearly admissible stay so.
"""

from __future__ import annotations

import csv
import functools

import jax
import jax.numpy as jnp
import numpy as np
from helpers import SmoothMotion, qexp, qmul
from hypothesis import given, note
from hypothesis import strategies as st

import jaxmotion as jm

N = 9  # poses per fuzzed motion: one compiled shape
PAIRS = (N - 1) // 2
S = jm.PairStatus

KINDS = ("smooth", "fixed_axis", "constant", "in_subspace", "antipodal", "random", "repeated", "dense")


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _base(kind: str, rng: np.random.Generator, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) and unit quaternions (N, 4) of one adversarial family."""
    p, q, _, _ = SmoothMotion(rng).samples(h, N, start=rng.uniform(0, 3))
    if kind == "fixed_axis":  # one rotation axis: quaternions in a 2-plane of R^4
        axis = _unit(rng.normal(size=3))
        angles = np.cumsum(rng.uniform(0.05, 1.0, size=N)) * rng.choice([-1, 1])
        q = qmul(qexp(0.5 * angles[:, None] * axis), np.broadcast_to(_unit(rng.normal(size=4)), (N, 4)))
    elif kind == "constant":
        q = np.broadcast_to(_unit(rng.normal(size=4)), (N, 4)).copy()
    elif kind == "in_subspace":  # Q0, Q1, Q2 in one 3-space: rotation axes in a plane
        q = q.copy()
        q[:, 3] = 0.0
        q = _unit(q)
    elif kind == "antipodal":  # neighbours nearly opposite: rotation steps close to pi
        axis = _unit(rng.normal(size=(N, 3)))
        steps = np.pi - 10.0 ** rng.uniform(-8, -1, size=N)
        q = np.empty((N, 4))
        q[0] = _unit(rng.normal(size=4))
        for j in range(1, N):
            q[j] = qmul(qexp(0.5 * steps[j] * axis[j]), q[j - 1])
    elif kind == "random":  # no smoothness at all
        p = rng.normal(size=(N, 3)) * 10.0 ** rng.uniform(-3, 3)
        q = _unit(rng.normal(size=(N, 4)))
    elif kind == "repeated":
        j = rng.integers(0, N - 1)
        p[j + 1], q[j + 1] = p[j], q[j] * rng.choice([-1.0, 1.0])
    elif kind == "dense":  # tiny steps: the rotation step's condition ~ 6 h^-3
        p, q, _, _ = SmoothMotion(rng).samples(10.0 ** rng.uniform(-4, -2), N)
    return np.asarray(p, np.float64), np.asarray(q, np.float64)


@st.composite
def adversarial_motions(draw):
    """(positions, quaternions, description): a family from KINDS, then noise, scale,
    offset, sign flips, norm changes within tolerance and non-finite entries on top."""
    kind = draw(st.sampled_from(KINDS))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    h = draw(st.sampled_from([0.02, 0.1, 0.3, 0.8]))
    p, q = _base(kind, rng, h)
    noise = draw(st.sampled_from([0.0, 1e-15, 1e-12, 1e-8, 1e-5, 1e-3]))
    q = _unit(q + noise * rng.normal(size=q.shape))
    p = p + noise * rng.normal(size=p.shape)
    scale = 10.0 ** draw(st.sampled_from([-200, -12, -3, 0, 3, 12, 150, 200]))
    offset = draw(st.sampled_from([0.0, 1e6, 1e12]))
    p = p * scale + offset * rng.normal(size=3)
    flips = draw(st.booleans())
    if flips:
        q = q * rng.choice([-1.0, 1.0], size=(N, 1))
    q = q * (1.0 + draw(st.sampled_from([0.0, 1e-3, -5e-3])) * rng.uniform(-1, 1, size=(N, 1)))
    bad = draw(st.sampled_from(["none", "none", "nan_position", "inf_quaternion", "zero_quaternion", "tiny"]))
    j = int(rng.integers(0, N))
    if bad == "nan_position":
        p[j, rng.integers(0, 3)] = np.nan
    elif bad == "inf_quaternion":
        q[j, rng.integers(0, 4)] = np.inf
    elif bad == "zero_quaternion":
        q[j] = 0.0
    elif bad == "tiny":
        q[j] *= 1e-9
    info = f"{kind} seed={seed} h={h} noise={noise} scale={scale:g} offset={offset:g} flips={flips} bad={bad}@{j}"
    return p, q, info


@functools.cache
def _reference():
    """A valid motion (positions, quaternions) and its result alone."""
    p, q, _, _ = SmoothMotion(np.random.default_rng(123)).samples(0.2, N)
    return p, q, jax.tree_util.tree_leaves(_build(p, q))


@jax.jit
def _build(p, q):
    return jm.interpolate(p, q)


def _pair_bad_input(p, q) -> np.ndarray:
    """(PAIRS,) True where the pair's own poses have a non-finite value or a zero quaternion."""
    norms = np.linalg.norm(np.where(np.isfinite(q), q, 1.0), axis=-1)
    bad_pose = ~np.isfinite(p).all(-1) | ~np.isfinite(q).all(-1) | (norms < 1e-6)
    return np.array([bad_pose[2 * k: 2 * k + 3].any() for k in range(PAIRS)])


def _params(motion) -> np.ndarray:
    """(PAIRS, 4): ρ1, σ0, σ2, λ1 of every pair."""
    return np.stack([np.asarray(getattr(motion, k)) for k in ("rho1", "sigma0", "sigma2", "lam1")], -1)


def _check_motion(motion, p, q, info):
    status = np.asarray(motion.status)
    params = _params(motion)
    qc = np.asarray(motion.quat_control).reshape(PAIRS, -1)
    wc = np.asarray(motion.numerator_control).reshape(PAIRS, -1)
    assert set(status.tolist()) <= {int(c) for c in S}, info
    flagged = status == S.NONFINITE_INPUT
    np.testing.assert_array_equal(flagged, _pair_bad_input(p, q), err_msg=f"NONFINITE_INPUT where? {info}")
    finite = np.isfinite(qc).all(-1) & np.isfinite(wc).all(-1) & np.isfinite(params).all(-1)
    assert finite[~flagged].all(), f"NaN/inf escaped into pairs {np.flatnonzero(~finite & ~flagged)}: {info}"
    # the status explains every pair
    positive = (params > 0).all(-1)
    admissible = status <= S.POSES_IN_SUBSPACE
    np.testing.assert_array_equal(np.asarray(motion.admissible), admissible)
    assert positive[admissible].all(), f"admissible pair with a non-positive parameter: {info}"
    rho, sig0, sig2, lam = params.T
    for code, explained in (
        (S.RHO_NONPOSITIVE, rho <= 0),
        (S.LAMBDA_NONPOSITIVE, lam <= 0),
        (S.SIGMA_NONPOSITIVE, (sig0 <= 0) | (sig2 <= 0)),
        (S.DEGENERATE_SUBSPACE, (params == 1.0).all(-1)),  # the C0 fallback
    ):
        assert explained[status == code].all(), f"{code.name} not explained by {params[status == code]}: {info}"
    # every pose of every pair that is not missing data is interpolated
    ok_pose = np.ones(N, bool)
    for k in np.flatnonzero(flagged):
        ok_pose[2 * k: 2 * k + 3] = False
    knots = jnp.arange(N, dtype=jnp.float64)
    pos = np.asarray(motion.position(knots))
    quat = np.asarray(motion.quaternion(knots))
    # to rounding: needed 5.9e-16 of the largest |C| and 2.2e-16 (the ci examples and 370 random ones)
    size = np.abs(p[ok_pose]).max() if ok_pose.any() else 1.0
    assert (np.abs(pos - p)[ok_pose] <= 5e-15 * size).all(), f"positions not interpolated: {info}"
    unit_q = _unit(quat[ok_pose])
    given_q = _unit(q[ok_pose])
    dist = np.minimum(np.abs(unit_q - given_q).max(-1), np.abs(unit_q + given_q).max(-1))
    assert (dist <= 2e-15).all(), f"orientations not interpolated (max {dist.max():.2g}): {info}"


@given(adversarial_motions())
def test_interpolate_under_jit_never_lets_nan_escape_and_explains_every_pair(case):
    p, q, info = case
    note(info)
    ref_p, ref_q, ref_leaves = _reference()
    batch = _build(np.stack([p, ref_p]), np.stack([q, ref_q]))
    first = jax.tree_util.tree_map(lambda x: x[0], batch)
    _check_motion(first, p, q, info)
    for a, b in zip(jax.tree_util.tree_leaves(batch), ref_leaves):  # the valid motion: unchanged
        np.testing.assert_array_equal(np.asarray(a)[1], np.asarray(b), err_msg=info)


@functools.cache
def _tuned_reference():
    """The valid motion of :func:`_reference` tuned alone."""
    p, q, _ = _reference()
    return jax.tree_util.tree_leaves(jm.tune(p, q))


def _well_conditioned(q) -> bool:
    """Every pose usable and both rotation steps of every pair large enough for float64 to
    decide a clearly admissible pair's admissibility: predicted parameter error
    (jm.precision_estimate, relative) below 1e-3, so that no parameter above the 1e-3 margin
    of ``clear`` can change sign. (Measured on 300 random examples of this strategy, 191 with
    clear pairs: tune lost none, at predicted errors up to 1e226 (constant orientations,
    repeated poses), so the gate is the argument's bound, not a measured need; it was 1e-8,
    which left 57 of those 191 unchecked.)"""
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not (np.isfinite(q).all() and (norm > 1e-6).all()):
        return False
    unit = q / norm
    a, b = unit[1:], unit[:-1]
    chord = np.minimum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))
    step = np.minimum(chord[0::2], chord[1::2])  # the smaller chord: a near-repeat is ill-conditioned
    return bool(np.all(jm.precision_estimate(step, np.float64) < 1e-3))


@given(adversarial_motions())
def test_tune_never_lets_nan_escape_keeps_clearly_admissible_pairs_and_leaves_its_neighbour_alone(case):
    p, q, info = case
    note(info)
    ref_p, ref_q, _ = _reference()
    batch = jm.tune(np.stack([p, ref_p]), np.stack([q, ref_q]), throw=False)
    first = jax.tree_util.tree_map(lambda x: x[0], batch)
    _check_motion(first, p, q, info)
    # a pair that the estimates make clearly admissible stays admissible (the sweep only
    # replaces a tangent when that makes its own pair admissible; the final check keeps the rest)
    est = jm.interpolate(p, q, throw=False)
    params = _params(est)
    clear = np.asarray(est.admissible) & (params.min(-1) > 1e-3)
    if _well_conditioned(q):
        lost = clear & ~np.asarray(first.admissible)
        assert not lost.any(), f"tune lost admissible pairs {np.flatnonzero(lost)}: {info}"
    for a, b in zip(jax.tree_util.tree_leaves(batch), _tuned_reference()):  # the valid motion: as alone
        # (needed 1.6e-15 relative, 3.3e-16 absolute, over the ci examples and 120 random ones)
        np.testing.assert_allclose(np.asarray(a)[1], np.asarray(b), rtol=1e-14, atol=1e-15, err_msg=info)


ARGUMENTS = ("positions", "quaternions", "tangents", "quat_tangents", "mid_tangents")


@given(adversarial_motions())
def test_interpolate_eagerly_raises_a_named_error_or_gives_the_unchecked_answer(case):
    p, q, info = case
    note(info)
    try:
        motion = jm.interpolate(p, q)
    except ValueError as err:
        assert str(err).split(":")[0].split(",")[0] in ARGUMENTS, f"unnamed error {err}: {info}"
        assert "index" in str(err), f"error without an index: {err}"
        # unchecked, the eager construction (the compiled kernel) keeps the invariants of the
        # one program under jit on the same bad data, and leaves a valid neighbour alone
        ref_p, ref_q, _ = _reference()
        batch = jm.interpolate(np.stack([p, ref_p]), np.stack([q, ref_q]), throw=False)
        _check_motion(jax.tree_util.tree_map(lambda x: x[0], batch), p, q, info)
        alone = jm.interpolate(ref_p, ref_q, throw=False)
        for a, b in zip(jax.tree_util.tree_leaves(batch), jax.tree_util.tree_leaves(alone)):
            np.testing.assert_array_equal(np.asarray(a)[1], np.asarray(b), err_msg=info)
        return
    # accepted: finite data, no zero quaternion, no repeat; the checks change nothing (the
    # same compiled stages as throw=False, bit for bit), and the staged construction keeps
    # every invariant the one-program construction under jit keeps (the test above)
    assert np.isfinite(p).all() and np.isfinite(q).all(), info
    assert not np.asarray(jm.repeated_poses(p, q)).any(), info
    assert (np.asarray(motion.status) != S.NONFINITE_INPUT).all(), info
    unchecked = jm.interpolate(p, q, throw=False)
    for a, b in zip(jax.tree_util.tree_leaves(motion), jax.tree_util.tree_leaves(unchecked)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=info)
    _check_motion(motion, p, q, info)


@st.composite
def time_stamps(draw):
    """Timestamps (N,) that are mostly increasing with adversarial steps, repeats and holes."""
    steps = draw(st.lists(st.sampled_from([1e-9, 1e-3, 0.01, 0.033, 1.0, 1e3, 0.0, -0.01]),
                          min_size=N - 1, max_size=N - 1))
    start = draw(st.sampled_from([0.0, 1.7e9, -5.0]))
    times = start + np.concatenate([[0.0], np.cumsum(steps)])
    if draw(st.booleans()) and draw(st.booleans()):
        times[draw(st.integers(0, N - 1))] = draw(st.sampled_from([np.nan, np.inf]))
    return times


@functools.cache
def _reference_motion():
    p, q, _, _ = SmoothMotion(np.random.default_rng(7)).samples(0.2, N)
    return jm.interpolate(p, q)


@given(time_stamps())
def test_retime_raises_a_named_error_or_is_c1_where_it_says(times):
    motion = _reference_motion()
    try:
        timed = jm.retime(motion, times, warn=False)
    except ValueError as err:
        assert str(err).startswith("times: expected"), err
        assert not (np.isfinite(times).all() and (np.diff(times) > 0).all()), err
        return
    assert np.isfinite(times).all() and (np.diff(times) > 0).all()
    assert bool(np.asarray(timed.valid_times).all())
    for x in (timed.motion.quat_control, timed.motion.numerator_control, timed.slopes):
        assert np.isfinite(np.asarray(x)).all()
    left, right = (np.asarray(x) for x in timed.knot_velocities())
    c1 = np.asarray(timed.c1)
    scale = np.maximum(np.abs(left), np.abs(right)).max(-1)
    jump = np.abs(left - right).max(-1) / np.maximum(scale, 1e-300)
    assert (jump[c1] <= 1e-14).all(), (jump[c1].max(), times)  # need 1.7e-15 (88 examples that get this far)
    # under jit: flags instead of errors, never NaN in the motion
    flagged = jax.jit(jm.retime)(motion, times)
    assert np.isfinite(np.asarray(flagged.motion.numerator_control)).all()


LINE_PIECES = st.sampled_from([
    "0.5", "-1e3", "nan", "inf", "x", "", "1,2", "0 0 0 0", "1e400", "0x10", "1_000", "#", "  ", "\t", "1.5e-300",
])


@st.composite
def tum_files(draw):
    """TUM text: mostly valid lines, some broken (wrong counts, text, NaN, zero quaternions)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    lines = []
    for i in range(draw(st.integers(0, 12))):
        kind = draw(st.sampled_from(["ok", "ok", "ok", "comment", "blank", "short", "long", "junk", "zero_q"]))
        q = _unit(rng.normal(size=4))
        fields = [f"{i * 0.01:.4f}"] + [f"{x:.4f}" for x in rng.normal(size=3)] + [f"{x:.6f}" for x in q]
        if kind == "comment":
            lines.append("# " + " ".join(fields))
        elif kind == "blank":
            lines.append("")
        elif kind == "short":
            lines.append(" ".join(fields[: draw(st.integers(0, 7))]))
        elif kind == "long":
            lines.append(" ".join(fields + ["1.0"]))
        elif kind == "junk":
            k = draw(st.integers(0, 7))
            fields[k] = draw(LINE_PIECES)
            lines.append(" ".join(fields))
        elif kind == "zero_q":
            lines.append(" ".join(fields[:4] + ["0", "0", "0", "0"]))
        else:
            lines.append(" ".join(fields))
    return "\n".join(lines) + ("\n" if draw(st.booleans()) else "")


@given(tum_files())
def test_tum_reader_gives_a_line_numbered_error_or_exactly_the_valid_lines(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("fuzz") / "poses.txt"
    path.write_text(text)
    try:
        poses = jm.read_tum(path)
    except ValueError as err:
        msg = str(err)
        assert msg.startswith(f"{path}:"), msg
        lineno = int(msg[len(str(path)) + 1:].split(":")[0])
        line = text.splitlines()[lineno - 1]
        fields = line.replace(",", " ").split()
        assert len(fields) != 8 or not all(_is_finite_number(f) for f in fields) or _bad_q(fields), (msg, line)
        return
    valid = [ln for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert len(poses.times) == len(valid)
    for row, line in zip(zip(poses.times, poses.positions, poses.quaternions), valid):
        f = [float(x) for x in line.replace(",", " ").split()]
        assert row[0] == f[0] and list(row[1]) == f[1:4] and list(row[2]) == [f[7], f[4], f[5], f[6]]


def _is_finite_number(text: str) -> bool:
    try:
        return bool(np.isfinite(float(text)))
    except ValueError:
        return False


def _bad_q(fields) -> bool:
    """Zero, or a norm off by more than the readers' tolerance (1e-2)."""
    norm = float(np.linalg.norm([float(x) for x in fields[4:8]]))
    return norm < 1e-6 or abs(norm - 1.0) > 1e-2


QUOTED_PIECES = st.sampled_from(['"1,2"', '"0.5"', '" -1e3 "', '"a ""b"", c"', '"', '"x"y'])
"""Quoted CSV fields: a comma or doubled quotes inside, a quoted number, a lone quote."""


def _csv_split(line: str) -> list[str]:
    """The oracle's fields of a CSV line: the standard library's reader (quotes, commas in them)."""
    return next(csv.reader([line], skipinitialspace=True)) if line else []


@st.composite
def csv_files(draw):
    """CSV with a header in any column order (scalar first or last, extra columns, a time
    column or none), rows mostly valid, some broken; sometimes a broken header."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    names = ["x", "y", "z", "qw", "qx", "qy", "qz"] + draw(st.sampled_from([[], ["t"], ["time", "extra"]]))
    names = list(rng.permutation(names))
    if draw(st.integers(0, 9)) == 0:
        names.remove(draw(st.sampled_from(names)))  # a missing column
    rows = []
    for i in range(draw(st.integers(0, 8))):
        q = _unit(rng.normal(size=4))
        value = dict(zip(["x", "y", "z", "qw", "qx", "qy", "qz"], [*rng.normal(size=3), *q]))
        value.update(t=i * 0.1, time=i * 0.1, extra=7.0)
        fields = [repr(float(value[c])) for c in names]
        kind = draw(st.sampled_from(["ok", "ok", "ok", "short", "junk", "blank"]))
        if kind == "short":
            fields = fields[:-1]
        elif kind == "junk":
            fields[draw(st.integers(0, len(fields) - 1))] = draw(LINE_PIECES | QUOTED_PIECES)
        rows.append("" if kind == "blank" else ",".join(fields))
    return ",".join(names) + "\n" + "\n".join(rows) + "\n", names


@given(csv_files())
def test_csv_reader_gives_a_line_numbered_error_or_exactly_the_valid_rows(tmp_path_factory, case):
    text, names = case
    path = tmp_path_factory.mktemp("fuzz") / "poses.csv"
    path.write_text(text)
    need = ["x", "y", "z", "qw", "qx", "qy", "qz"] + [c for c in ("t", "time") if c in names][:1]
    col = {c: i for i, c in enumerate(names)}
    try:
        poses = jm.read_csv(path)
    except ValueError as err:
        msg = str(err)
        assert msg.startswith(f"{path}:"), msg
        lineno = int(msg[len(str(path)) + 1:].split(":")[0])
        if lineno == 1:
            assert not set(need[:7]) <= set(names), msg
        else:  # a short row, something other than a finite number in a column it reads, a bad norm
            fields = _csv_split(text.splitlines()[lineno - 1])
            assert (len(fields) != len(names) or not all(_is_finite_number(fields[col[c]]) for c in need)
                    or _bad_q([None] * 4 + [fields[col[c]] for c in ("qw", "qx", "qy", "qz")])), msg
        return
    assert set(need[:7]) <= set(names)
    rows = [_csv_split(ln) for ln in text.splitlines()[1:] if ln.strip() and not ln.strip().startswith("#")]
    assert len(poses.times) == len(rows)
    for k, fields in enumerate(rows):  # text in a column it does not read ("extra") is ignored
        f = {c: float(fields[col[c]]) for c in need}
        assert list(poses.positions[k]) == [f["x"], f["y"], f["z"]]
        assert list(poses.quaternions[k]) == [f["qw"], f["qx"], f["qy"], f["qz"]]
        assert poses.times[k] == (f[need[7]] if len(need) == 8 else k)
