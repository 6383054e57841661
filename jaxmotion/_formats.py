"""Pose files: readers and writers of TUM, EuRoC, KITTI and CSV (with a header).

Readers return scalar-first quaternions; conversions from scalar-last files are explicit.
A bad row is a ``ValueError`` naming the file, the line and what was expected.
"""

from __future__ import annotations

import csv
import os
from array import array
from collections.abc import Callable, Iterator
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ._atomic import atomic_write
from ._native import switched_off
from ._quaternion import ZERO_QUATERNION_NORM
from ._validate import QUAT_NORM_TOLERANCE

try:
    from . import _host  # compiled CSV number formatting (_host.cc): repr()'s text, ~25x faster
except ImportError:  # built without a C++ compiler: the same text from Python
    _host = None

Progress = Callable[[float], None]
"""Called with the fraction (0..1) of the file read so far."""



class Poses(NamedTuple):
    """Timestamped poses, as the readers return them and :func:`write_csv` writes them:
    ``times (n,)`` in seconds, ``positions (n, 3)`` in the file's unit, ``quaternions (n, 4)``
    scalar first (w, x, y, z), all float64 NumPy arrays from the readers. A
    ``NamedTuple``: ``times, positions, quaternions = poses``.
    """

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray


def _data_lines(path: str | os.PathLike, progress: Progress | None = None) -> Iterator[tuple[int, str]]:
    """(line number, stripped text) of the lines that are neither blank nor ``#`` comments.
    A UTF-8 byte-order mark (spreadsheet exports write one) is dropped; bytes that are not
    UTF-8 (a comment in Latin-1, a binary file) read as U+FFFD, so that a data line holding
    them is a line-numbered error and a comment holding them is skipped."""
    size = max(os.path.getsize(path), 1)
    with open(path, encoding="utf-8-sig", errors="replace") as fh:
        done = 0
        for lineno, line in enumerate(fh, start=1):
            if progress is not None:
                done += len(line)
                if lineno % 65536 == 0:
                    progress(min(done / size, 1.0))
            text = line.strip()
            if text and not text.startswith("#"):
                yield lineno, text
    if progress is not None:
        progress(1.0)


def _shown(text: str, limit: int = 100) -> str:
    """``text`` quoted for an error message, cut at ``limit`` characters (a binary file's "line")."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f" ... ({len(text)} characters)"


def _numbers(path, lineno: int, fields: list[str], text: str) -> list[float]:
    try:
        values = [float(f) for f in fields]
    except ValueError:
        raise ValueError(f"{path}:{lineno}: expected numbers, got {_shown(text)}") from None
    if not all(np.isfinite(values)):
        raise ValueError(f"{path}:{lineno}: expected finite numbers, got {_shown(text)} (NaN or inf); "
                         "remove the line or fill in the pose")
    return values


def _numeric_rows(path, columns: int, expected: str, progress: Progress | None = None) -> tuple[array, array]:
    """The data lines of ``path`` as flat float64 rows of ``columns`` numbers (separated by
    blanks or commas) and their line numbers; a line with another count is a ``ValueError``
    ``FILE:LINE: expected <expected>, got <count>``."""
    rows, linenos = array("d"), array("q")
    for lineno, text in _data_lines(path, progress):
        fields = text.replace(",", " ").split()
        if len(fields) != columns:
            raise ValueError(f"{path}:{lineno}: expected {expected}, got {len(fields)}")
        rows.extend(_numbers(path, lineno, fields, text))
        linenos.append(lineno)
    return rows, linenos


def _poses(path, rows: array, ncols: int, linenos: array, time_col: int | None, pos_cols, quat_cols) -> Poses:
    """Split the flat rows into Poses (times 0, 1, 2, ... without a time column); reject
    zero quaternions by line."""
    data = np.frombuffer(rows, dtype=np.float64).reshape(-1, ncols)
    quats = data[:, quat_cols]
    norms = np.linalg.norm(quats, axis=-1)
    small = np.flatnonzero(norms < ZERO_QUATERNION_NORM)
    if small.size:
        i = int(small[0])
        raise ValueError(f"{path}:{linenos[i]}: zero quaternion (norm {norms[i]:.3g}); "
                         "every pose needs an orientation (a unit quaternion)")
    off = np.flatnonzero(np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE)
    if off.size:
        i = int(off[0])
        raise ValueError(f"{path}:{linenos[i]}: quaternion norm {norms[i]:.6g}, expected a unit quaternion (within "
                         f"{QUAT_NORM_TOLERANCE:g}); check the column order or normalise the file")
    times = np.arange(len(data), dtype=np.float64) if time_col is None else data[:, time_col].copy()
    return Poses(times=times, positions=data[:, pos_cols].copy(), quaternions=quats.copy())


def read_tum(path: str | os.PathLike, *, progress: Progress | None = None) -> Poses:
    """Read a TUM trajectory file: lines ``timestamp tx ty tz qx qy qz qw`` (scalar last).

    Lines starting with ``#`` and blank lines are skipped; columns are separated by blanks
    or commas. Timestamps are returned as given (seconds in TUM files), quaternions scalar
    first.

    ``progress``, if given, is called with the fraction (0 to 1) of the file read, every
    65536 lines and at the end. Returns :class:`Poses` of float64 NumPy arrays (n = 0 for a
    file without data lines).

    Raises:
        OSError: if the file cannot be opened (``FileNotFoundError``, ``IsADirectoryError``,
            ``PermissionError``).
        ValueError: naming the file and line, for a line without 8 columns, a field that is
            not a number, a NaN or inf, a zero quaternion or one whose norm is off 1 by more
            than 1e-2.
    """
    rows, linenos = _numeric_rows(path, 8, "8 columns 'timestamp tx ty tz qx qy qz qw'", progress)
    return _poses(path, rows, 8, linenos, 0, [1, 2, 3], [7, 4, 5, 6])


def read_euroc(path: str | os.PathLike, *, progress: Progress | None = None,
               return_nanoseconds: bool = False) -> Poses | tuple[Poses, np.ndarray]:
    """Read EuRoC ground truth CSV: ``timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z, ...``.

    Timestamps in nanoseconds (returned in seconds: an integer count correctly rounded,
    ``ns / 10**9`` in exact arithmetic), quaternions scalar first as in the file; extra
    columns (velocities, biases) are ignored; ``#`` lines (the header) and blank lines are
    skipped.

    Float64 seconds resolve epoch times (~1.4e9 s) only to about 240 ns. With
    ``return_nanoseconds=True`` the integer timestamps come back too, exactly, as an int64
    array ``(n,)`` (a timestamp written as a non-integer number gives the integer nearest
    to its float64 value):
    pass them to :func:`write_euroc` to write the file's stamps back unchanged.

    ``progress``, if given, is called with the fraction (0 to 1) of the file read, every
    65536 lines and at the end. Returns :class:`Poses` of float64 NumPy arrays (n = 0 for a
    file without data lines), or ``(poses, nanoseconds)`` with ``return_nanoseconds``.

    Raises:
        OSError: if the file cannot be opened (``FileNotFoundError``, ``IsADirectoryError``,
            ``PermissionError``).
        ValueError: naming the file and line, for a line with fewer than 8 comma-separated
            columns, a field that is not a number, a NaN or inf, a zero quaternion or one
            whose norm is off 1 by more than 1e-2.
    """
    rows, linenos, stamps = array("d"), array("q"), array("q")
    for lineno, text in _data_lines(path, progress):
        fields = [f.strip() for f in text.split(",")]
        if len(fields) < 8:
            raise ValueError(f"{path}:{lineno}: expected at least 8 comma-separated columns "
                             f"'timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z', got {len(fields)}")
        values = _numbers(path, lineno, fields[:8], text)
        exact = fields[0].isdigit()
        stamp = int(fields[0]) if exact else round(values[0])
        if return_nanoseconds and not -2**63 <= stamp < 2**63:
            raise ValueError(f"{path}:{lineno}: timestamp {fields[0]} does not fit in 64-bit nanoseconds")
        # seconds: float(ns) * 1e-9 rounds twice (4 in 10 epoch times came out 1 ulp off)
        values[0] = stamp / 1_000_000_000 if exact else values[0] * 1e-9
        rows.extend(values)
        linenos.append(lineno)
        if return_nanoseconds:
            stamps.append(stamp)
    poses = _poses(path, rows, 8, linenos, 0, [1, 2, 3], [4, 5, 6, 7])
    return (poses, np.frombuffer(stamps, dtype=np.int64).copy()) if return_nanoseconds else poses


ROTATION_TOLERANCE = 1e-6
"""How far from a rotation (largest singular value of R^T R - I, and det R > 0) a KITTI
matrix may be: within it, :func:`read_kitti` projects it onto the nearest rotation; beyond
it, a ``ValueError`` naming the file and line. Files written with 9 significant digits (the
KITTI devkit's ``%e``) sit near 1e-9."""


def read_kitti(path: str | os.PathLike, times=None, *, progress: Progress | None = None) -> Poses:
    """Read a KITTI odometry pose file: 12 numbers a line, the row-major 3x4 matrix [R | t]
    (world from body), one pose per line.

    - ``times``: None (times are the pose indices 0, 1, 2, ...), a path to a times file (one
      number a line, seconds, as KITTI's ``times.txt``), or an array ``(n,)``.

    Rotation matrices are turned into unit quaternions, scalar first, with the sign that
    makes w >= 0; a matrix within :data:`ROTATION_TOLERANCE` of a rotation is first projected
    onto the nearest one (SVD). Returns :class:`Poses` of float64 NumPy arrays.

    Raises:
        OSError: if a file cannot be opened.
        ValueError: naming the file and line, for a line without 12 numbers, a NaN or inf,
            or a matrix that is not a rotation within the tolerance; naming ``times``, for a
            times file or array whose count differs from the poses' or that holds a value that
            is not a finite number.
    """
    rows, linenos = _numeric_rows(path, 12, "12 numbers (the row-major 3x4 matrix [R | t])", progress)
    mats = np.frombuffer(rows, dtype=np.float64).reshape(-1, 3, 4)
    rot = mats[:, :, :3]
    u, sv, vt = np.linalg.svd(rot)
    det = np.linalg.det(rot) if len(rot) else np.zeros(0)
    off = np.max(np.abs(sv * sv - 1.0), axis=-1) if len(rot) else np.zeros(0)
    bad = np.flatnonzero(~(off <= ROTATION_TOLERANCE) | ~(det > 0))
    if bad.size:
        i = int(bad[0])
        what = "a reflection (det < 0)" if det[i] <= 0 else f"not orthonormal (|R^T R - I| = {off[i]:.2g})"
        raise ValueError(f"{path}:{linenos[i]}: the 3x3 part is {what}, expected a rotation matrix (within "
                         f"{ROTATION_TOLERANCE:g})")
    quats = quaternions_from_matrices(u @ vt)
    n = len(mats)
    if times is None:
        stamps = np.arange(n, dtype=np.float64)
    else:
        if isinstance(times, (str, os.PathLike)):
            values = array("d")
            for lineno, text in _data_lines(times):
                fields = text.split()
                if len(fields) != 1:
                    raise ValueError(f"{times}:{lineno}: expected one timestamp a line, got {_shown(text)}")
                values.extend(_numbers(times, lineno, fields, text))
            stamps, where = np.frombuffer(values, dtype=np.float64).copy(), f"times file {times}"
        else:
            try:
                stamps, where = np.asarray(times, dtype=np.float64).copy(), "times"
            except (TypeError, ValueError):
                raise ValueError(f"times: expected a path or an array of timestamps, got {times!r:.80}") from None
            if stamps.ndim != 1 or not np.all(np.isfinite(stamps)):
                raise ValueError(f"times: expected finite timestamps of shape ({n},), got shape {stamps.shape}")
        if stamps.shape != (n,):
            raise ValueError(f"{where}: {stamps.shape[0]} timestamps for the {n} poses of {path}")
    return Poses(times=stamps, positions=mats[:, :, 3].copy(), quaternions=quats)


def quaternions_from_matrices(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), w >= 0, of rotation matrices ``(..., 3, 3)``: Shepperd's
    method (the largest of 4w², 4x², 4y², 4z² picks the formula), exact to rounding for any
    rotation, 180° turns included."""
    r = np.asarray(rot, dtype=np.float64)
    tr = np.trace(r, axis1=-2, axis2=-1)
    d = np.stack([tr, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], axis=-1)
    k = np.argmax(d, axis=-1)
    q = np.empty(r.shape[:-2] + (4,))
    w = 1.0 + 2.0 * d - tr[..., None]  # 4w², 4x², 4y², 4z² (for w: 1 + tr)
    s = np.sqrt(np.maximum(np.take_along_axis(w, k[..., None], axis=-1)[..., 0], 0.0))  # 2|largest component|
    c = {  # each formula gives 4 * component * (largest component)
        0: (s * s, r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]),
        1: (r[..., 2, 1] - r[..., 1, 2], s * s, r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0]),
        2: (r[..., 0, 2] - r[..., 2, 0], r[..., 0, 1] + r[..., 1, 0], s * s, r[..., 1, 2] + r[..., 2, 1]),
        3: (r[..., 1, 0] - r[..., 0, 1], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1], s * s),
    }
    for case, comps in c.items():
        sel = k == case
        q[sel] = np.stack(comps, axis=-1)[sel] / (2.0 * s[sel, None])
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


_SCALAR_FIRST = ("x", "y", "z", "qw", "qx", "qy", "qz")
_TIME_NAMES = ("t", "time", "timestamp")


def read_csv(path: str | os.PathLike, *, progress: Progress | None = None) -> Poses:
    """Read a CSV file whose first line names its columns: ``x,y,z`` and ``qw,qx,qy,qz`` (any
    order, so scalar-first and scalar-last files both work), optionally a time column ``t``,
    ``time`` or ``timestamp`` (seconds; else times are 0, 1, 2, ...). Names are matched
    without case and surrounding quotes; numbers may be quoted, and a quoted field may hold
    commas (``"base,link"``) and doubled quotes. Other columns are ignored, whatever they
    hold (frame names, flags). Lines starting with ``#`` and blank lines after the header
    are skipped.

    ``progress``, if given, is called with the fraction (0 to 1) of the file read, every
    65536 lines and at the end. Returns :class:`Poses` of float64 NumPy arrays (n = 0 for a
    file without data lines).

    Raises:
        OSError: if the file cannot be opened (``FileNotFoundError``, ``IsADirectoryError``,
            ``PermissionError``).
        ValueError: naming the file and line, for a first line that is not a header (empty
            file, or a comment or blank line first), a header without the columns x, y, z,
            qw, qx, qy, qz, a line with another number of fields than the header, a used
            field that is not a number, a NaN or inf, a zero quaternion or one whose norm is
            off 1 by more than 1e-2.
    """
    lines = _data_lines(path, progress)
    first = next(lines, None)
    if first is None or first[0] != 1:
        raise ValueError(f"{path}:1: expected a header naming the columns, e.g. 'x,y,z,qw,qx,qy,qz'")
    header = first[1]
    names = [_unquote(c).lower() for c in _csv_fields(header)]
    missing = [c for c in _SCALAR_FIRST if c not in names]
    if missing:
        hint = "; columns are separated by commas" if "," not in header and (";" in header or "\t" in header) else ""
        raise ValueError(f"{path}:1: header {_shown(header)} lacks column(s) {', '.join(missing)}; "
                         f"expected 'x,y,z,qw,qx,qy,qz' or 'x,y,z,qx,qy,qz,qw' (optionally a time column){hint}")
    tcol = next((names.index(c) for c in _TIME_NAMES if c in names), None)
    used = [names.index(c) for c in _SCALAR_FIRST] + ([] if tcol is None else [tcol])
    rows, linenos = array("d"), array("q")
    for lineno, text in lines:
        fields = _csv_fields(text)
        if len(fields) != len(names):
            raise ValueError(f"{path}:{lineno}: expected {len(names)} columns as in the header, got {len(fields)}")
        rows.extend(_numbers(path, lineno, [_unquote(fields[i]) for i in used], text))
        linenos.append(lineno)
    # rows hold the used columns in that order: x, y, z, qw, qx, qy, qz, then the time if any
    time_col = None if tcol is None else len(_SCALAR_FIRST)
    return _poses(path, rows, len(used), linenos, time_col, [0, 1, 2], [3, 4, 5, 6])


def _csv_fields(line: str) -> list[str]:
    """The fields of a CSV line: split at its commas, or, where it holds a double quote, as
    the ``csv`` module reads it (a quoted field may then hold commas, ``"base,link"``, and
    doubled quotes)."""
    if '"' not in line:
        return line.split(",")
    return next(csv.reader([line], skipinitialspace=True))


def _unquote(field: str) -> str:
    """A CSV field without surrounding blanks and one pair of double quotes."""
    field = field.strip()
    if len(field) >= 2 and field[0] == field[-1] == '"':
        field = field[1:-1].strip()
    return field


CSV_HEADER = "t,x,y,z,qw,qx,qy,qz"


def write_csv(path: str | os.PathLike, poses: Poses) -> None:
    """Write poses as CSV with header ``t,x,y,z,qw,qx,qy,qz`` (scalar first), each number in the
    shortest form that reads back exactly, atomically (the file appears complete or not at
    all). :func:`read_csv` reads it back exactly.

    ``poses`` is a :class:`Poses` (or any object with ``times (n,)``, ``positions (n, 3)``
    and ``quaternions (n, 4)``; one motion's poses, no batch axes), written as float64.
    Non-finite values are written as ``nan``/``inf``, which :func:`read_csv` rejects.

    Raises:
        OSError: if the file cannot be created in its directory (missing directory, no
            permission).
        ValueError: if ``times``, ``positions`` and ``quaternions`` are not ``(n,)``,
            ``(n, 3)`` and ``(n, 4)`` with one n (naming the field), before any file is made.
    """
    times, pos, quat = _pose_arrays(poses)
    _write_table(path, CSV_HEADER, np.hstack([times[:, None], pos, quat]))


def _write_table(path, header: str | None, data: np.ndarray, separator: str = ",", stamps: list | None = None) -> None:
    """Write the float64 rows of ``data`` atomically, :data:`_CSV_CHUNK` rows at a time, each
    number as :func:`csv_rows` writes it, after ``header`` (a line, or None) and after the
    row's entry of ``stamps`` (integers, EuRoC's nanoseconds) if given."""
    with atomic_write(path, "w") as fh:
        if header is not None:
            fh.write(header + "\n")
        for start in range(0, len(data), _CSV_CHUNK):
            text = csv_rows(data[start : start + _CSV_CHUNK])
            if stamps is not None:
                text = "".join(f"{k},{row}\n" for k, row in zip(stamps[start : start + _CSV_CHUNK], text.splitlines()))
            fh.write(text if separator == "," else text.replace(",", separator))


def _pose_arrays(poses: Poses) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """float64 times (n,), positions (n, 3), quaternions (n, 4) of one motion's poses, their
    shapes checked (naming the field)."""
    times = np.asarray(poses.times, dtype=np.float64)
    pos = np.asarray(poses.positions, dtype=np.float64)
    quat = np.asarray(poses.quaternions, dtype=np.float64)
    n = times.shape[0] if times.ndim == 1 else -1
    for name, x, shape in (("times", times, (n,)), ("positions", pos, (n, 3)), ("quaternions", quat, (n, 4))):
        if x.shape != shape or n < 0:
            raise ValueError(f"poses.{name}: expected shape {shape if n >= 0 else '(n,)'} (one motion's poses), "
                             f"got {x.shape}")
    return times, pos, quat


def _pose_rows(poses: Poses) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """float64 times (n,), positions (n, 3), unit quaternions (n, 4) of one motion's poses,
    checked: same n, finite (a file the readers reject is never written)."""
    times, pos, quat = _pose_arrays(poses)
    for name, x in (("times", times), ("positions", pos), ("quaternions", quat)):
        bad = np.argwhere(~np.isfinite(x))
        if len(bad):
            raise ValueError(f"poses.{name}: not finite at index {tuple(int(i) for i in bad[0])}; "
                             "the file would not read back")
    norm = np.linalg.norm(quat, axis=-1, keepdims=True)
    if np.any(norm < ZERO_QUATERNION_NORM):
        first = int(np.argmax(norm[:, 0] < ZERO_QUATERNION_NORM))
        raise ValueError(f"poses.quaternions: zero quaternion at index {first}")
    return times, pos, quat


def matrices_from_quaternions(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` (w, x, y, z) of any
    non-zero norm, in float64 NumPy (the files' precision, whatever JAX's x64 setting)."""
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def write_tum(path: str | os.PathLike, poses: Poses) -> None:
    """Write poses as a TUM trajectory: ``timestamp tx ty tz qx qy qz qw`` (scalar last),
    each number in the shortest form that reads back exactly, atomically (the file appears
    complete or not at all). :func:`read_tum` reads it back bit for bit; evo and the TUM
    tools read it as it is.

    Raises:
        OSError: if the file cannot be created.
        ValueError: naming the field, if ``poses`` are not one motion's ``times (n,)``,
            ``positions (n, 3)``, ``quaternions (n, 4)``, or hold a NaN, inf or zero
            quaternion.
    """
    times, pos, quat = _pose_rows(poses)
    _write_table(path, "# timestamp tx ty tz qx qy qz qw", np.hstack([times[:, None], pos, quat[:, 1:], quat[:, :1]]),
                 separator=" ")


EUROC_HEADER = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"


NANOSECOND_AGREEMENT = 1e-6
"""How far (seconds) the ``nanoseconds`` given to :func:`write_euroc` may lie from
``poses.times``: float64 seconds resolve epoch times to ~240 ns; a larger gap means the
two do not belong together."""


def write_euroc(path: str | os.PathLike, poses: Poses, *, nanoseconds: ArrayLike | None = None) -> None:
    """Write poses as EuRoC ground truth CSV: ``timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y,
    q_z`` (scalar first), atomically.

    Timestamps are ``nanoseconds`` (integers ``(n,)``, e.g. from
    ``read_euroc(..., return_nanoseconds=True)``), written exactly; without them, the
    nearest integer nanoseconds to the exact value of each float64 time, which
    :func:`read_euroc` reads back bit for bit where the times are below about 9e6 s (where
    a float64 second resolves 1 ns; epoch times of ~1.4e9 s are resolved to ~240 ns by
    float64 seconds, so only ``nanoseconds`` keep a file's stamps through a read and a
    write).

    Raises:
        OSError: if the file cannot be created.
        ValueError: as :func:`write_tum`; if ``nanoseconds`` is not integers of shape
            ``(n,)``, or lies further than :data:`NANOSECOND_AGREEMENT` from ``poses.times``
            (naming the first such index).
    """
    from fractions import Fraction

    times, pos, quat = _pose_rows(poses)
    if nanoseconds is None:
        ns = [round(Fraction(t) * 1_000_000_000) for t in times.tolist()]
    else:
        given = np.asarray(nanoseconds)
        if given.size == 0 and given.shape == times.shape:
            given = given.astype(np.int64)  # [] for no poses
        if given.shape != times.shape or given.dtype.kind not in "iu":
            raise ValueError(f"nanoseconds: expected integers of shape {times.shape} (one per pose), got "
                             f"{given.dtype} {given.shape}")
        if given.dtype != np.uint64:
            given = given.astype(np.int64)  # no overflow in the check below for small integer types
        ns = given.tolist()
        whole = np.floor(times)  # seconds and their fractions apart: exact, for epoch times too
        off = np.abs((given // 1_000_000_000 - whole) + ((given % 1_000_000_000) * 1e-9 - (times - whole)))
        if np.any(off > NANOSECOND_AGREEMENT):
            i = int(np.argmax(off > NANOSECOND_AGREEMENT))
            raise ValueError(f"nanoseconds[{i}] = {ns[i]} is {off[i]:.3g} s from poses.times[{i}] = "
                             f"{float(times[i])!r}; expected the same times within {NANOSECOND_AGREEMENT:g} s")
    _write_table(path, EUROC_HEADER, np.hstack([pos, quat]), stamps=ns)


def write_kitti(path: str | os.PathLike, poses: Poses) -> None:
    """Write poses as a KITTI odometry pose file: 12 numbers a line, the row-major 3x4
    matrix [R | t], each number in the shortest form that reads back exactly, atomically.
    KITTI files have no times (:func:`read_kitti` takes them separately); the rotation
    matrices are those of the unit quaternions, which :func:`read_kitti` turns back into the
    same quaternions (sign w >= 0) to rounding.

    Raises:
        OSError: if the file cannot be created.
        ValueError: as :func:`write_tum`.
    """
    _, pos, quat = _pose_rows(poses)
    rot = matrices_from_quaternions(quat)
    _write_table(path, None, np.concatenate([rot, pos[:, :, None]], axis=-1).reshape(-1, 12), separator=" ")


_CSV_CHUNK = 1 << 16
"""Rows formatted at a time by :func:`write_csv` (a few MB of text)."""


def csv_rows(data: np.ndarray) -> str:
    """Rows of a float64 array ``(rows, k)`` as CSV lines, each number as ``repr`` writes
    it (the shortest text that reads back exactly): the compiled formatter where built and
    not switched off (``JAXMOTION_NATIVE=0``), else Python; the same text either way
    (tests/test_formats.py)."""
    if _host is not None and not switched_off():
        return _host.format_rows(np.ascontiguousarray(data, dtype=np.float64))
    return "".join(",".join(map(repr, row)) + "\n" for row in data.tolist())
