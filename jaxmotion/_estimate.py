"""Tangent estimators: derivative data per unit of the (uniform, integer) knot parameter.

Estimators are small immutable objects so that users can plug in their own (subclass
:class:`PositionEstimator` or :class:`QuaternionEstimator`). All work on axis -2 of
``(..., N, d)`` arrays, N >= 3.
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._quaternion import conjugate, log_unit, multiply
from ._small import all_axis, dot


def _ghosts(x: Float[Array, "*batch n d"]) -> tuple[Array, Array]:
    """Values one step before the first and after the last sample, extrapolated by the cubic
    through the four end samples (the quadratic through three when n == 3)."""
    if x.shape[-2] >= 4:
        before = 4.0 * x[..., 0:1, :] - 6.0 * x[..., 1:2, :] + 4.0 * x[..., 2:3, :] - x[..., 3:4, :]
        after = 4.0 * x[..., -1:, :] - 6.0 * x[..., -2:-1, :] + 4.0 * x[..., -3:-2, :] - x[..., -4:-3, :]
    else:
        before = 3.0 * x[..., 0:1, :] - 3.0 * x[..., 1:2, :] + x[..., 2:3, :]
        after = 3.0 * x[..., -1:, :] - 3.0 * x[..., -2:-1, :] + x[..., -3:-2, :]
    return before, after


def _stencil(
    x: Array, before: Array, after: Array, width: int, rule: Callable[[Callable[[int], Array]], Array]
) -> Array:
    """``rule(at)`` for every window of ``width`` rows along axis -2 of ext = [NaN, before, x,
    after, NaN] (one row each for the NaN pads and the ghosts ``before``, ``after``): row j of
    the result has ``at(k)`` = ext[j + k], k < ``width``; len(x) + 5 - width rows.

    Only the two rows at each end read the padded ends; the interior reads slices of ``x``
    itself, so that XLA fuses the rule into its consumers. Built as one padded array, ext is
    materialised and read once per window (the inputs stage took 1.5x as long at 10^6 pairs).
    """
    pad = jnp.full_like(x[..., :1, :], jnp.nan)
    length = x.shape[-2]

    def rows(ext: Array, count: int) -> Array:
        return rule(lambda k: ext[..., k : k + count, :])

    tail = length + 3 - width  # the first row whose window reaches the pad after the ghost
    if tail < 3:
        return rows(jnp.concatenate([pad, before, x, after, pad], axis=-2), length + 5 - width)
    head = rows(jnp.concatenate([pad, before, x[..., : width - 1, :]], axis=-2), 2)
    interior = rows(x, tail - 2)  # ext[j + k] = x[j - 2 + k] for 2 <= j < tail
    end = rows(jnp.concatenate([x[..., tail - 2 :, :], after, pad], axis=-2), 2)
    return jnp.concatenate([head, interior, end], axis=-2)


def _samples(x, name: str, d: int) -> None:
    """ValueError naming ``name`` unless ``x`` is ``(..., n, d)`` with n >= 3 (the estimators'
    stencils need three samples)."""
    shape = jnp.shape(x)
    if len(shape) < 2 or shape[-1] != d or shape[-2] < 3:
        raise ValueError(f"{name}: expected shape (..., n, {d}) with n >= 3 samples, got {shape}")


def _bessel(x: Float[Array, "*batch n d"]) -> Float[Array, "*batch n d"]:
    """Local-parabola (Bessel) derivatives at uniform knots, m_j = (x_{j+1} - x_{j-1}) / 2.

    At the ends the same central rule is applied to a ghost sample extrapolated by the
    cubic through the four end samples: m_0 = (-4 x_0 + 7 x_1 - 4 x_2 + x_3) / 2. Its error
    has the same leading term as the interior rule; the classic end m_0 = 2Δ_0 - m_1 does
    not, and leaves about half of the end pairs inadmissible on smooth data (docs/guides/estimates.md).

    Where a sample the rule needs is NaN/inf (a missing pose), the one-sided three-point
    rule away from it is used instead (also O(h^2)), so a missing pose spoils only the
    pairs that contain it.
    """
    before, after = _ghosts(x)

    def rule(at):  # x_j at at(2)
        central = 0.5 * (at(3) - at(1))
        forward = 0.5 * (-3.0 * at(2) + 4.0 * at(3) - at(4))
        backward = 0.5 * (3.0 * at(2) - 4.0 * at(1) + at(0))
        return _first_finite(central, forward, backward)

    return _stencil(x, before, after, 5, rule)


def _first_finite(*candidates: Array) -> Array:
    """Per row (axis -1 the components), the first candidate estimate that is all finite,
    else the last: the one-sided fallback of the estimators where a sample is missing."""
    out = candidates[-1]
    for c in reversed(candidates[:-1]):
        out = jnp.where(all_axis(jnp.isfinite(c), -1, keepdims=True), c, out)
    return out


class PositionEstimator(eqx.Module):
    """Estimates t_j = dC/dt at every position j, per unit of the knot parameter (pose j at
    t = j): the base class of the ``position_estimator`` of :func:`jaxmotion.interpolate`
    and :func:`jaxmotion.tune`.

    A subclass is an equinox module (immutable; fields are its options) whose
    ``__call__(positions)`` maps a JAX array ``positions (*batch, n, 3)`` (n >= 3, float32
    or float64) to the tangents ``(*batch, n, 3)`` in the same dtype, traceable under jit,
    vmap and grad (it is called inside the construction's compiled program).

    The construction passes the positions relative to the first finite one of each motion
    (C_j - C_f, :func:`relative_estimate`): tangents do not depend on where the origin is,
    and relative positions keep their digits far from it (geo-referenced data), where a
    rule such as the ghost extrapolation 4 C_0 - 6 C_1 + ... would round at the scale of
    |C|.
    """

    @abc.abstractmethod
    def __call__(self, positions: Float[Array, "*batch n 3"]) -> Float[Array, "*batch n 3"]:
        raise NotImplementedError


def check_estimators(position_estimator, quaternion_estimator) -> None:
    """TypeError naming the argument unless each is an instance of its base class."""
    for name, value, base, example in (("position_estimator", position_estimator, PositionEstimator, "BesselPositions"),
                                       ("quaternion_estimator", quaternion_estimator, QuaternionEstimator,
                                        "ProjectedBessel")):
        if not isinstance(value, base):
            raise TypeError(f"{name}: expected a jaxmotion.{base.__name__} (e.g. jaxmotion.{example}()), "
                            f"got {type(value).__name__}")


def relative_estimate(estimator: PositionEstimator,
                      positions: Float[Array, "*batch n 3"]) -> Float[Array, "*batch n 3"]:
    """``estimator`` on the positions relative to each motion's first finite one (exact for
    data far from the origin, where every C_j - C_f is a difference of nearby numbers; a
    missing first pose does not spoil the others; zero where none is finite)."""
    return estimator(positions - reference_position(positions))


def reference_position(positions: Float[Array, "*batch n 3"]) -> Float[Array, "*batch 1 3"]:
    """The first position of each motion whose coordinates are all finite, ``(*batch, 1, 3)``
    (zero where there is none)."""
    finite = jnp.all(jnp.isfinite(positions), axis=-1)  # (*batch, n)
    first = jnp.argmax(finite, axis=-1)[..., None, None]
    ref = jnp.take_along_axis(positions, first, axis=-2)
    return jnp.where(jnp.any(finite, axis=-1)[..., None, None], ref, 0.0)


class QuaternionEstimator(eqx.Module):
    """Estimates u_j = dQ/dt at every unit, sign-aligned quaternion Q_j, per unit of the knot
    parameter: the base class of the ``quaternion_estimator`` of :func:`jaxmotion.interpolate`
    and :func:`jaxmotion.tune`.

    A subclass is an equinox module whose ``__call__(quaternions)`` maps a JAX array
    ``quaternions (*batch, n, 4)`` (n >= 3; unit, scalar first (w, x, y, z), Q_{j-1}·Q_j > 0
    as the construction passes them) to the tangents ``(*batch, n, 4)`` in the same dtype,
    traceable under jit, vmap and grad.
    """

    @abc.abstractmethod
    def __call__(self, quaternions: Float[Array, "*batch n 4"]) -> Float[Array, "*batch n 4"]:
        raise NotImplementedError


class BesselPositions(PositionEstimator):
    """Bessel (local parabola) tangents of the positions, O(h^2): t_j = (C_{j+1} - C_{j-1}) / 2
    inside, the same central rule on a ghost sample (the cubic through the four end
    samples) at the ends, a one-sided three-point rule next to a NaN/inf sample.
    ``positions (*batch, n, 3)`` (a JAX or NumPy array, n >= 3) to ``(*batch, n, 3)``.

    Raises:
        ValueError: if ``positions`` is not ``(..., n, 3)`` with n >= 3.
    """

    def __call__(self, positions: Float[Array, "*batch n 3"]) -> Float[Array, "*batch n 3"]:
        _samples(positions, "positions", 3)
        return _bessel(positions)


class ProjectedBessel(QuaternionEstimator):
    """Bessel tangents of the quaternions in R^4, projected onto the tangent space of S^3
    (docs/theory.md, §7): u_j = m_j - (m_j · Q_j) Q_j, m_j the Bessel tangents of the
    components (as :class:`BesselPositions`). ``quaternions (*batch, n, 4)`` (unit,
    sign-aligned, scalar first; n >= 3) to ``(*batch, n, 4)``."""

    def __call__(self, quaternions: Float[Array, "*batch n 4"]) -> Float[Array, "*batch n 4"]:
        _samples(quaternions, "quaternions", 4)
        m = _bessel(quaternions)
        return m - dot(m, quaternions, keepdims=True) * quaternions


class LogBessel(QuaternionEstimator):
    """Angular velocity from the log map (docs/theory.md, §7): chords ω_{j+1/2} = 2 log(Q_{j+1} Q̄_j),
    averaged to the knots (ω_j = (ω_{j-1/2} + ω_{j+1/2}) / 2), u_j = ½ (0, ω_j) ⊗ Q_j. At the
    ends a ghost chord is extrapolated by the quadratic through the three end chords.

    Where a chord is NaN/inf (a missing pose), ω_j is extrapolated from the two chords on
    the other side, ω_j = (3 ω_{j±1/2} - ω_{j±3/2}) / 2 (also O(h^2)), so a missing pose
    spoils only the pairs that contain it. ``quaternions (*batch, n, 4)`` (unit,
    sign-aligned, scalar first; n >= 3) to ``(*batch, n, 4)``.
    """

    def __call__(self, quaternions: Float[Array, "*batch n 4"]) -> Float[Array, "*batch n 4"]:
        _samples(quaternions, "quaternions", 4)
        q = quaternions
        half = 2.0 * log_unit(multiply(q[..., 1:, :], conjugate(q[..., :-1, :])))  # (..., n-1, 3)
        if half.shape[-2] >= 3:  # ghost chords, quadratic through three chords
            before = 3.0 * half[..., :1, :] - 3.0 * half[..., 1:2, :] + half[..., 2:3, :]
            after = 3.0 * half[..., -1:, :] - 3.0 * half[..., -2:-1, :] + half[..., -3:-2, :]
        else:
            before = 2.0 * half[..., :1, :] - half[..., 1:2, :]
            after = 2.0 * half[..., -1:, :] - half[..., -2:-1, :]

        def rule(at):  # ω_{j-1/2} at at(1)
            central = 0.5 * (at(1) + at(2))
            forward = 0.5 * (3.0 * at(2) - at(3))
            backward = 0.5 * (3.0 * at(1) - at(0))
            return _first_finite(central, forward, backward)

        omega = _stencil(half, before, after, 4, rule)
        pure = jnp.concatenate([jnp.zeros_like(omega[..., :1]), omega], axis=-1)
        return 0.5 * multiply(pure, q)
