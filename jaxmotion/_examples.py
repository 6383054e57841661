"""Bundled examples: the paper's cube experiment and an excerpt of real motion capture."""

from __future__ import annotations

from importlib.resources import files

import numpy as np

from ._formats import Poses, read_tum

CUBE_VERTICES = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
"""Corners (8, 3) of the unit cube centred at the body origin; corner i has coordinates
(±0.5, ±0.5, ±0.5) with the bits of i choosing the signs (x slowest)."""

CUBE_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1])
"""The 12 edges of the cube as pairs of indices into :data:`CUBE_VERTICES`."""

CUBE_TOP_FACE = np.array([1, 3, 7, 5])
"""The corners of the face z = +0.5, in order around the face (Fig. 3 traces their paths)."""


def _axis_angle(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def cube_poses(figure: int = 2) -> Poses:
    """Seven poses of a unit cube, like the paper's experiments (which do not publish theirs).

    ``figure=2``: the centre on an arc rising slowly, the cube tumbling about an axis that
    turns with it; ``figure=3``: a screw motion up a helix with a rocking tilt. Both have
    all three pairs admissible with the default tangent estimates (the paper's set-up:
    Bessel tangents for the centre, estimated quaternion tangents). ``times`` are 0..6.
    """
    j = np.arange(7, dtype=np.float64)
    if figure == 2:
        centres = np.stack([3 * j, 4 * np.sin(j * np.pi / 6), 0.6 * j], axis=-1)
        quats = [_qmul(_axis_angle([0, 0, 1], 0.35 * k), _axis_angle([1, 0.3, 0], 0.45 * k)) for k in j]
    elif figure == 3:
        centres = np.stack([4 * np.cos(j * np.pi / 4), 4 * np.sin(j * np.pi / 4), 0.8 * j], axis=-1)
        quats = [_qmul(_axis_angle([0, 0, 1], np.pi / 4 * k), _axis_angle([1, 0, 0], 0.3 * np.sin(k))) for k in j]
    else:
        raise ValueError(f"figure: expected 2 or 3 (the paper's Figs. 2 and 3), got {figure!r}")
    return Poses(times=j, positions=centres, quaternions=np.array(quats))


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
