"""interpolate: validation -> normalisation and sign alignment -> estimates -> pairs -> Motion."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from . import _bernstein as bz
from . import _native
from ._estimate import (
    BesselPositions,
    PositionEstimator,
    ProjectedBessel,
    QuaternionEstimator,
    check_estimators,
    relative_estimate,
)
from ._motion import Motion, from_fields
from ._pair import fence_array, pair_fields, solve_pairs, tolerances
from ._quaternion import align_quaternions
from ._small import all_axis, cdot, components, dot
from ._status import ADMISSIBLE_MAX, PairStatus
from ._validate import QUAT_NORM_TOLERANCE, as_float_array, check_finite, prepare_inputs, repeated_neighbours


def interpolate(
    positions: Float[ArrayLike, "*batch n 3"],
    quaternions: Float[ArrayLike, "*batch n 4"],
    *,
    tangents: Float[ArrayLike, "*batch m+1 3"] | None = None,
    quat_tangents: Float[ArrayLike, "*batch m+1 4"] | None = None,
    mid_tangents: Float[ArrayLike, "*batch m 3"] | None = None,
    numerator_offsets: Float[ArrayLike, "*batch segments 3"] | None = None,
    position_estimator: PositionEstimator = BesselPositions(),
    quaternion_estimator: QuaternionEstimator = ProjectedBessel(),
    throw: bool = True,
    quat_norm_tolerance: float | None = QUAT_NORM_TOLERANCE,
) -> Motion:
    """G1 rational spline motion of degree four through 2m+1 poses (Jüttler, Krajnc, Žagar).

    **Arguments** (leading axes ``*batch`` broadcast; n = 2m+1 odd, n >= 3). Arrays are
    float32 or float64 (integers are converted to JAX's default float); the motion is
    computed in their common dtype. Positions are in any length unit, which the motion's
    positions and velocities keep; the knot parameter t runs over [0, 2m], pose j at t = j.

    - ``positions (*batch, n, 3)``: the origins C_j.
    - ``quaternions (*batch, n, 4)``: orientations Q_j, scalar first (w, x, y, z), either
      sign; they are normalised and sign-aligned (Q_{j-1}·Q_j > 0).
    - ``tangents (*batch, m+1, 3)``: position derivative data t_j at the even poses.
    - ``quat_tangents (*batch, m+1, 4)``: quaternion derivative data u_j at the even poses,
      given for the quaternions as passed in (they are scaled and flipped with them).
    - ``mid_tangents (*batch, m, 3)``: v'(j) at the odd poses, from the left (the right
      derivative is λ_j times it). All derivatives are per unit of the knot parameter,
      pose j sitting at t = j.
    - ``numerator_offsets (*batch, 2m, 3)``: added to the middle control point W_2 of each
      segment's quartic numerator (default none: the midpoint-centred cubic below). W_2 moves the
      trajectory inside the segment and changes neither its ends nor their derivatives;
      :func:`jaxmotion.tune` with ``times`` sets it (its report holds the offsets).
    - ``position_estimator``, ``quaternion_estimator``: used where data are missing. The
      defaults are Bessel (local parabola) tangents for positions and Bessel tangents of
      the quaternions in R^4 projected onto S^3 (:class:`ProjectedBessel`), both O(h^2) and
      on the same parameter values, so the ratio |t| : |u| is consistent. ProjectedBessel
      is the default rather than the log-map :class:`LogBessel` because it leaves at least
      as many pairs admissible, more at the end pairs of smooth data
      (docs/guides/estimates.md).
      Missing odd-pose tangents are t_j = κ T_j, κ the ratio of the solved quaternion
      speed to the estimated one at pose j (docs/theory.md, §4), so v and q share the parametrisation.
    - ``throw``: with concrete inputs, raise ``ValueError`` naming the argument and index
      for NaN/inf values, zero quaternions, norms off by more than
      ``quat_norm_tolerance`` (default 1e-2; ``None`` accepts any non-zero norm) and a pose
      that repeats the one before it. Under ``jax.jit`` (or ``throw=False``) nothing is
      raised: the affected pairs get ``status`` ``NONFINITE_INPUT`` or ``REPEATED_POSE``,
      every quaternion is normalised, and the other pairs are computed as without them
      (docs/guides/bad-input.md).

    **Returns:** a :class:`Motion` with batch shape ``*batch``, in the inputs' float dtype
    (``status`` int8, ``admissible`` bool). Pairs are solved
    independently; an inadmissible pair still carries a finite motion through its poses,
    flagged in ``admissible`` and ``status``. Called eagerly on one CPU device the
    construction runs as a compiled inputs stage and a compiled C++ kernel for the pairs and
    the motion (``JAXMOTION_NATIVE=0`` or a build without a compiler: three pure-JAX stages);
    traced (``jit``, ``vmap``, ``grad``), on GPU or on sharded inputs, as JAX stages or one
    program. They agree to rounding, not bit for bit (docs/guides/speed.md).

    The numerator w_j is the paper's cubic, built in a frame centred at the midpoint of
    the segment's two positions (the paper uses the world origin, which makes its scheme
    depend on where the origin is), then written as a quartic ŵ_j relative to the segment's
    first position, which the motion stores (``Motion.origins``): v_j = C_j + ŵ_j / r_j.
    This makes the motion equivariant under rigid changes of the fixed frame, and as
    precise far from the origin (geo-referenced data) as near it.

    Raises:
        TypeError: if an array argument (``numerator_offsets`` included) is not an array of
            real numbers: not numeric, complex or bool, or a float with fewer than 32 bits
            (float16, bfloat16); if ``position_estimator`` is not a
            :class:`PositionEstimator` or ``quaternion_estimator`` not a
            :class:`QuaternionEstimator`.
        ValueError: if ``positions`` is not ``(*batch, n, 3)`` with n odd and >= 3, if
            ``quaternions`` is not ``(*batch, n, 4)`` with the same n, if ``tangents``,
            ``quat_tangents`` or ``mid_tangents`` does not end in ``(m+1, 3)``,
            ``(m+1, 4)`` or ``(m, 3)``, if the batch axes of the arrays do not broadcast,
            or if ``numerator_offsets`` does not end in ``(2m, 3)`` (or, JAX's message, its
            batch axes do not broadcast to the motion's).
        ValueError: with ``throw=True`` and concrete inputs (not inside ``jit``, ``vmap``
            or ``grad``), naming the argument and the index: a NaN or inf in
            ``positions``, ``quaternions`` or the tangent data; a zero quaternion (norm
            below 1e-6); a quaternion norm off 1 by more than ``quat_norm_tolerance``; a
            pose equal to the one before it (:func:`repeated_poses`); or, for a
            ``jax.distributed`` array, quaternions split across processes along their
            last axis.

    Warns:
        PrecisionWarning: for float32 inputs, where a pair rotates too little per pose for
            float32 (quaternion step below about 0.13), or where positions lie so far from
            the origin, for their steps, that float32 rounding changes a step by more than
            1e-3 (:func:`precision_estimate`, docs/guides/precision.md).
    """
    pos, quat, t_even, u_even, t_mid = prepare_inputs(
        positions, quaternions, tangents, quat_tangents, mid_tangents, throw=throw,
        quat_norm_tolerance=quat_norm_tolerance,
    )
    check_estimators(position_estimator, quaternion_estimator)
    motion = _build(pos, quat, t_even, u_even, t_mid, position_estimator, quaternion_estimator)
    if numerator_offsets is not None:
        offsets = as_float_array(numerator_offsets, "numerator_offsets", motion.numerator_control.dtype)
        shape = motion.numerator_control.shape[:-2] + (3,)
        if offsets.shape[-2:] != shape[-2:]:
            raise ValueError(f"numerator_offsets: expected shape (..., {shape[-2]}, 3) (one offset per segment), "
                             f"got {offsets.shape}")
        if throw:
            check_finite(offsets, "numerator_offsets", "batch..., segment, coordinate")
        offsets = jnp.broadcast_to(offsets, shape)
        numerator = motion.numerator_control.at[..., 2, :].add(offsets)
        # a non-finite offset (traced, or throw=False) leaves its pair NONFINITE_INPUT, not admissible
        bad = ~jnp.all(jnp.isfinite(offsets).reshape(shape[:-2] + (-1, 6)), axis=-1)
        status = jnp.where(bad, jnp.int8(PairStatus.NONFINITE_INPUT), motion.status)
        motion = eqx.tree_at(lambda mo: (mo.numerator_control, mo.status, mo.admissible), motion,
                             (numerator, status, motion.admissible & ~bad))
    return motion


def _build(
    pos: Array,
    quat: Array,
    t_even: Array | None,
    u_even: Array | None,
    t_mid: Array | None,
    position_estimator: PositionEstimator,
    quaternion_estimator: QuaternionEstimator,
) -> Motion:
    """The construction after validation: called eagerly, the inputs stage and then the
    compiled kernel (:mod:`jaxmotion._native`) where it applies, else three compiled stages;
    traced (inside a user's jit, vmap or grad), one program.

    Why stages: XLA CPU fuses cheap operations into every consumer, so in one program the
    pair kernel is re-emitted for each array its fields are packed into (hence its fence,
    :func:`_pair._fence`), and the tangent estimates for each output component (hence
    :func:`fence_array` there). Compiled apart, the kernel writes its 17 fields once
    (:func:`pair_fields`) and the motion stage reads them from memory: 1.4-1.5x faster than
    the one program at 10^5-10^6 pairs on CPU (2-3x before the pair kernel computed its branch
    once; docs/guides/speed.md). The two round differently (XLA
    contracts multiply-adds per fusion): they agree to rounding, each is bit-reproducible.
    """
    args = (pos, quat, t_even, u_even, t_mid)
    if any(isinstance(x, jax.core.Tracer) for x in args):  # arrays or None, from prepare_inputs
        return _build_fused(*args, position_estimator, quaternion_estimator)
    if (t_even is None and u_even is None and t_mid is None and type(position_estimator) is BesselPositions
            and type(quaternion_estimator) is ProjectedBessel and _native.usable(pos, quat)):
        return _native.construct_estimated(pos, quat)  # the inputs stage too, in the kernel
    inputs = (pos, *_stage_inputs(*args, position_estimator, quaternion_estimator))
    if _native.usable(*inputs):  # the compiled kernel: pairs and motion in one pass
        return _native.construct(*inputs)
    quat, u_even = inputs[1], inputs[3]
    fields = _stage_pairs(quat, u_even)
    quat_control, numerator_control, origins, admissible, status = _stage_motion(fields, *inputs)
    rho1, sigma0, sigma2, lam1 = fields[12:16]  # the pair stage's own arrays: not copied again
    return from_fields((quat_control, numerator_control, origins, rho1, sigma0, sigma2, lam1, admissible, status))


def _complete_inputs(
    pos: Array,
    quat: Array,
    t_even: Array | None,
    u_even: Array | None,
    t_mid: Array | None,
    position_estimator: PositionEstimator,
    quaternion_estimator: QuaternionEstimator,
) -> tuple[Array, Array, Array, Array, Array | None, Array | None, Array | None]:
    """Aligned quaternions and complete tangent data: ``(pos, quat, t_even, u_even, t_mid,
    t_mid_estimate, u_mid_estimate)``, the estimates None where ``t_mid`` is given."""
    quat, signs, norm = align_quaternions(quat)
    if u_even is not None:
        u_even = align_quat_tangents(u_even, signs, norm)
    t_est = relative_estimate(position_estimator, pos) if (t_even is None or t_mid is None) else None
    u_est = quaternion_estimator(quat) if (u_even is None or t_mid is None) else None
    if t_even is None:
        t_even = t_est[..., ::2, :]
    if u_even is None:
        u_even = u_est[..., ::2, :]
    if t_mid is None:
        return pos, quat, t_even, u_even, None, t_est[..., 1::2, :], u_est[..., 1::2, :]
    return pos, quat, t_even, u_even, t_mid, None, None


@eqx.filter_jit
def _build_fused(pos, quat, t_even, u_even, t_mid, position_estimator, quaternion_estimator) -> Motion:
    inputs = _complete_inputs(pos, quat, t_even, u_even, t_mid, position_estimator, quaternion_estimator)
    # Fenced, the estimates are computed once instead of inside each of the 54 components
    # of the output (2x faster at 10^5 pairs); what the stages get by being compiled apart.
    return assemble(*(None if x is None else fence_array(x) for x in inputs))[0]


@eqx.filter_jit
def _stage_inputs(pos, quat, t_even, u_even, t_mid, position_estimator, quaternion_estimator) -> tuple:
    """:func:`_complete_inputs` without ``pos``, which a compiled stage would copy to return."""
    return _complete_inputs(pos, quat, t_even, u_even, t_mid, position_estimator, quaternion_estimator)[1:]


@jax.jit
def _stage_pairs(quat: Array, u_even: Array) -> tuple[Array, ...]:
    q0, q1, q2 = quat[..., 0:-1:2, :], quat[..., 1::2, :], quat[..., 2::2, :]
    return pair_fields(q0, q1, q2, u_even[..., :-1, :], u_even[..., 1:, :])


@jax.jit  # arrays, tuples and None only: jax.jit dispatches faster than eqx.filter_jit
def _stage_motion(fields, pos, quat, t_even, u_even, t_mid, t_mid_estimate, u_mid_estimate) -> tuple:
    """``(quat_control, numerator_control, origins, admissible, status)`` of the motion; its ρ1,
    σ0, σ2 and λ1 are ``fields[12:16]`` (returned from here, they would be copied)."""
    motion = _assemble_components(pos, quat, t_even, u_even, t_mid, t_mid_estimate, u_mid_estimate, fields=fields)
    return motion.quat_control, motion.numerator_control, motion.origins, motion.admissible, motion.status


def align_quat_tangents(u_even: Array, signs: Array, norm: Array) -> Array:
    """Even-pose quaternion tangents given for the quaternions as passed in, flipped and
    scaled with them (``signs``, ``norm`` from :func:`align_quaternions`)."""
    return u_even * (signs[..., ::2] / norm[..., ::2, 0])[..., None]


def assemble(
    pos: Float[Array, "*batch n 3"],
    quat: Float[Array, "*batch n 4"],
    t_even: Float[Array, "*batch m+1 3"],
    u_even: Float[Array, "*batch m+1 4"],
    t_mid: Float[Array, "*batch m 3"] | None,
    t_mid_estimate: Float[Array, "*batch m 3"] | None = None,
    u_mid_estimate: Float[Array, "*batch m 4"] | None = None,
) -> tuple[Motion, Array]:
    """The construction from complete tangent data (unit, sign-aligned ``quat``).

    With ``t_mid=None`` the odd-pose tangents are t_j = κ T_j from the estimates T_j
    (``t_mid_estimate``) and U_j (``u_mid_estimate``), the κ rule of docs/theory.md, §4. Returns the motion and
    the odd-pose tangents used. Differentiable in every argument.
    """
    dtype = pos.dtype
    _, tol_c = tolerances(dtype)
    q0, q1, q2 = quat[..., 0:-1:2, :], quat[..., 1::2, :], quat[..., 2::2, :]
    params, mid_ctrl, status = solve_pairs(q0, q1, q2, u_even[..., :-1, :], u_even[..., 1:, :])
    q01, q1r, q12 = mid_ctrl[..., 0, :], mid_ctrl[..., 1, :], mid_ctrl[..., 2, :]
    seg0 = jnp.stack([q0, q01, q1r], axis=-2)
    seg1 = jnp.stack([q1r, q12, q2], axis=-2)
    quat_control = jnp.stack([seg0, seg1], axis=-3)  # (..., m, 2, 3, 4)
    m = q1.shape[-2]
    quat_control = quat_control.reshape(quat_control.shape[:-4] + (2 * m, 3, 4))

    if t_mid is None:
        # t1 = κ T1: κ from the solved left quaternion derivative at the odd pose (docs/theory.md, §4).
        dq_left = 2.0 * (q1r - q01) / params["rho1"][..., None]

        def tangential(x: Array) -> Array:
            return x - dot(x, q1, keepdims=True) * q1

        a, b = tangential(dq_left), tangential(u_mid_estimate)
        bb = dot(b, b)
        reg = tol_c * tol_c
        kappa = (dot(a, b) + reg) / (bb + reg)
        kappa = jnp.where(jnp.isfinite(kappa) & (kappa > 0), kappa, 1.0)
        t_mid = kappa[..., None] * t_mid_estimate

    sigma0, sigma2, lam1 = params["sigma0"], params["sigma2"], params["lam1"]
    c0, c1, c2 = pos[..., 0:-1:2, :], pos[..., 1::2, :], pos[..., 2::2, :]
    d_start = jnp.stack([sigma0[..., None] * t_even[..., :-1, :], lam1[..., None] * t_mid], axis=-2)
    d_end = jnp.stack([t_mid, sigma2[..., None] * t_even[..., 1:, :]], axis=-2)
    c_start = jnp.stack([c0, c1], axis=-2)
    c_end = jnp.stack([c1, c2], axis=-2)
    flat = lambda x: x.reshape(x.shape[:-3] + (2 * m, 3))  # noqa: E731
    numerator, origins = _numerators(quat_control, flat(c_start), flat(c_end), flat(d_start), flat(d_end))

    motion = _flagged_motion(pos, quat, quat_control, numerator, origins, params["rho1"], sigma0, sigma2, lam1,
                             status)
    return motion, t_mid


def _flagged_motion(pos, quat, quat_control, numerator_control, origins, rho1, sigma0, sigma2, lam1,
                    status) -> Motion:
    """The Motion of :func:`assemble` and :func:`_assemble_components`, with the statuses
    that only the whole pair shows: REPEATED_POSE where its poses repeat (it cannot be G1
    there), NONFINITE_INPUT where its control points are not all finite (NaN/inf positions
    or tangent data, or an overflow), as for bad quaternions."""
    batch, m = rho1.shape[:-1], rho1.shape[-1]

    def pair_finite(x: Array) -> Array:  # x (..., 2m, k, d); sizes explicit for an empty batch
        return all_axis(jnp.isfinite(x.reshape(batch + (m, 2 * x.shape[-2] * x.shape[-1]))), -1)

    finite = pair_finite(quat_control) & pair_finite(numerator_control) & pair_finite(origins[..., None, :])
    repeats = repeated_neighbours(pos, quat)  # (..., 2m): segment j repeats its start pose
    repeated = repeats[..., 0::2] | repeats[..., 1::2]
    status = jnp.where(repeated, jnp.int8(PairStatus.REPEATED_POSE), status)
    status = jnp.where(finite, status, jnp.int8(PairStatus.NONFINITE_INPUT))
    return Motion(
        quat_control=quat_control,
        numerator_control=numerator_control,
        origins=origins,
        rho1=rho1,
        sigma0=sigma0,
        sigma2=sigma2,
        lam1=lam1,
        admissible=status <= ADMISSIBLE_MAX,
        status=status,
    )


def _numerators(quat_control: Array, c_a: Array, c_b: Array, d_a: Array, d_b: Array) -> tuple[Array, Array]:
    """Quartic numerators ŵ_j (…, 2m, 5, 3) and origins C_a (…, 2m, 3) from end positions and
    end derivatives of v = C_a + ŵ / r.

    The paper's cubic Hermite numerator for the positions relative to the midpoint
    C̄ = (C_a + C_b)/2 (from δ = C_b - C_a alone, so that C̄ is never rounded),
    degree-elevated, then moved to C_a: ŵ = w - r C_a with w = r C̄ + (the cubic).
    """
    p0, p1, p2 = quat_control[..., 0, :], quat_control[..., 1, :], quat_control[..., 2, :]

    def d(a, b):
        return dot(a, b, keepdims=True)

    r0, r1, r3, r4 = d(p0, p0), d(p0, p1), d(p1, p2), d(p2, p2)
    r2 = (2.0 * d(p0, p2) + 4.0 * d(p1, p1)) / 6.0
    dr0, dr1 = 4.0 * (r1 - r0), 4.0 * (r4 - r3)
    half = 0.5 * (c_b - c_a)
    ra, rb = -half, half
    w0 = r0 * ra
    w3 = r4 * rb
    w1 = w0 + (r0 * d_a + dr0 * ra) / 3.0
    w2 = w3 - (r4 * d_b + dr1 * rb) / 3.0
    cubic = jnp.stack([w0, w1, w2, w3], axis=-2)
    weights = jnp.stack([r0, r1, r2, r3, r4], axis=-2)  # (..., 5, 1)
    return bz.elevate(cubic) + weights * jnp.expand_dims(half, -2), c_a


def _assemble_components(
    pos: Float[Array, "*batch n 3"],
    quat: Float[Array, "*batch n 4"],
    t_even: Float[Array, "*batch m+1 3"],
    u_even: Float[Array, "*batch m+1 4"],
    t_mid: Float[Array, "*batch m 3"] | None,
    t_mid_estimate: Float[Array, "*batch m 3"] | None = None,
    u_mid_estimate: Float[Array, "*batch m 4"] | None = None,
    *,
    fields: tuple[Array, ...],
) -> Motion:
    """:func:`assemble` from the pair kernel's 17 fields (:func:`pair_fields`), written
    component by component with one stack per output array, for the eager motion stage.

    XLA CPU then computes every component once and runs it 3-4x faster than the array form
    (13 ms against 40-50 ms at 10^5 pairs). It is not used under tracing: in ``tune`` the
    jacobians through ~300 scalar operations compiled in 93 s instead of 55 s per shape.
    The two forms are checked against each other on every kind of pair
    (tests/test_interpolate.py).
    """
    dtype = pos.dtype
    _, tol_c = tolerances(dtype)
    Q0, Q1, Q2 = components(quat[..., 0:-1:2, :]), components(quat[..., 1::2, :]), components(quat[..., 2::2, :])
    q01, q1r, q12 = fields[0:4], fields[4:8], fields[8:12]
    rho1, sigma0, sigma2, lam1, status = fields[12:17]

    if t_mid is None:
        # t1 = κ T1: κ from the solved left quaternion derivative at the odd pose (docs/theory.md, §4).
        dq_left = tuple(2.0 * (b - a) / rho1 for a, b in zip(q01, q1r))

        def tangential(x: tuple[Array, ...]) -> tuple[Array, ...]:
            along = cdot(x, Q1)
            return tuple(c - along * e for c, e in zip(x, Q1))

        a, b = tangential(dq_left), tangential(components(u_mid_estimate))
        reg = tol_c * tol_c
        kappa = (cdot(a, b) + reg) / (cdot(b, b) + reg)
        kappa = jnp.where(jnp.isfinite(kappa) & (kappa > 0), kappa, 1.0)
        t1 = tuple(kappa * c for c in components(t_mid_estimate))
    else:
        t1 = components(t_mid)

    C0, C1, C2 = components(pos[..., 0:-1:2, :]), components(pos[..., 1::2, :]), components(pos[..., 2::2, :])
    T0, T2 = components(t_even[..., :-1, :]), components(t_even[..., 1:, :])
    w0, origin0 = _numerator(Q0, q01, q1r, C0, C1, tuple(sigma0 * c for c in T0), t1)
    w1, origin1 = _numerator(q1r, q12, Q2, C1, C2, tuple(lam1 * c for c in t1), tuple(sigma2 * c for c in T2))
    batch, m = rho1.shape[:-1], rho1.shape[-1]
    quat_control = jnp.stack([*Q0, *q01, *q1r, *q1r, *q12, *Q2], axis=-1).reshape(batch + (2 * m, 3, 4))
    numerator_control = jnp.stack((*w0, *w1), axis=-1).reshape(batch + (2 * m, 5, 3))
    origins = jnp.stack((*origin0, *origin1), axis=-1).reshape(batch + (2 * m, 3))

    return _flagged_motion(pos, quat, quat_control, numerator_control, origins, rho1, sigma0, sigma2, lam1, status)


def _numerator(p0, p1, p2, c_a, c_b, d_a, d_b) -> tuple[tuple[Array, ...], tuple[Array, ...]]:
    """The quartic numerator ŵ of one segment relative to its first position C_a (its 5 x 3
    control points flattened) and C_a (3 components), from the quaternion control points
    p0, p1, p2 (4 components each), end positions c_a, c_b and end derivatives d_a, d_b of
    v (3 components each): :func:`_numerators`, component by component.
    """
    r = (cdot(p0, p0), cdot(p0, p1), (2.0 * cdot(p0, p2) + 4.0 * cdot(p1, p1)) / 6.0, cdot(p1, p2), cdot(p2, p2))
    dr0, dr1 = 4.0 * (r[1] - r[0]), 4.0 * (r[4] - r[3])
    out: list[list[Array]] = [[], [], [], [], []]
    for ca, cb, da, db in zip(c_a, c_b, d_a, d_b):
        half = 0.5 * (cb - ca)
        ra, rb = -half, half
        w0, w3 = r[0] * ra, r[4] * rb
        w1 = w0 + (r[0] * da + dr0 * ra) / 3.0
        w2 = w3 - (r[4] * db + dr1 * rb) / 3.0
        for k, wk in enumerate(bz.elevate_points((w0, w1, w2, w3))):
            out[k].append(wk + r[k] * half)
    return tuple(c for point in out for c in point), tuple(c_a)
