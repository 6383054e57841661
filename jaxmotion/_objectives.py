"""Objectives for tuning the free tangent data, as residual vectors.

Every objective is a small immutable object whose call returns a 1-D residual vector; the
value it names is the weighted sum of squares ``weight * sum(residuals**2)``. They compose
by concatenation, so least-squares solvers (``optx.LevenbergMarquardt``) and minimisers
(``optx.BFGS``, which minimise the sum of squares) both apply.

Smoothness is measured on the 12-D image X = (v, L vec R) of the motion, i.e. with the
metric ⟨X, X⟩ = |v|^2 + tr(R J R^T), J = L^2 I (docs/theory.md, §9): ``L``
(``length_scale``) is the size of the body whose points should move smoothly, in the units
of the positions. Integrals use Gauss–Legendre quadrature on every segment (``nodes``
points, default 4: exact for polynomial integrands of degree 7; the integrands here are
polynomial up to the variation of |q|^2, and on the TUM data 4 and 8 points gave tuned
motions equal to 1e-11).
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from . import _bernstein as bz
from ._motion import Motion, _angular_velocity
from ._quaternion import rotation_matrix


class TuningState(eqx.Module):
    """What an objective sees: the motion built from the current tangent data, that data,
    and the reference (initial) estimates, for one motion or window of m pairs, n = 2m+1
    poses. Unbatched (:func:`jaxmotion.tune` vmaps over windows and motions); every float
    in the motion's dtype; derivatives per unit of the knot parameter.

    - ``motion``: the unbatched :class:`Motion` of the window;
    - ``quaternions (n, 4)``: its poses' quaternions, unit, sign-aligned, scalar first;
    - ``tangents (n, 3)``: t_j at every pose; ``quat_tangents (m+1, 4)``: u_j at the even
      poses (in the aligned quaternions' convention);
    - ``tangents_reference (n, 3)``, ``quat_tangents_reference (m+1, 4)``: the initial
      estimates (or the data the caller fixed);
    - ``tangent_scale``, ``quat_tangent_scale`` (scalars): typical magnitudes of the
      estimates (median norms), for dimensionless residuals;
    - ``pair_mask (m,)`` bool: pairs that count (False for padding past a window's or a
      ragged motion's end).
    """

    motion: Motion
    quaternions: Float[Array, "n 4"]
    tangents: Float[Array, "n 3"]
    quat_tangents: Float[Array, "m+1 4"]
    tangents_reference: Float[Array, "n 3"]
    quat_tangents_reference: Float[Array, "m+1 4"]
    tangent_scale: Float[Array, ""]
    quat_tangent_scale: Float[Array, ""]
    pair_mask: Bool[Array, " m"]

    @property
    def segment_mask(self) -> Bool[Array, " 2m"]:
        """``(2m,)`` bool: segments of counted pairs."""
        return jnp.repeat(self.pair_mask, 2)

    @property
    def pose_mask(self) -> Bool[Array, " n"]:
        """``(n,)`` bool: poses of counted pairs."""
        seg = self.segment_mask
        return jnp.concatenate([seg[:1], seg]) | jnp.concatenate([seg, seg[-1:]])

    @property
    def even_mask(self) -> Bool[Array, " m+1"]:
        """``(m+1,)`` bool: even poses (those of ``quat_tangents``) of counted pairs."""
        return self.pose_mask[::2]


class Objective(eqx.Module):
    """Base class: ``objective(state) -> residuals (k,)``; value = weight * |residuals|^2.

    A subclass is an equinox module with a float field ``weight`` and a class variable
    ``normalised``, and implements :meth:`residuals`: a 1-D array ``(k,)`` in the state's
    dtype, k fixed by the window's shape, zero for the pairs masked out by
    ``state.pair_mask``, traceable (it is differentiated inside :func:`jaxmotion.tune`).
    ``normalised = True`` (smoothness energies) makes :func:`jaxmotion.tune` divide the
    objective by its value at the start of tuning, so that weights are relative. Declare
    which tangents each residual depends on with :meth:`support`: the jacobian then takes
    a few coloured products instead of one per unknown.
    """

    weight: eqx.AbstractVar[float]
    normalised: eqx.AbstractClassVar[bool]

    @abc.abstractmethod
    def residuals(self, state: TuningState) -> Float[Array, " k"]:
        """Unweighted residuals ``(k,)`` of ``state`` (a :class:`TuningState`)."""

    def support(self, m: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Which poses' tangent data each residual depends on, for a window of ``m`` pairs:
        ``(first, last)``, two integer arrays ``(k,)`` of pose indices (0 to 2m), residual i
        depending only on the tangents at poses ``first[i]`` to ``last[i]``. Or ``None``
        (the default): any residual may depend on any tangent.

        :func:`jaxmotion.tune` builds the solver's jacobian from coloured
        jacobian-vector products: with supports of one pair (poses 2p to 2p+2) or two
        neighbouring pairs, 2 or 3 products per unknown of a pose (8 to 30 in all, whatever
        the window size), instead of one per unknown (44 to 107 for windows of 10 pairs).
        With ``None`` it computes the dense jacobian, right for any objective. A support
        declared too small gives a wrong jacobian.
        """
        return None

    def __call__(self, state: TuningState) -> Float[Array, " k"]:
        return jnp.sqrt(self.weight) * self.residuals(state)

    def value(self, state: TuningState) -> Float[Array, ""]:
        """The objective's value, ``weight * sum(residuals**2)``: a scalar in the state's dtype."""
        r = self(state)
        return jnp.sum(r * r)


def _segment_image(qc: Array, wc: Array, s: Array, length_scale: float) -> Array:
    q = bz.evaluate(qc, s)
    v = bz.evaluate(wc, s) / jnp.sum(q * q, axis=-1, keepdims=True)
    rot = rotation_matrix(q).reshape(q.shape[:-1] + (9,))
    return jnp.concatenate([v, length_scale * rot], axis=-1)


def image_jets(motion: Motion, s: Float[Array, " k"], length_scale: float) -> tuple[Array, Array, Array]:
    """(X, X', X'') of the 12-D image on every segment at local parameters ``s``:
    three arrays ``(2m, k, 12)``, X with its positions relative to the segment's origin
    (``Motion.origins``; the derivatives are the image's). ``motion`` must be unbatched."""

    def one(qc: Array, wc: Array, si: Array) -> tuple[Array, Array, Array]:
        f = lambda x: _segment_image(qc, wc, x, length_scale)  # noqa: E731
        df = lambda x: jax.jvp(f, (x,), (jnp.ones_like(x),))[1]  # noqa: E731
        x, dx = jax.jvp(f, (si,), (jnp.ones_like(si),))
        return x, dx, jax.jvp(df, (si,), (jnp.ones_like(si),))[1]

    over_s = jax.vmap(one, in_axes=(None, None, 0))
    return jax.vmap(over_s, in_axes=(0, 0, None))(motion.quat_control, motion.numerator_control, s)


def _per_pair(m: int, each: int, groups_per_pair: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The support of residuals laid out as (m · groups_per_pair, each): pair by pair."""
    first = np.repeat(2 * (np.arange(m * groups_per_pair) // groups_per_pair), each)
    return first, first + 2


def _quadrature(dtype, nodes: int) -> tuple[Array, Array]:
    x, w = np.polynomial.legendre.leggauss(nodes)
    return jnp.asarray(0.5 * (x + 1.0), dtype), jnp.asarray(0.5 * w, dtype)


def _integral_residuals(values: Array, weights: Array, state: TuningState) -> Array:
    """Residuals whose squares sum to the quadrature of |values|^2 over the counted segments;
    ``values (2m, nodes, d)`` at the nodes, ``weights (nodes,)``."""
    r = values * jnp.sqrt(weights)[None, :, None]
    return jnp.where(state.segment_mask[:, None, None], r, 0.0).reshape(-1)


class AccelerationEnergy(Objective):
    """E1 = Σ_segments ∫ |X''|^2 dt: acceleration energy of the points of a body of size
    ``length_scale`` (E1 of docs/theory.md, §9, with J = L^2 I). Depends on the parametrisation.

    Fields: ``weight`` (default 1, normalised), ``length_scale`` L (in the positions' unit,
    default 1), ``nodes`` (Gauss–Legendre points per segment, static, default 4).
    Residuals: ``(2m · nodes · 12,)`` for a window of m pairs.
    """

    normalised: ClassVar[bool] = True
    weight: float = 1.0
    length_scale: float = 1.0
    nodes: int = eqx.field(static=True, default=4)

    def support(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        return _per_pair(m, self.nodes * 12, 2)

    def residuals(self, state: TuningState) -> Array:
        nodes, weights = _quadrature(state.tangents.dtype, self.nodes)
        _, _, ddx = image_jets(state.motion, nodes, self.length_scale)
        return _integral_residuals(ddx, weights, state)


class AngularAcceleration(Objective):
    """Σ_segments ∫ |ω'|^2 dt, ω the angular velocity (world frame, per unit knot parameter).

    Fields: ``weight`` (default 1, normalised), ``nodes`` (Gauss–Legendre points per
    segment, static, default 4). Residuals: ``(2m · nodes · 3,)`` for a window of m pairs.
    """

    normalised: ClassVar[bool] = True
    weight: float = 1.0
    nodes: int = eqx.field(static=True, default=4)

    def support(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        return _per_pair(m, self.nodes * 3, 2)

    def residuals(self, state: TuningState) -> Array:
        nodes, weights = _quadrature(state.tangents.dtype, self.nodes)

        def omega(qc: Array, s: Array) -> Array:
            return _angular_velocity(bz.evaluate(qc, s), bz.evaluate(bz.derivative(qc), s))

        def domega(qc: Array, s: Array) -> Array:
            return jax.jvp(lambda x: omega(qc, x), (s,), (jnp.ones_like(s),))[1]

        d = jax.vmap(jax.vmap(domega, in_axes=(None, 0)), in_axes=(0, None))(state.motion.quat_control, nodes)
        return _integral_residuals(d, weights, state)


class G2Defect(Objective):
    """J2 = Σ_knots |K(j+) - K(j-)|^2, K = (X'' - ⟨X'', T⟩ T) / |X'|^2 the curvature vector of
    the 12-D image (T = X'/|X'|), over the interior knots of counted pairs.

    Fields: ``weight`` (default 1, normalised), ``length_scale`` L (default 1, as for
    :class:`AccelerationEnergy`). Residuals: ``((2m - 1) · 12,)`` for a window of m pairs.
    """

    normalised: ClassVar[bool] = True
    weight: float = 1.0
    length_scale: float = 1.0

    def support(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        knot = np.arange(1, 2 * m)  # between segments knot-1 and knot: pairs (knot-1)//2 and knot//2
        return np.repeat(2 * ((knot - 1) // 2), 12), np.repeat(2 * (knot // 2) + 2, 12)

    def residuals(self, state: TuningState) -> Array:
        dtype = state.tangents.dtype
        ends = jnp.asarray([0.0, 1.0], dtype)
        _, dx, ddx = image_jets(state.motion, ends, self.length_scale)
        sq = jnp.sum(dx * dx, axis=-1, keepdims=True)
        ok = sq > 0
        sq = jnp.where(ok, sq, 1.0)
        k = jnp.where(ok, (ddx - jnp.sum(ddx * dx, axis=-1, keepdims=True) * dx / sq) / sq, 0.0)
        jump = k[1:, 0] - k[:-1, 1]  # (2m-1, 12): right limit minus left limit at knots 1..2m-1
        seg = state.segment_mask
        return jnp.where((seg[1:] & seg[:-1])[:, None], jump, 0.0).reshape(-1)


def _barrier_residual(x: Array, margin: float) -> Array:
    """(x - 1)/sqrt(x): zero at 1, squared it grows like 1/x as x -> 0+ and like x for large x.
    Continued linearly (with its slope at ``margin``) below ``margin``, so it stays finite
    with a finite gradient everywhere (values ~ -1/sqrt(margin) and below outside)."""
    xm = jnp.maximum(x, margin)
    inside = (xm - 1.0) / jnp.sqrt(xm)
    slope = (margin + 1.0) / (2.0 * margin**1.5)
    outside = (margin - 1.0) / margin**0.5 + slope * (x - margin)
    return jnp.where(x >= margin, inside, outside)


class AdmissibilityBarrier(Objective):
    """Keeps every pair admissible once it is: a barrier on ρ1, σ0, σ2, λ1 > 0 of each
    counted pair, ``(x - 1)/sqrt(x)`` per parameter (squared: ~1/x near the boundary; it also
    pulls the parameters towards 1, where the pieces are evenly parametrised).

    Fields: ``weight`` (default 1e-2, not normalised), ``margin`` (default 1e-4: below it
    the residual is continued linearly, so it stays finite). Residuals: ``(4m,)``.
    """

    normalised: ClassVar[bool] = False
    weight: float = 1e-2
    margin: float = 1e-4

    def support(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        return _per_pair(m, 4)

    def residuals(self, state: TuningState) -> Array:
        mo = state.motion
        x = jnp.stack([mo.rho1, mo.sigma0, mo.sigma2, mo.lam1], axis=-1)
        r = _barrier_residual(x, self.margin)
        return jnp.where(state.pair_mask[:, None], r, 0.0).reshape(-1)


class TangentCloseness(Objective):
    """Closeness to the initial estimates: |t - t̂|^2 / s_t^2 + |P(u - û)|^2 / s_u^2 +
    ``radial`` |Q·(u - û)|^2 / s_u^2 (P removes the component along Q, which does not change
    the kinematic tangent), with s_t, s_u typical magnitudes of the estimates.

    Fields: ``weight`` (default 1e-2, not normalised), ``radial`` (default 1e-2).
    Residuals: ``(3n + 5(m+1),)`` for a window of m pairs, n = 2m+1.
    """

    normalised: ClassVar[bool] = False
    weight: float = 1e-2
    radial: float = 1e-2

    def support(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        even = 2 * np.arange(m + 1)
        poses = np.concatenate([np.repeat(np.arange(2 * m + 1), 3), np.repeat(even, 4), even])
        return poses, poses

    def residuals(self, state: TuningState) -> Array:
        dt = (state.tangents - state.tangents_reference) / state.tangent_scale
        du = (state.quat_tangents - state.quat_tangents_reference) / state.quat_tangent_scale
        q = state.quaternions[::2]
        along = jnp.sum(du * q, axis=-1, keepdims=True)
        perp = du - along * q
        dt = jnp.where(state.pose_mask[:, None], dt, 0.0)
        keep = state.even_mask[:, None]
        perp, along = jnp.where(keep, perp, 0.0), jnp.where(keep, along, 0.0)
        return jnp.concatenate([dt.reshape(-1), perp.reshape(-1), np.sqrt(self.radial) * along.reshape(-1)])
