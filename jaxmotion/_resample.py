"""resample: the poses of a trajectory's motion at other timestamps (another file's, or a rate)."""

from __future__ import annotations

import numpy as np
from jaxtyping import ArrayLike, Float

from ._formats import Poses
from ._interpolate import interpolate
from ._retime import retime
from ._tune import tune as tune_motion

OUTSIDE = ("error", "drop", "hold")
"""What :func:`resample` does with a timestamp outside the trajectory's time span."""


def resample(
    positions: Float[ArrayLike, "n 3"],
    quaternions: Float[ArrayLike, "n 4"],
    times: Float[ArrayLike, " n"],
    at: Float[ArrayLike, " k"],
    *,
    tune: bool = True,
    outside: str = "error",
) -> Poses:
    """The poses of the motion through timestamped poses, at other timestamps.

    The motion is the one the library gives for the data: ``retime(tune(positions,
    quaternions, times=times), times)`` (``tune=False``: ``interpolate`` instead of ``tune``),
    C1 in time through every pose; it is evaluated at ``at``.

    - ``positions (n, 3)``, ``quaternions (n, 4)`` scalar first (w, x, y, z), ``times (n,)``
      strictly increasing (seconds); n odd and at least 3 (one motion, no batch axes).
    - ``at (k,)``: the timestamps wanted, in the unit of ``times``.
    - ``outside``: what to do with a timestamp outside [times[0], times[-1]]: ``"error"``
      (the default: a ``ValueError`` naming the first such timestamp), ``"drop"`` (leave it
      out of the result) or ``"hold"`` (the pose at the nearer end).

    Returns :class:`Poses` ``(times (k',), positions (k', 3), quaternions (k', 4))`` as float64
    NumPy arrays (k' = k less the dropped timestamps), unit quaternions scalar first.

    Raises:
        ValueError: if ``outside`` is not one of ``"error"``, ``"drop"``, ``"hold"``; if
            ``at`` is not a 1-D array of finite numbers; if ``times`` is not ``(n,)`` with n
            the number of positions (n >= 3); with ``outside="error"``, naming the
            first timestamp of ``at`` outside the span; and what :func:`jaxmotion.tune` /
            :func:`jaxmotion.retime` raise for the data.
    """
    if outside not in OUTSIDE:
        raise ValueError(f"outside: expected one of {', '.join(map(repr, OUTSIDE))}, got {outside!r}")
    try:
        at = np.asarray(at, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"at: expected an array of timestamps, got {at!r:.80}") from None
    if at.ndim != 1:
        raise ValueError(f"at: expected timestamps of shape (k,), got shape {at.shape}")
    bad = np.flatnonzero(~np.isfinite(at))
    if bad.size:
        raise ValueError(f"at[{int(bad[0])}]: expected a finite timestamp, got {at[bad[0]]}")
    span = np.asarray(times, dtype=np.float64)
    n = np.shape(positions)[-2] if np.ndim(positions) >= 2 else -1
    if span.ndim != 1 or span.shape[0] != n or n < 3:
        raise ValueError(f"times: expected the timestamps of one motion, shape (n,) with n = len(positions) >= 3, "
                         f"got shape {span.shape} for positions of shape {np.shape(positions)}")
    first, last = float(span[0]), float(span[-1])
    out = np.flatnonzero((at < first) | (at > last))
    if out.size and outside == "error":
        i = int(out[0])
        raise ValueError(f"at[{i}] = {at[i]!r} is outside the trajectory's time span [{first!r}, {last!r}] "
                         f"({out.size} timestamps in all); pass outside='drop' or 'hold'")
    if outside == "drop":
        at = np.delete(at, out)
    query = np.clip(at, first, last)
    build = tune_motion(positions, quaternions, times=span) if tune else interpolate(positions, quaternions)
    timed = retime(build, span)
    position, quaternion = timed.pose(query)
    return Poses(times=at, positions=np.asarray(position, np.float64), quaternions=np.asarray(quaternion, np.float64))
