"""Per-pair outcome codes of the rotation step."""

from __future__ import annotations

import enum

import numpy as np


class PairStatus(enum.IntEnum):
    """Why a pair (three consecutive poses 2k, 2k+1, 2k+2) is or is not admissible.

    An ``enum.IntEnum``: ``Motion.status`` holds these codes as int8, one per pair
    (``(*batch, m)``), so ``motion.status == PairStatus.OK`` compares arrays.

    Codes 0-3 are admissible (all of ρ1, σ0, σ2, λ1 in [1e-3, 1e3], so the motion moves
    at every knot); codes >= 4 are not, and the pair still carries a finite motion through
    its poses (except for ``NONFINITE_INPUT``, where the data themselves are missing).
    """

    OK = 0
    """Generic data, solved by Cramer's rule on the 3x3 system of the subspace S (the paper's (12))."""
    FIXED_AXIS = 1
    """Rotation about one fixed axis (quaternions in a 2-plane): closed form with ρ1 = 1."""
    CONSTANT_ORIENTATION = 2
    """No rotation and zero quaternion tangents: q is constant, σ = λ = ρ1 = 1."""
    POSES_IN_SUBSPACE = 3
    """Q0, Q1, Q2 all lie in the 3-space S spanned by u0, Q2-Q0, u2: ρ1 = 1 chosen."""
    NONFINITE_INPUT = 4
    """A pose or a tangent of the pair is NaN/inf, or a quaternion is zero (norm below
    ``ZERO_QUATERNION_NORM`` = 1e-6). Its control points may be NaN."""
    DEGENERATE_SUBSPACE = 5
    """The system (12) is singular and no closed form applies (e.g. a zero tangent u,
    Q1 parallel to S so that ρ1 is infinite, or D2 = 0 so that λ1 = 0 and σ0 is infinite).
    The pair carries the C0 fallback ρ1 = σ0 = σ2 = λ1 = 1 (not G1 at its knots)."""
    RHO_NONPOSITIVE = 6
    """ρ1 <= 0: the middle quaternion would have to be flipped."""
    LAMBDA_NONPOSITIVE = 7
    """λ1 <= 0: the quaternion curve has a cusp at the middle pose."""
    SIGMA_NONPOSITIVE = 8
    """σ0 <= 0 or σ2 <= 0: a tangent u (and t) would be traversed backwards."""
    PADDING = 9
    """Not a pair of the motion: padding past its length in a ragged batch (``tune(...,
    lengths=...)``); its values are placeholders."""
    REPEATED_POSE = 10
    """Two consecutive poses of the pair are the same pose (equal positions, quaternions
    equal up to sign within 4 eps): the motion would have to stop there. Remove repeats
    (:func:`jaxmotion.repeated_poses`); the pair carries a finite motion through its poses."""
    PARAMETER_OUT_OF_RANGE = 11
    """ρ1, σ0, σ2 and λ1 are positive but one lies outside [1e-3, 1e3]: the motion would
    all but stop (or race) at a knot, and its G1 factors there carry too few digits to be
    trusted. Tuning repairs most such pairs, not all (slow, quantised data can keep a
    parameter far out of range)."""


ADMISSIBLE_MAX = PairStatus.POSES_IN_SUBSPACE

PARAMETER_RANGE = (1e-3, 1e3)
"""An admissible pair has ρ1, σ0, σ2 and λ1 in this closed range (with derivative data per
unit of the knot parameter, as the estimators give it, they are near 1 on smooth data)."""


def describe_status(status) -> list[str]:
    """Names of the codes in an integer status array (any shape, e.g. ``motion.status``),
    flattened in C order, for reports: a list of ``status.size`` strings such as ``"OK"``.

    Raises:
        ValueError: if an entry is not a :class:`PairStatus` code (0-11), e.g. a fraction or
            a value out of range, naming the first such entry and its index.
    """
    codes = np.asarray(status)
    flat = codes.ravel()
    names = []
    for i, s in enumerate(flat.tolist()):
        try:
            if isinstance(s, bool):
                code = None
            else:
                code = PairStatus(s) if isinstance(s, int) else PairStatus(int(s)) if float(s).is_integer() else None
        except (TypeError, ValueError):
            code = None
        if code is None:
            index = tuple(int(k) for k in np.unravel_index(i, codes.shape)) if codes.ndim else ()
            raise ValueError(f"status: entry {s!r} at index {index} is not a PairStatus code "
                             f"(integers {min(PairStatus)}-{max(PairStatus)})")
        names.append(code.name)
    return names
