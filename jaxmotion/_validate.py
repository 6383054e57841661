"""Eager validation of user inputs: shapes always, values when the inputs are concrete."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from ._motion import Motion
from ._native import switched_off
from ._precision import warn_float32, warn_float32_positions
from ._quaternion import ZERO_QUATERNION_NORM, unit_quaternions
from ._small import all_axis

try:
    from . import _host  # the one-pass scan behind the checks (_host.cc, scan_poses)
except ImportError:  # built without a C++ compiler: every check runs in NumPy
    _host = None

QUAT_NORM_TOLERANCE = 1e-2
"""Default ``quat_norm_tolerance``: quaternions are normalised; with concrete inputs a
norm outside [1 - tol, 1 + tol] is an error, as it usually means a wrong column or unit
(data rounded to 3-4 decimals, as in TUM files, deviate by ~1e-4)."""


def is_concrete(x) -> bool:
    """True unless ``x`` is a tracer (inside jit, vmap or grad)."""
    return not isinstance(x, jax.core.Tracer)


def as_float_array(x, name: str, dtype=None) -> jax.Array:
    if isinstance(x, jax.Array) and x.dtype in (np.float32, np.float64) and (dtype is None or x.dtype == dtype):
        return x  # already what the rest needs (jnp.asarray would cost ~20 us of each call)
    try:
        arr = jnp.asarray(x) if dtype is None else jnp.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name}: expected an array of numbers, got {type(x).__name__} ({err})") from None
    if jnp.issubdtype(arr.dtype, jnp.floating) and jnp.finfo(arr.dtype).bits < 32:
        raise TypeError(f"{name}: expected float32 or float64, got {arr.dtype}: too few digits for the rotation "
                        "step (its condition grows like h^-3); cast with .astype(numpy.float32) or float64")
    if not jnp.issubdtype(arr.dtype, jnp.floating):
        if jnp.issubdtype(arr.dtype, jnp.complexfloating) or arr.dtype == jnp.bool_:
            raise TypeError(f"{name}: expected real floating-point numbers, got dtype {arr.dtype}")
        arr = arr.astype(jnp.zeros(()).dtype)
    return arr


def check_motion(motion, name: str = "motion") -> None:
    """TypeError unless ``motion`` is a :class:`jaxmotion.Motion`."""
    if not isinstance(motion, Motion):
        raise TypeError(f"{name}: expected a jaxmotion.Motion (from interpolate or tune), got {type(motion).__name__}")


def host_blocks(x, name: str, whole: int = 0) -> list[tuple[tuple[int, ...], np.ndarray]]:
    """The values of concrete ``x`` that this process holds, as ``[(offset, block)]``: the
    whole array, unless ``x`` is a jax.Array spread over several processes
    (``jax.distributed``), whose addressable shards are then the blocks, each with the global
    index of its first element. The last ``whole`` axes must be whole in every block (else
    ``ValueError`` naming ``name``): the checks that read along them see whole rows."""
    if not isinstance(x, jax.Array) or x.is_fully_addressable or x.is_fully_replicated:
        return [((0,) * np.ndim(x), np.asarray(x))]
    blocks = []
    for shard in x.addressable_shards:
        block = np.asarray(shard.data)
        if whole and block.shape[block.ndim - whole:] != x.shape[x.ndim - whole:]:
            axes = "its last axis" if whole == 1 else f"its last {whole} axes"
            raise ValueError(f"{name}: {axes} split across processes ({x.sharding.spec}); the input checks need "
                             "whole rows on each process: shard over the batch axes only, or pass throw=False")
        blocks.append((tuple(s.start or 0 for s in shard.index), block))
    return blocks


def first_hit(blocks: list[tuple[tuple[int, ...], np.ndarray]], mask_of) -> tuple | None:
    """``(global index, block, index in the block)`` of the first True (C order) of
    ``mask_of(block)`` over the blocks of :func:`host_blocks`, or None. The mask may drop
    trailing axes that are whole in each block (a norm over the last axis)."""
    best = None
    for offset, block in blocks:
        mask = mask_of(block)
        if mask.any():
            local = tuple(int(i) for i in np.argwhere(mask)[0])
            index = tuple(o + i for o, i in zip(offset, local))
            if best is None or index < best[0]:
                best = (index, block, local)
    return best


def check_finite(arr, name: str, axis_names: str) -> None:
    if not is_concrete(arr):
        return
    hit = first_hit(host_blocks(arr, name), lambda a: ~np.isfinite(a))
    if hit is not None:
        idx, block, local = hit
        raise ValueError(f"{name}: non-finite value {block[local]} at index {idx} ({axis_names}); "
                         "all values must be finite (pass throw=False to get a per-pair status instead)")


def prepare_inputs(positions, quaternions, tangents, quat_tangents, mid_tangents, *, throw: bool,
                   quat_norm_tolerance: float | None = QUAT_NORM_TOLERANCE, lengths=None):
    """Check shapes (always) and values (when concrete and ``throw``); broadcast batch axes.

    Value checks: finite numbers, no zero quaternion, quaternion norms within
    ``quat_norm_tolerance`` of 1 (``None``: any non-zero norm), no pose that repeats the
    one before it (among the first ``lengths`` poses of each motion, when given: the rest is
    padding).

    Returns ``(positions, quaternions, tangents, quat_tangents, mid_tangents)`` as arrays of
    one float dtype and one batch shape (optional ones stay ``None``).
    """
    pos = as_float_array(positions, "positions")
    quat = as_float_array(quaternions, "quaternions")
    if pos.ndim < 2 or pos.shape[-1] != 3:
        raise ValueError(f"positions: expected shape (..., n, 3) with n = 2m+1 poses, got {pos.shape}")
    if quat.ndim < 2 or quat.shape[-1] != 4:
        raise ValueError(f"quaternions: expected shape (..., n, 4), scalar first (w, x, y, z), got {quat.shape}")
    n = pos.shape[-2]
    if quat.shape[-2] != n:
        raise ValueError(f"quaternions: expected {n} poses to match positions {pos.shape}, got {quat.shape}")
    if n < 3 or n % 2 == 0:
        raise ValueError(f"positions: expected an odd number n = 2m+1 >= 3 of poses, got n = {n}"
                         + ("; drop or add one pose" if n % 2 == 0 and n > 2 else ""))
    m = (n - 1) // 2
    optional = {}
    for name, value, rows, dim in (
        ("tangents", tangents, m + 1, 3),
        ("quat_tangents", quat_tangents, m + 1, 4),
        ("mid_tangents", mid_tangents, m, 3),
    ):
        if value is None:
            optional[name] = None
            continue
        arr = as_float_array(value, name)
        if arr.ndim < 2 or arr.shape[-2:] != (rows, dim):
            raise ValueError(f"{name}: expected shape (..., {rows}, {dim}) for n = {n} poses, got {arr.shape}")
        optional[name] = arr

    arrays = [pos, quat] + [a for a in optional.values() if a is not None]
    batches = {a.shape[:-2] for a in arrays}
    try:
        batch = batches.pop() if len(batches) == 1 else jnp.broadcast_shapes(*batches)
    except ValueError:
        shapes = ", ".join(str(a.shape) for a in arrays)
        raise ValueError(f"positions, quaternions and tangent data: batch axes do not broadcast ({shapes})") from None
    dtype = arrays[0].dtype if all(a.dtype == arrays[0].dtype for a in arrays) else jnp.result_type(*arrays)

    def fit(a):
        if a is None or (a.dtype == dtype and a.shape[:-2] == batch):
            return a
        return jnp.broadcast_to(a.astype(dtype), batch + a.shape[-2:])

    pos, quat = fit(pos), fit(quat)
    optional = {k: fit(v) for k, v in optional.items()}

    if throw:
        # the checks in this order (the first error is the one raised); with the scan, only
        # those it flags, the rest having nothing to find
        flags = scan_poses(pos, quat, quat_norm_tolerance) if is_concrete(pos) and is_concrete(quat) else None
        due = ~0 if flags is None else flags
        if due & POSITIONS_NONFINITE:
            check_finite(pos, "positions", "batch..., pose, coordinate")
        if due & QUATERNIONS_NONFINITE:
            check_finite(quat, "quaternions", "batch..., pose, component")
        for name, arr in optional.items():
            if arr is not None:
                check_finite(arr, name, "batch..., index, coordinate")
        if is_concrete(quat) and due & NORM_OUTSIDE:
            _check_norms(host_blocks(quat, "quaternions", whole=1), quat_norm_tolerance)
        if is_concrete(pos) and is_concrete(quat):
            may_repeat = flags & POSITION_REPEATS if flags is not None else _positions_may_repeat(pos)
            if may_repeat:
                _check_repeats(_repeats(pos, quat), lengths)
    if is_concrete(quat) and quat.dtype == jnp.float32:
        warn_float32(quat, stacklevel=4)
    if is_concrete(pos) and pos.dtype == jnp.float32:
        warn_float32_positions(pos, stacklevel=4)
    return pos, quat, optional["tangents"], optional["quat_tangents"], optional["mid_tangents"]


POSITIONS_NONFINITE, QUATERNIONS_NONFINITE, NORM_OUTSIDE, POSITION_REPEATS = 1, 2, 4, 8
"""The flags of :func:`scan_poses` (``ScanFlag`` in _host.cc)."""

_NORM_MARGIN = 1e-9
"""The scan's band of squared norms is narrower than the check's by this relative margin,
far above the rounding of either sum of squares, so that it flags every norm the check
rejects (and some on the edge, which the check then accepts)."""


def scan_poses(pos, quat, tolerance: float | None) -> int | None:
    """One pass over concrete ``pos (..., n, 3)`` and ``quat (..., n, 4)`` (compiled,
    _host.cc): the flags of the checks that can find anything (``POSITIONS_NONFINITE``, ...;
    a norm below ``ZERO_QUATERNION_NORM`` or, with ``tolerance``, off 1 by more, each with a
    margin; a position equal to the one before it, which a repeat needs). None where it does
    not apply: not built, ``JAXMOTION_NATIVE=0``, or arrays spread over processes."""
    if _host is None or switched_off():
        return None
    if any(isinstance(a, jax.Array) and not a.is_fully_addressable for a in (pos, quat)):
        return None
    lo, hi = ZERO_QUATERNION_NORM * (1 + _NORM_MARGIN), np.inf
    if tolerance is not None:
        lo, hi = max(lo, (1 - tolerance) * (1 + _NORM_MARGIN)), (1 + tolerance) * (1 - _NORM_MARGIN)
    return _host.scan_poses(np.ascontiguousarray(pos), np.ascontiguousarray(quat), lo * lo, hi * hi)


def _check_norms(blocks: list[tuple[tuple[int, ...], np.ndarray]], tolerance: float | None) -> None:
    """Zero quaternions, then norms off by more than ``tolerance``, over :func:`host_blocks`."""
    norms = [(offset, _norms(block)) for offset, block in blocks]
    hit = first_hit(norms, lambda n: n < ZERO_QUATERNION_NORM)
    if hit is not None:
        idx, block, local = hit
        raise ValueError(f"quaternions: zero quaternion (norm {block[local]:.3g}) at index {idx} "
                         "(batch..., pose); every pose needs an orientation")
    if tolerance is not None:
        hit = first_hit(norms, lambda n: np.abs(n - 1.0) > tolerance)
        if hit is not None:
            idx, block, local = hit
            raise ValueError(
                f"quaternions: norm {block[local]:.6g} at index {idx} (batch..., pose), expected unit quaternions "
                f"within quat_norm_tolerance = {tolerance:g}; check the columns (scalar first: w, x, y, z), or "
                "pass quat_norm_tolerance=None to normalise any non-zero norm"
            )


def _norms(block: np.ndarray) -> np.ndarray:
    """|q| (…,) of quaternions (…, 4) in float64: ``np.linalg.norm(axis=-1)`` bit for bit
    (the same sum of squares in the same order), without its slow reduction over a short axis
    (10^5 poses: 7.7 -> 2.9 ms); where the squares overflow or underflow (components beyond
    ~1e154 or below ~1e-146), after scaling by the largest component, as the construction
    normalises (``np.linalg.norm`` says inf or 0 there, with a RuntimeWarning)."""
    q = block.astype(np.float64, copy=False)
    x0, x1, x2, x3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    with np.errstate(over="ignore", under="ignore"):
        norm = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2 + x3 * x3)
    extreme = (norm == np.inf) | (norm < 1e-145)
    if extreme.any():
        extreme &= np.isfinite(q).all(axis=-1)  # NaN and inf stay as np.linalg.norm has them
        big = np.abs(q[extreme]).max(axis=-1, keepdims=True)
        scaled = q[extreme] / np.where(big > 0, big, 1.0)
        norm[extreme] = big[..., 0] * np.sqrt((scaled * scaled).sum(axis=-1))
    return norm


def repeated_neighbours(pos: Array, quat: Array, flips: Array | None = None) -> Array:
    """(…, n-1): pose j+1 repeats pose j (equal positions; unit, sign-aligned quaternions
    equal within 4 eps in every component). With ``flips`` (…, n-1) from
    :func:`~jaxmotion._quaternion.unit_quaternions`, ``quat`` are its unit quaternions not yet
    aligned: the same mask, as the running sign multiplies both neighbours of a difference
    (an exact change of sign), so no running product is needed."""
    eps = float(jnp.finfo(quat.dtype).eps)
    same_pos = all_axis(pos[..., 1:, :] == pos[..., :-1, :], -1)
    after = quat[..., 1:, :] if flips is None else flips[..., None] * quat[..., 1:, :]
    same_quat = all_axis(jnp.abs(after - quat[..., :-1, :]) <= 4.0 * eps, -1)
    return same_pos & same_quat


@jax.jit
def _repeats(pos: Array, quat: Array) -> Array:
    """:func:`repeated_neighbours` of raw quaternions (any norm and sign)."""
    unit, _, flips = unit_quaternions(quat)
    return repeated_neighbours(pos, unit, flips)


def _positions_may_repeat(pos) -> bool:
    """False when no position equals the one before it, so that no pose can repeat (the
    repeat check is then skipped: 10^5 poses, 0.8 against 6 ms); True when one does or where
    ``pos`` is spread over processes (the full check then decides)."""
    if isinstance(pos, jax.Array) and not pos.is_fully_addressable:
        return True
    p = np.asarray(pos)
    same = p[..., 1:, :] == p[..., :-1, :]
    return bool((same[..., 0] & same[..., 1] & same[..., 2]).any())


def _check_repeats(repeats: Array, lengths=None) -> None:
    """ValueError at the first True of ``repeats (..., n-1)`` (from :func:`repeated_neighbours`;
    on an array spread over processes, of this process's shards)."""
    if lengths is not None:  # pose j + 1 < length (tune's padded batches); keeps a global array's sharding
        pose = jnp.arange(1, repeats.shape[-1] + 1).reshape((1,) * (repeats.ndim - 1) + (-1,))
        repeats = repeats & (pose < jnp.asarray(lengths)[..., None])
    hit = first_hit(host_blocks(repeats, "positions, quaternions"), lambda r: r)
    if hit is not None:
        idx = hit[0]
        j = idx[-1]
        raise ValueError(
            f"positions, quaternions: pose {j + 1} repeats pose {j} (index {idx[:-1] + (j + 1,)}, batch..., pose): "
            "a spline through both would have to stop there. Drop repeats with "
            "keep = ~jaxmotion.repeated_poses(positions, quaternions), or pass throw=False to get "
            "PairStatus.REPEATED_POSE for the pair"
        )


def repeated_poses(
    positions: Float[ArrayLike, "*batch n 3"], quaternions: Float[ArrayLike, "*batch n 4"]
) -> Bool[Array, "*batch n"]:
    """True at pose j when it repeats pose j-1: equal position and the same rotation (unit,
    sign-aligned quaternions equal within 4 eps). Pose 0 is never a repeat, so
    ``positions[~mask]`` keeps the first pose of every run of repeats.

    ``positions (*batch, n, 3)`` and ``quaternions (*batch, n, 4)`` (scalar first, any
    non-zero norm and sign; the same batch shape, any n) to a bool mask ``(*batch, n)``.
    The quaternions are compared in the common dtype of the two arrays.

    Raises:
        TypeError: if ``positions`` or ``quaternions`` is not an array of real numbers
            (complex, bool, or a float with fewer than 32 bits).
        ValueError: if the shapes are not ``(*batch, n, 3)`` and ``(*batch, n, 4)`` with
            the same ``*batch`` and n (no broadcasting).
    """
    pos = as_float_array(positions, "positions")
    quat = as_float_array(quaternions, "quaternions")
    if pos.ndim < 2 or pos.shape[-1] != 3 or quat.shape[:-1] != pos.shape[:-1] or quat.shape[-1] != 4:
        raise ValueError(f"positions, quaternions: expected shapes (..., n, 3) and (..., n, 4), got {pos.shape} "
                         f"and {quat.shape}")
    dtype = jnp.result_type(pos, quat)
    mask = _repeats(pos.astype(dtype), quat.astype(dtype))
    return jnp.concatenate([jnp.zeros_like(mask[..., :1]), mask], axis=-1)
