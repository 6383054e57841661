"""The Motion pytree: a G1 rational spline motion of degree four, and its evaluation."""

from __future__ import annotations

import dataclasses
import functools
import numbers
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from . import _bernstein as bz
from . import _native  # its evaluation kernel, for eager calls (it imports Motion from here)
from ._quaternion import conjugate, multiply, rotation_matrix
from ._small import dot


def _quad_product(a: Array, b: Array, op) -> Array:
    """Quartic Bernstein coefficients of op(a(s), b(s)) for quadratics a, b (axis -2)."""
    w = bz.product_weights(2, 2)
    terms: list[list[Array]] = [[] for _ in range(5)]
    for i in range(3):
        for l in range(3):
            terms[i + l].append(w[i][l] * op(a[..., i, :], b[..., l, :]))
    return jnp.stack([sum(t) for t in terms], axis=-2)


class pytree_method:
    """A method whose bound form (:class:`BoundMethod`) is a callable pytree over the
    module's arrays, as equinox's own ``BoundMethod`` (so
    ``jax.jit(lambda f, t: f(t))(motion.position, t)`` and ``eqx.filter_jit`` work), but
    built in ~0.5 us instead of ~30-45 us, which was a third of a small eager evaluation
    (``pose`` at 2000 parameters: 137 us; a ``jax.tree_util.Partial`` took ~2 us)."""

    def __init__(self, fn):
        self.fn = fn
        functools.update_wrapper(self, fn)

    def __get__(self, obj, objtype=None):
        return self.fn if obj is None else BoundMethod(self.fn, obj)


class BoundMethod:
    """``obj.method`` of a :class:`pytree_method`: calls ``__func__(__self__, ...)``; a
    pytree whose child is the module and whose static part is the function."""

    __slots__ = ("__func__", "__self__")

    def __init__(self, func, obj):
        self.__func__, self.__self__ = func, obj

    def __call__(self, *args, **kwargs):
        return self.__func__(self.__self__, *args, **kwargs)

    @property
    def __doc__(self):
        return self.__func__.__doc__

    def __repr__(self) -> str:
        return f"<bound method {self.__func__.__qualname__} of {type(self.__self__).__name__}>"


jax.tree_util.register_pytree_node(BoundMethod, lambda b: ((b.__self__,), b.__func__),
                                   lambda func, children: BoundMethod(func, *children))


class Motion(eqx.Module):
    """A rational spline motion of degree four with 2m segments on the knots 0, 1, ..., 2m.

    Segment j (parameter s = t - j in [0, 1]) has a quadratic quaternion piece q_j with
    Bézier control points ``quat_control[..., j, :, :]`` (scalar first, not unit) and a
    trajectory v_j = O_j + w_j / |q_j|^2 of the origin: O_j = ``origins[..., j, :]`` the
    position of the segment's first pose (C_j), w_j quartic with Bernstein control points
    ``numerator_control[..., j, :, :]``, the numerator relative to O_j. Stored about its
    own first position, a segment keeps its digits far from the world origin
    (geo-referenced data); the homogeneous form in world coordinates is
    :meth:`point_bezier`. The rotation is R(q) = q p q̄ / |q|^2.

    Per pair k (poses 2k, 2k+1, 2k+2): ``rho1`` = ρ_{2k+1}, ``sigma0``, ``sigma2`` = σ at
    poses 2k and 2k+2 as solved in pair k, ``lam1`` = λ_{2k+1}, ``admissible`` (all four
    in [1e-3, 1e3], ``PARAMETER_RANGE``: status <= 3) and ``status`` (int8 codes of
    :class:`jaxmotion.PairStatus`).

    Fields (leading axes ``*batch``, the batch shape; floats in the motion's dtype, float32
    or float64):

    - ``quat_control (*batch, 2m, 3, 4)``, ``numerator_control (*batch, 2m, 5, 3)``,
      ``origins (*batch, 2m, 3)``;
    - ``rho1``, ``sigma0``, ``sigma2``, ``lam1 (*batch, m)``;
    - ``admissible (*batch, m)`` bool, ``status (*batch, m)`` int8.

    Evaluation methods take knot parameters ``t`` of any shape (any real dtype, converted
    to the motion's; values in [0, 2m], pose j at t = j; outside, the end segments are
    extrapolated) and return ``(*batch, *t.shape, ...)`` in the motion's dtype.
    Derivatives are per unit of t (:func:`jaxmotion.retime` gives a motion in seconds).
    Everything is traceable under jit, vmap and grad.
    ``tuning`` is None, or the :class:`jaxmotion.TuningReport` of :func:`jaxmotion.tune`.
    """

    quat_control: Float[Array, "*batch segments 3 4"]
    numerator_control: Float[Array, "*batch segments 5 3"]
    origins: Float[Array, "*batch segments 3"]
    rho1: Float[Array, "*batch pairs"]
    sigma0: Float[Array, "*batch pairs"]
    sigma2: Float[Array, "*batch pairs"]
    lam1: Float[Array, "*batch pairs"]
    admissible: Bool[Array, "*batch pairs"]
    status: Int[Array, "*batch pairs"]
    tuning: Any = None  # a jaxmotion.TuningReport for motions made by jaxmotion.tune

    # --- shape ---------------------------------------------------------------------------
    @property
    def num_segments(self) -> int:
        """2m, the number of segments (the parameter range is [0, 2m])."""
        return self.quat_control.shape[-3]

    @property
    def num_pairs(self) -> int:
        """m, the number of pairs of segments."""
        return self.num_segments // 2

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """``*batch``, the leading axes of every field (``()`` for one motion)."""
        return self.quat_control.shape[:-3]

    # --- evaluation ----------------------------------------------------------------------
    # Each method runs one module-level jitted program (compiled once per shape and dtype):
    # called eagerly, the ~50-100 small operations were dispatched one by one (position at
    # 101 parameters on 8 segments: 4.4 ms, against 0.19 ms now). Under an outer jit, vmap
    # or grad the program is traced into the caller's. Called eagerly on a motion on one
    # CPU device, position, quaternion, pose and points run the compiled kernel instead
    # (jaxmotion._native.evaluate: one jitted call of it, the same formulas, equal to
    # rounding); traced in a process with one CPU device, its custom call goes into the
    # caller's program (_native.evaluate_traced), with the derivatives of the jitted programs.
    @pytree_method
    def quaternion(self, t: ArrayLike) -> Float[Array, "*batch *t 4"]:
        """Unit quaternion q(t) / |q(t)|, scalar first (w, x, y, z): ``(*batch, *t.shape, 4)``."""
        return _frame_quantity(self.quat_control, self.numerator_control, self.origins, _as_array(t), "quaternion")

    @pytree_method
    def rotation(self, t: ArrayLike) -> Float[Array, "*batch *t 3 3"]:
        """Rotation matrix R(t) (world from body): ``(*batch, *t.shape, 3, 3)``."""
        return _rotation_at(self.quat_control, _as_array(t))

    @pytree_method
    def position(self, t: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Position v(t) of the origin of the moving frame: ``(*batch, *t.shape, 3)``."""
        return _frame_quantity(self.quat_control, self.numerator_control, self.origins, _as_array(t), "position")

    @pytree_method
    def pose(self, t: ArrayLike) -> tuple[Float[Array, "*batch *t 3"], Float[Array, "*batch *t 4"]]:
        """``(position(t), quaternion(t))`` in one pass (the segment looked up once):
        ``(*batch, *t.shape, 3)`` and ``(*batch, *t.shape, 4)``."""
        return _frame_quantity(self.quat_control, self.numerator_control, self.origins, _as_array(t), "pose")

    @pytree_method
    def velocity(self, t: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Linear velocity v'(t) of the origin, per unit of the knot parameter:
        ``(*batch, *t.shape, 3)``."""
        return _velocity_at(self.quat_control, self.numerator_control, _as_array(t))

    @pytree_method
    def angular_velocity(self, t: ArrayLike) -> Float[Array, "*batch *t 3"]:
        """Angular velocity ω = 2 vec(q' q̄) / |q|^2 in the fixed (world) frame, in radians per
        unit of the knot parameter: ``(*batch, *t.shape, 3)``."""
        return _angular_velocity_at(self.quat_control, self.numerator_control, _as_array(t))

    @pytree_method
    def points(self, t: ArrayLike, body_points: ArrayLike) -> Float[Array, "*batch *t *p 3"]:
        """Trajectories p(t) = v(t) + R(t) p̂ of body points p̂ ``body_points (*p, 3)`` (body
        coordinates, converted to the motion's dtype): ``(*batch, *t.shape, *p, 3)`` in world
        coordinates.

        For several points, one matrix product per call: the 12 numbers (R, v) of each
        sample times a (12, 3P) matrix that holds the points, which writes the output once
        in its final layout.

        Raises:
            ValueError: if ``body_points`` does not have a last axis of length 3.
        """
        t, body_points = _as_array(t), _as_array(body_points)
        if jnp.ndim(body_points) < 1 or jnp.shape(body_points)[-1] != 3:
            raise ValueError(f"body_points: expected shape (..., 3), got {jnp.shape(body_points)}")
        qc, wc, cc = self.quat_control, self.numerator_control, self.origins
        if not _traced(qc, wc, cc, t, body_points):
            if _native.eager_kernel(qc, wc, cc, t, body_points):
                return _native.evaluate(qc, wc, cc, t, "points", body_points)
        elif _native.traceable(qc, wc, cc, t, body_points):
            return _native.evaluate_traced(qc, wc, cc, t, "points", body_points)
        return _points_at(qc, wc, cc, t, body_points)

    # --- exact rational forms -------------------------------------------------------------
    @pytree_method
    def weight_control(self) -> Float[Array, "*batch segments 5"]:
        """Quartic Bernstein coefficients of r_j = |q_j|^2, the common denominator of
        segment j: ``(*batch, 2m, 5)``."""
        return _weight_control_at(self.quat_control)

    @pytree_method
    def point_bezier(self, body_points: ArrayLike) -> Float[Array, "*batch *p segments 5 4"]:
        """Homogeneous Bézier control points (x, y, z, weight) of body-point trajectories.

        Segment j of the trajectory of p̂ is Σ_k N_k B_k(s) / Σ_k r_k B_k(s) with
        N_k = W_k + r_k O_j + Σ_{i+l=k} c_il vec(P_i p̂ P̄_l), r_k the coefficients of
        |q_j|^2 (world coordinates: far from the world origin, N_k / r_k rounds at the scale
        of |O_j|, where the evaluation methods do not); the
        returned last axis is (N_k, r_k). Body points ``(*p, 3)``; p̂ = 0 gives the origin.
        Shape ``(*batch, *p, 2m, 5, 4)``, in the motion's dtype.

        Raises:
            ValueError: if ``body_points`` does not have a last axis of length 3.
        """
        body_points = _as_array(body_points)
        if jnp.ndim(body_points) < 1 or jnp.shape(body_points)[-1] != 3:
            raise ValueError(f"body_points: expected shape (..., 3), got {jnp.shape(body_points)}")
        return _point_bezier_at(self.quat_control, self.numerator_control, self.origins, body_points)

    # --- one-sided derivatives at the knots -----------------------------------------------
    @pytree_method
    def knot_derivatives(self) -> tuple[Array, Array]:
        """Derivatives of the 12-D image X = (v, vec R) at the interior knots 1..2m-1,
        from the left and from the right, per unit of the knot parameter: two arrays
        ``(*batch, 2m-1, 12)`` (v' in the first 3 entries, vec R' in row-major order after)."""
        return _knot_derivatives_at(self.quat_control, self.numerator_control)


FIELDS = tuple(f.name for f in dataclasses.fields(Motion) if f.name != "tuning")
"""The array fields of :class:`Motion`, in order: what the construction (and the compiled
kernel, in this order) returns."""


@functools.cache
def _motion_treedef() -> jax.tree_util.PyTreeDef:
    return jax.tree_util.tree_structure(Motion(*[np.zeros(0)] * len(FIELDS)))


def from_fields(fields: tuple[Array, ...]) -> Motion:
    """The untuned :class:`Motion` of its arrays in :data:`FIELDS` order, as the
    construction made them: unflattened (~2 us) instead of built by
    ``Motion(...)`` (~30 us of equinox's checked ``__init__``, a fifth of a small eager
    ``interpolate``)."""
    return jax.tree_util.tree_unflatten(_motion_treedef(), fields)


def _velocity(q: Array, dq: Array, w: Array, dw: Array) -> Array:
    r = dot(q, q, keepdims=True)
    dr = 2.0 * dot(q, dq, keepdims=True)
    return (dw - dr * w / r) / r


def _angular_velocity(q: Array, dq: Array) -> Array:
    r = dot(q, q, keepdims=True)
    return 2.0 * multiply(dq, conjugate(q))[..., 1:] / r


def _image_derivative(q: Array, dq: Array, w: Array, dw: Array) -> Array:
    dv = _velocity(q, dq, w, dw)
    _, d_rot = jax.jvp(rotation_matrix, (q,), (dq,))
    return jnp.concatenate([dv, d_rot.reshape(d_rot.shape[:-2] + (9,))], axis=-1)


# --- evaluation kernels on the control arrays (qc (*batch, seg, 3, 4), wc (*batch, seg, 5, 3)) ---
def _as_array(x: ArrayLike) -> Array | np.ndarray:
    """Arrays and scalars pass to jit as they are; lists and tuples become one array."""
    return x if isinstance(x, (jax.Array, np.ndarray, numbers.Number)) else np.asarray(x)


def _traced(*args) -> bool:
    """Whether an argument is a tracer (the call is inside the caller's jit, vmap or grad)."""
    for a in args:  # a loop: any() of a generator costs ~2 us more a call
        if isinstance(a, jax.core.Tracer):
            return True
    return False


def _frame_quantity(qc: Array, wc: Array, cc: Array, t: ArrayLike, quantity: str):
    """Motion.position, quaternion or pose (``quantity``) at t: the evaluation kernel where
    it applies (eagerly, ``_native.eager_kernel``; traced, ``_native.traceable``), else the
    jitted program."""
    if not _traced(qc, wc, cc, t):
        if _native.eager_kernel(qc, wc, cc, t):
            return _native.evaluate(qc, wc, cc, t, quantity)
    elif _native.traceable(qc, wc, cc, t):
        return _native.evaluate_traced(qc, wc, cc, t, quantity)
    return _frame_program(qc, wc, cc, t, quantity)


def _frame_program(qc: Array, wc: Array, cc: Array, t: ArrayLike, quantity: str):
    """The jitted JAX program of Motion.position, quaternion or pose (``quantity``) at t."""
    if quantity == "quaternion":
        return _quaternion_at(qc, t)
    return (_position_at if quantity == "position" else _pose_at)(qc, wc, cc, t)


def _locate(qc: Array, t: Array) -> tuple[Array, Array]:
    """Segment j (int32) and local parameter s = t - j of parameters t."""
    t = jnp.asarray(t, dtype=qc.dtype)
    j = jnp.clip(jnp.floor(t), 0, qc.shape[-3] - 1)
    return j.astype(jnp.int32), t - j


def _segment(control: Array, j: Array) -> Array:
    """The control points (*batch, *j.shape, n, d) of segments j (control (*batch, seg, n, d))."""
    return jnp.take(control, j, axis=control.ndim - 3, mode="clip")


def _origin(origins: Array, j: Array) -> Array:
    """The origins (*batch, *j.shape, 3) of segments j (origins (*batch, seg, 3))."""
    return jnp.take(origins, j, axis=origins.ndim - 2, mode="clip")


def _pieces(qc: Array, wc: Array, j: Array, s: Array) -> tuple[Array, Array, Array, Array]:
    """(q, q', w, w') of segment(s) j at local parameter s, each (*batch, *s.shape, d)."""
    q_ctrl, w_ctrl = _segment(qc, j), _segment(wc, j)
    q = bz.evaluate(q_ctrl, s)
    dq = bz.evaluate(bz.derivative(q_ctrl), s)
    w = bz.evaluate(w_ctrl, s)
    dw = bz.evaluate(bz.derivative(w_ctrl), s)
    return q, dq, w, dw


def _knot_pieces(qc: Array, wc: Array) -> tuple[tuple[Array, ...], tuple[Array, ...]]:
    """:func:`_pieces` at the interior knots 1..2m-1: from the left (segment j-1 at s = 1)
    and from the right (segment j at s = 0)."""
    n = qc.shape[-3]
    return (_pieces(qc, wc, jnp.arange(0, n - 1, dtype=jnp.int32), jnp.ones(n - 1, qc.dtype)),
            _pieces(qc, wc, jnp.arange(1, n, dtype=jnp.int32), jnp.zeros(n - 1, qc.dtype)))


def _quaternion_piece(qc: Array, t: Array) -> Array:
    """q(t), not normalised."""
    j, s = _locate(qc, t)
    return bz.evaluate(_segment(qc, j), s)


def _frame(qc: Array, wc: Array, cc: Array, t: Array) -> tuple[Array, Array]:
    """(q(t) not normalised, v(t) = O + w(t) / |q(t)|^2), the segment looked up once."""
    j, s = _locate(qc, t)
    q = bz.evaluate(_segment(qc, j), s)
    w = bz.evaluate(_segment(wc, j), s)
    inv = lax.rsqrt(dot(q, q, keepdims=True))
    return q, _origin(cc, j) + w * (inv * inv)


def _unit(q: Array) -> Array:
    return q * lax.rsqrt(dot(q, q, keepdims=True))


@jax.jit
def _quaternion_at(qc: Array, t: Array) -> Array:
    return _unit(_quaternion_piece(qc, t))


@jax.jit
def _rotation_at(qc: Array, t: Array) -> Array:
    return rotation_matrix(_quaternion_piece(qc, t))


@jax.jit
def _position_at(qc: Array, wc: Array, cc: Array, t: Array) -> Array:
    return _frame(qc, wc, cc, t)[1]


@jax.jit
def _pose_at(qc: Array, wc: Array, cc: Array, t: Array) -> tuple[Array, Array]:
    q, v = _frame(qc, wc, cc, t)
    return v, _unit(q)


@jax.jit
def _velocity_at(qc: Array, wc: Array, t: Array) -> Array:
    j, s = _locate(qc, t)
    return _velocity(*_pieces(qc, wc, j, s))


@jax.jit
def _angular_velocity_at(qc: Array, wc: Array, t: Array) -> Array:
    j, s = _locate(qc, t)
    q, dq, _, _ = _pieces(qc, wc, j, s)
    return _angular_velocity(q, dq)


@jax.jit
def _points_at(qc: Array, wc: Array, cc: Array, t: Array, body_points: Array) -> Array:
    body_points = jnp.asarray(body_points, dtype=qc.dtype)
    pshape = body_points.shape[:-1]
    flat = body_points.reshape(-1, 3)
    count = flat.shape[0]
    q, v = _frame(qc, wc, cc, t)
    rot = rotation_matrix(q)
    if count == 1:  # a matrix-vector product, fused with the translation
        out = jnp.expand_dims(v + jnp.einsum("...ij,j->...i", rot, flat[0]), -2)
    else:
        # out[..., 3p + i] = sum_j R[..., i, j] p̂[p, j] + v[..., i]
        eye = jnp.eye(3, dtype=flat.dtype)
        points = jnp.concatenate(
            [jnp.einsum("pj,ik->ijpk", flat, eye).reshape(9, 3 * count), jnp.tile(eye, (1, count))], axis=0)
        frame = jnp.concatenate([rot.reshape(rot.shape[:-2] + (9,)), v], axis=-1)
        out = lax.dot_general(frame, points, (((frame.ndim - 1,), (0,)), ((), ())),
                              precision=lax.Precision.HIGHEST)
        out = out.reshape(out.shape[:-1] + (count, 3))
    return out.reshape(out.shape[:-2] + pshape + (3,))


def _knot_derivatives(qc: Array, wc: Array) -> tuple[Array, Array]:
    left, right = _knot_pieces(qc, wc)
    return _image_derivative(*left), _image_derivative(*right)


_knot_derivatives_at = jax.jit(_knot_derivatives)


def _weight_control(qc: Array) -> Array:
    return _quad_product(qc, qc, lambda a, b: dot(a, b, True))[..., 0]


_weight_control_at = jax.jit(_weight_control)


@jax.jit
def _point_bezier_at(qc: Array, wc: Array, cc: Array, body_points: Array) -> Array:
    body_points = jnp.asarray(body_points, dtype=qc.dtype)
    pshape = body_points.shape[:-1]
    flat = body_points.reshape(-1, 3)
    nb = qc.ndim - 3
    pure = jnp.concatenate([jnp.zeros_like(flat[:, :1]), flat], axis=-1)  # (P, 4)
    pure = pure.reshape((1,) * nb + (flat.shape[0], 1, 1, 4))
    qc_p = jnp.expand_dims(qc, nb)  # (*batch, 1, seg, 3, 4)
    left = multiply(qc_p, pure)  # P_i p̂ for every point

    def sandwich(a: Array, b: Array) -> Array:
        return multiply(a, conjugate(b))[..., 1:]

    rot = _quad_product(left, jnp.broadcast_to(qc_p, left.shape), sandwich)
    r = _weight_control(qc)[..., None]  # (*batch, seg, 5, 1)
    num = jnp.expand_dims(wc + r * cc[..., None, :], nb) + rot
    weight = jnp.broadcast_to(jnp.expand_dims(r, nb), num.shape[:-1] + (1,))
    out = jnp.concatenate([num, weight], axis=-1)
    return out.reshape(qc.shape[:nb] + pshape + out.shape[nb + 1 :])
