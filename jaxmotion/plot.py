"""Plots of motions (matplotlib, the ``plot`` extra: ``pip install "jaxmotion[plot]"``).

Every function draws on a given axes and returns what it drew, so figures compose.
3-D functions need ``projection="3d"`` axes. Parameters t are knot parameters in [0, 2m].
Each takes one motion (no batch axes; index a batch first, e.g.
``jax.tree.map(lambda x: x[0], motion)``) and raises ``ValueError`` for a batched one.
Importing the module raises ``ImportError`` without matplotlib.
"""

from __future__ import annotations

import numpy as np

try:
    import matplotlib.collections as mcoll
    from mpl_toolkits.mplot3d.art3d import Line3DCollection
except ImportError as err:  # pragma: no cover - exercised only without matplotlib
    raise ImportError("jaxmotion.plot needs matplotlib: pip install 'jaxmotion[plot]'") from err

from ._examples import CUBE_EDGES, CUBE_VERTICES
from ._motion import Motion
from ._status import PairStatus
from ._validate import check_motion

ADMISSIBLE_COLOR = "tab:green"
INADMISSIBLE_COLOR = "tab:red"


def _single(motion: Motion) -> None:
    check_motion(motion)
    if motion.batch_shape:
        raise ValueError(f"motion: expected one motion (no batch axes), got batch shape {motion.batch_shape}; "
                         "index it first, e.g. jax.tree.map(lambda x: x[0], motion)")


def _fit_box(ax, points: np.ndarray) -> None:
    """Equal scaling on 3-D axes around ``points (..., 3)``."""
    pts = points.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, max((hi - lo).max() / 2, 1e-12)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


__all__ = ["plot_bodies", "plot_point_paths", "plot_admissibility", "plot_status", "plot_speeds"]


def plot_bodies(ax, motion: Motion, t, vertices=CUBE_VERTICES, edges=CUBE_EDGES, *, cmap="viridis", **kwargs):
    """Wireframes of the body ``vertices (V, 3)`` (body coordinates) and ``edges (E, 2)``
    (integer vertex indices; default: the unit cube) at the knot parameters ``t (k,)`` (or
    a scalar), on 3-D axes, coloured with ``cmap`` from first to last instant; other
    keyword arguments go to the ``Line3DCollection``, which is returned.

    Raises:
        ValueError: if ``motion`` has batch axes.
    """
    _single(motion)
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    corners = np.asarray(motion.points(t, np.asarray(vertices)))  # (k, V, 3)
    edges = np.asarray(edges)
    segments = corners[:, edges].reshape(-1, 2, 3)
    colors = np.repeat(_colors(cmap, len(t)), len(edges), axis=0)
    lines = Line3DCollection(segments, colors=colors, **({"linewidths": 1.0} | kwargs))
    ax.add_collection3d(lines)
    _fit_box(ax, corners)
    return lines


def plot_point_paths(ax, motion: Motion, body_points, *, samples: int = 400, **kwargs):
    """Trajectories p(t) = v(t) + R(t) p̂ of ``body_points (P, 3)`` (body coordinates) over
    the whole motion, sampled at ``samples`` knot parameters in [0, 2m] (3-D axes); other
    keyword arguments go to ``ax.plot``. Returns the list of P lines.

    Raises:
        ValueError: if ``motion`` has batch axes.
    """
    _single(motion)
    t = np.linspace(0.0, motion.num_segments, samples)
    paths = np.asarray(motion.points(t, np.asarray(body_points, dtype=np.float64)))  # (samples, P, 3)
    lines = [ax.plot(paths[:, i, 0], paths[:, i, 1], paths[:, i, 2], **kwargs)[0] for i in range(paths.shape[1])]
    return lines


def plot_admissibility(ax, motion: Motion, *, samples_per_segment: int = 16, poses=None, **kwargs):
    """Path of the origin coloured by its pair: green admissible, red not (3-D axes, or the
    x-y projection on 2-D axes). ``poses`` (positions (n, 3)) are marked if given, and the
    view is then fitted to them (inadmissible pairs can swing far out). Each segment is
    drawn with ``samples_per_segment`` pieces; other keyword arguments go to the line
    collection (``LineCollection`` on 2-D axes, ``Line3DCollection`` on 3-D ones), which is
    returned.

    Raises:
        ValueError: if ``motion`` has batch axes.
    """
    _single(motion)
    segs = motion.num_segments
    t = np.linspace(0.0, segs, segs * samples_per_segment + 1)
    v = np.asarray(motion.position(t))
    pair = np.minimum((t[:-1] + t[1:]) / 2 // 2, motion.num_pairs - 1).astype(int)
    ok = np.asarray(motion.admissible)[pair]
    colors = np.where(ok, ADMISSIBLE_COLOR, INADMISSIBLE_COLOR)
    three_d = getattr(ax, "name", "") == "3d"
    pieces = np.stack([v[:-1], v[1:]], axis=1)
    if three_d:
        lines = Line3DCollection(pieces, colors=colors, **({"linewidths": 1.5} | kwargs))
        ax.add_collection3d(lines)
        _fit_box(ax, v if poses is None else np.asarray(poses))
    else:
        lines = mcoll.LineCollection(pieces[..., :2], colors=colors, **({"linewidths": 1.5} | kwargs))
        ax.add_collection(lines)
        box = v if poses is None else np.asarray(poses)
        pad = 0.05 * np.ptp(box[:, :2], axis=0).max()
        ax.set_xlim(box[:, 0].min() - pad, box[:, 0].max() + pad)
        ax.set_ylim(box[:, 1].min() - pad, box[:, 1].max() + pad)
        ax.set_aspect("equal", adjustable="datalim")
    if poses is not None:
        p = np.asarray(poses)
        ax.plot(*(p.T if three_d else p[:, :2].T), "k.", markersize=3)
    n_ok = int(np.asarray(motion.admissible).sum())
    ax.set_title(f"admissible pairs: {n_ok} of {motion.num_pairs}")
    return lines


def plot_status(ax, motion: Motion):
    """One bar per pair over its knot-parameter range [2k, 2k+2] (2-D axes), coloured by
    admissibility and titled with the counts of each :class:`jaxmotion.PairStatus`.
    Returns the bar container.

    Raises:
        ValueError: if ``motion`` has batch axes.
    """
    _single(motion)
    status = np.asarray(motion.status)
    ok = np.asarray(motion.admissible)
    bars = ax.bar(2 * np.arange(status.size) + 1, np.ones(status.size), width=2.0,
                  color=np.where(ok, ADMISSIBLE_COLOR, INADMISSIBLE_COLOR), linewidth=0)
    counts = ", ".join(f"{PairStatus(c).name} {int((status == c).sum())}" for c in np.unique(status))
    ax.set_yticks([])
    ax.set_xlim(0, motion.num_segments)
    ax.set_xlabel("knot parameter t")
    ax.set_title(counts, fontsize="small")
    return bars


def plot_speeds(ax, motion, *, samples: int = 1000, times=None):
    """Speed |v'| and angular speed |ω| against t (per unit of the knot parameter), or
    against time when ``times (n,)`` of the poses are given (knot j at times[j], piecewise
    linear map: velocities jump at the knots; derivatives per second), or against time for
    a :class:`jaxmotion.TimedMotion` (C1 in time; ``times`` is then not used), sampled at
    ``samples`` instants, on 2-D axes. Angular speed in radians per unit. Returns the two
    lines ``(speed, angular speed)``.

    Raises:
        TypeError: if ``motion`` is neither a :class:`jaxmotion.Motion` nor a
            :class:`jaxmotion.TimedMotion`.
        ValueError: if ``motion`` (or the motion of a TimedMotion) has batch axes, or
            ``times`` is not ``(n,)`` for its n = 2m+1 poses.
    """
    from ._retime import TimedMotion

    if isinstance(motion, TimedMotion):
        _single(motion.motion)
        tau = np.linspace(float(motion.times[0]), float(motion.times[-1]), samples)
        x = tau - tau[0]
        speed = np.linalg.norm(np.asarray(motion.velocity(tau)), axis=-1)
        omega = np.linalg.norm(np.asarray(motion.angular_velocity(tau)), axis=-1)
        unit, timed = "per second, C1 in time", True
    else:
        _single(motion)
        t = np.linspace(0.0, motion.num_segments, samples)
        speed = np.linalg.norm(np.asarray(motion.velocity(t)), axis=-1)
        omega = np.linalg.norm(np.asarray(motion.angular_velocity(t)), axis=-1)
        x, unit, timed = t, "per unit t", times is not None
        if times is not None:
            times = np.asarray(times, dtype=np.float64)
            if times.shape != (motion.num_segments + 1,):
                raise ValueError(f"times: expected the {motion.num_segments + 1} timestamps of the poses, shape "
                                 f"({motion.num_segments + 1},), got shape {times.shape}")
            knots = np.arange(times.size)
            x = np.interp(t, knots, times - times[0])
            dt = np.diff(times)[np.minimum(t.astype(int), times.size - 2)]
            speed, omega, unit = speed / dt, omega / dt, "per second"
    (a,) = ax.plot(x, speed, label=f"speed |v'| ({unit})")
    (b,) = ax.plot(x, omega, label=f"angular speed |ω| (rad, {unit})")
    ax.set_xlabel("time since first pose [s]" if timed else "knot parameter t")
    ax.legend(fontsize="small")
    return a, b


def _colors(cmap: str, k: int) -> np.ndarray:
    import matplotlib

    return matplotlib.colormaps[cmap](np.linspace(0.0, 1.0, max(k, 1)))
