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


def read_tum(path: str | os.PathLike) -> Poses:
    """Read a TUM trajectory file: lines ``timestamp tx ty tz qx qy qz qw`` (scalar last).

    Lines starting with ``#`` and blank lines are skipped. Raises ``ValueError`` naming the
    file and line for a malformed line.
    """
    rows = []
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            fields = text.replace(",", " ").split()
            if len(fields) != 8:
                raise ValueError(f"{path}:{lineno}: expected 8 columns 'timestamp tx ty tz qx qy qz qw', "
                                 f"got {len(fields)}")
            try:
                rows.append([float(f) for f in fields])
            except ValueError:
                raise ValueError(f"{path}:{lineno}: expected numbers, got {text!r}") from None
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
