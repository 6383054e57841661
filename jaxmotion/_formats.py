"""Pose files. Readers return scalar-first quaternions; conversions are explicit."""

from __future__ import annotations

import os
from importlib.resources import files
from typing import NamedTuple

import numpy as np


class Poses(NamedTuple):
    """Timestamped poses: ``times (n,)`` seconds, ``positions (n, 3)``, ``quaternions (n, 4)``
    scalar first (w, x, y, z)."""

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray


def _data_lines(path: str | os.PathLike):
    """(line number, stripped text) of the lines that are neither blank nor ``#`` comments."""
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            text = line.strip()
            if text and not text.startswith("#"):
                yield lineno, text


def read_tum(path: str | os.PathLike) -> Poses:
    """Read a TUM trajectory file: lines ``timestamp tx ty tz qx qy qz qw`` (scalar last).

    Lines starting with ``#`` and blank lines are skipped. Raises ``ValueError`` naming the
    file and line for a malformed line.
    """
    rows = []
    for lineno, text in _data_lines(path):
        fields = text.replace(",", " ").split()
        if len(fields) != 8:
            raise ValueError(f"{path}:{lineno}: expected 8 columns 'timestamp tx ty tz qx qy qz qw', got {len(fields)}")
        rows.append(_numbers(path, lineno, fields, text))
    data = np.asarray(rows, dtype=np.float64).reshape(-1, 8)
    xyzw = data[:, 4:8]
    return Poses(times=data[:, 0], positions=data[:, 1:4], quaternions=np.roll(xyzw, 1, axis=-1))


def example_path() -> str:
    """Path of the bundled TUM freiburg1_xyz ground truth (CC BY 4.0, see the file header)."""
    return str(files("jaxmotion") / "data" / "tum_freiburg1_xyz.txt")


def load_example(stride: int = 1) -> Poses:
    """The bundled TUM trajectory, every ``stride``-th pose, trimmed to an odd count."""
    poses = read_tum(example_path())
    sel = slice(None, None, stride)
    t, p, q = poses.times[sel], poses.positions[sel], poses.quaternions[sel]
    n = len(t) - (1 - len(t) % 2)
    return Poses(t[:n], p[:n], q[:n])


def _numbers(path, lineno: int, fields: list[str], text: str) -> list[float]:
    try:
        return [float(f) for f in fields]
    except ValueError:
        raise ValueError(f"{path}:{lineno}: expected numbers, got {text!r}") from None


def read_euroc(path: str | os.PathLike) -> Poses:
    """Read EuRoC ground truth CSV: ``timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z, ...``.

    Timestamps in nanoseconds (returned in seconds), quaternions scalar first as in the file;
    extra columns (velocities, biases) are ignored; ``#`` lines (the header) are skipped.
    """
    rows = []
    for lineno, text in _data_lines(path):
        fields = [f.strip() for f in text.split(",")]
        if len(fields) < 8:
            raise ValueError(f"{path}:{lineno}: expected at least 8 comma-separated columns "
                             f"'timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z', got {len(fields)}")
        rows.append(_numbers(path, lineno, fields[:8], text))
    data = np.asarray(rows, dtype=np.float64).reshape(-1, 8)
    return Poses(times=data[:, 0] * 1e-9, positions=data[:, 1:4], quaternions=data[:, 4:8])


_SCALAR_FIRST = ("x", "y", "z", "qw", "qx", "qy", "qz")
_SCALAR_LAST = ("x", "y", "z", "qx", "qy", "qz", "qw")
_TIME_NAMES = ("t", "time", "timestamp")


def read_csv(path: str | os.PathLike) -> Poses:
    """Read a CSV file whose first line names its columns: ``x,y,z`` and ``qw,qx,qy,qz`` (any
    order, so scalar-first and scalar-last files both work), optionally a time column ``t``,
    ``time`` or ``timestamp`` (seconds; else times are 0, 1, 2, ...). Other columns are ignored."""
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    if not lines or not lines[0].strip():
        raise ValueError(f"{path}:1: expected a header naming the columns, e.g. 'x,y,z,qw,qx,qy,qz'")
    names = [c.strip().lower() for c in lines[0].lstrip("#").split(",")]
    missing = [c for c in _SCALAR_FIRST if c not in names]
    if missing:
        raise ValueError(f"{path}:1: header {lines[0]!r} lacks column(s) {', '.join(missing)}; "
                         f"expected 'x,y,z,qw,qx,qy,qz' or 'x,y,z,qx,qy,qz,qw' (optionally a time column)")
    cols = [names.index(c) for c in _SCALAR_FIRST]
    tcol = next((names.index(c) for c in _TIME_NAMES if c in names), None)
    rows, times = [], []
    for lineno, line in enumerate(lines[1:], start=2):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = [f.strip() for f in text.split(",")]
        if len(fields) != len(names):
            raise ValueError(f"{path}:{lineno}: expected {len(names)} columns as in the header, got {len(fields)}")
        vals = _numbers(path, lineno, fields, text)
        rows.append([vals[c] for c in cols])
        times.append(vals[tcol] if tcol is not None else float(len(times)))
    data = np.asarray(rows, dtype=np.float64).reshape(-1, 7)
    return Poses(times=np.asarray(times, dtype=np.float64), positions=data[:, :3], quaternions=data[:, 3:])
