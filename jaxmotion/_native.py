"""The compiled CPU kernels (``_kernel.cc``), called through XLA FFI: the construction (the
pair step and the motion in one pass over the pairs) and the evaluation of a motion.

:func:`jaxmotion.interpolate` called eagerly uses it for float32/float64 inputs that live on
one CPU device: :func:`construct_estimated` for poses alone with the default estimators
(the kernel makes the estimates), :func:`construct` after the inputs stage otherwise.
Elsewhere (traced code, GPU, inputs sharded over several devices, the extension not built,
or ``JAXMOTION_NATIVE=0`` in the environment) it runs its pure-JAX stages. The kernel
transcribes :func:`jaxmotion._pair.pair_fields`, the motion stage and the default
estimates operation for operation; they agree to rounding (tests/test_native.py).

The :class:`Motion` methods ``position``, ``quaternion``, ``pose`` and ``points`` called
eagerly on a motion on one CPU device use :func:`evaluate`, under the same conditions
(:func:`usable`). Traced (inside the caller's ``jit`` or ``vmap``) in a process with one CPU
device, they put the same kernel into the caller's program (:func:`evaluate_traced`), with
the derivatives of their jitted JAX programs (``_motion``), which run everywhere else.
"""

from __future__ import annotations

import functools
import os
import warnings

import jax
import jax.extend.backend
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from . import _motion  # Motion; _motion calls evaluate here (each uses the other at call time only)
from ._quaternion import ZERO_QUATERNION_NORM

try:
    from . import _kernel
except ImportError:  # built without a C++ compiler: the pure-JAX stages are used
    _kernel = None

# dtype -> (XLA FFI target name, the capsule of its handler in _kernel): from complete
# inputs (construct), and from raw poses with the default estimates (construct_estimated)
_TARGETS = {
    jnp.dtype(jnp.float64): ("jaxmotion_construct_f64", "construct_f64"),
    jnp.dtype(jnp.float32): ("jaxmotion_construct_f32", "construct_f32"),
}
_TARGETS_ESTIMATED = {
    jnp.dtype(jnp.float64): ("jaxmotion_construct_estimated_f64", "construct_estimated_f64"),
    jnp.dtype(jnp.float32): ("jaxmotion_construct_estimated_f32", "construct_estimated_f32"),
}


_TARGETS_EVALUATE = {
    jnp.dtype(jnp.float64): ("jaxmotion_evaluate_f64", "evaluate_f64"),
    jnp.dtype(jnp.float32): ("jaxmotion_evaluate_f32", "evaluate_f32"),
}
_MODES = {"position": 1, "quaternion": 2, "pose": 3, "points": 4}
"""The evaluation kernel's modes (``EvalMode`` in _kernel.cc)."""


@functools.cache
def _registered() -> bool:
    """Register the handlers and make one trial call (3 poses): an XLA runtime that rejects
    the kernel (e.g. a jaxlib older than the headers it was built with) then falls back to
    the pure-JAX stages with a warning instead of failing inside ``interpolate``."""
    if _kernel is None:
        return False
    try:
        for target, capsule in (*_TARGETS.values(), *_TARGETS_ESTIMATED.values(), *_TARGETS_EVALUATE.values()):
            jax.ffi.register_ffi_target(target, getattr(_kernel, capsule), platform="cpu")
        cpu = jax.devices("cpu")[0]
        pos, quat, t_even, u_even, t_est, u_est = (
            jax.device_put(jnp.zeros(shape), cpu) for shape in ((3, 3), (3, 4), (2, 3), (2, 4), (1, 3), (1, 4)))
        jax.block_until_ready(_construct(pos, quat, t_even, u_even, None, t_est, u_est))
        motion = _construct_estimated(pos, quat + 1.0)
        jax.block_until_ready(_eager_evaluation("points")(motion[0], motion[1], motion[2], jnp.zeros(1),
                                                          jnp.zeros((1, 3))))
    except Exception as err:  # any failure means: do not use the kernel
        warnings.warn(f"jaxmotion: the compiled CPU kernel could not be used ({type(err).__name__}: {err}); "
                      "interpolate runs its pure-JAX stages and Motion its jitted evaluation instead",
                      RuntimeWarning, stacklevel=2)
        return False
    return True


def switched_off() -> bool:
    """``JAXMOTION_NATIVE=0`` in the environment: the compiled code is not used (this
    kernel, and the CSV formatter and the input scan of ``_host.cc``), read at each call."""
    return os.environ.get("JAXMOTION_NATIVE", "1") == "0"


def available() -> bool:
    """Whether the compiled kernel is built and registered with XLA (CPU)."""
    return _registered()


def usable(*arrays: Array | None) -> bool:
    """True where :func:`construct` and :func:`evaluate` apply: the kernel is available and
    not switched off (``JAXMOTION_NATIVE=0``), and every array is a float32/float64 array on
    one CPU device."""
    if switched_off() or not available():
        return False
    dtype = None
    for a in arrays:
        if a is None:
            continue
        if isinstance(a, jax.core.Tracer) or not isinstance(a, jax.Array):
            return False
        if dtype is None:
            dtype = a.dtype
            if dtype not in _TARGETS:
                return False
        elif a.dtype != dtype:
            return False
    if dtype is None:
        return False
    return _only_one_cpu_device() or _on_one_cpu_device(arrays)


@functools.cache
def _only_one_cpu_device() -> bool:
    """The process has one device, a CPU (no other backend): every array lives there, and
    :func:`usable` and :func:`eager_kernel` need not ask the arrays (~1-2 us each). Asked
    once, after the backends are up (both callers hold an array)."""
    return list(jax.extend.backend.backends()) == ["cpu"] and len(jax.devices("cpu")) == 1


def _on_one_cpu_device(arrays) -> bool:
    devices = set()
    for a in arrays:
        if a is not None:
            devices |= a.sharding.device_set
    return len(devices) == 1 and next(iter(devices)).platform == "cpu"


def construct(pos: Array, quat: Array, t_even: Array, u_even: Array, t_mid: Array | None,
              t_mid_estimate: Array | None = None, u_mid_estimate: Array | None = None) -> _motion.Motion:
    """The :class:`Motion` from complete inputs, as the inputs stage returns them: ``pos
    (*b, n, 3)``, unit sign-aligned ``quat (*b, n, 4)``, ``t_even (*b, m+1, 3)``, ``u_even
    (*b, m+1, 4)``, and ``t_mid (*b, m, 3)`` given, or None with the odd-pose estimates
    ``t_mid_estimate (*b, m, 3)``, ``u_mid_estimate (*b, m, 4)``, which then set t_mid =
    κ T_mid as in :func:`jaxmotion._interpolate.assemble`."""
    if not _registered():
        raise RuntimeError("jaxmotion's compiled kernel is not built (see docs/guides/speed.md)")
    return _motion.from_fields(_construct(pos, quat, t_even, u_even, t_mid, t_mid_estimate, u_mid_estimate))


def construct_estimated(pos: Array, quat: Array) -> _motion.Motion:
    """The :class:`Motion` from validated raw poses (``pos (*b, n, 3)``, ``quat (*b, n, 4)``
    of any norm and sign, one dtype) with the default estimates and no tangent data: what
    the inputs stage with :class:`~jaxmotion.BesselPositions` and
    :class:`~jaxmotion.ProjectedBessel` and then :func:`construct` give, in one call."""
    if not _registered():
        raise RuntimeError("jaxmotion's compiled kernel is not built (see docs/guides/speed.md)")
    return _motion.from_fields(_construct_estimated(pos, quat))


def _field_shapes(batch: tuple, m: int, dtype) -> tuple:
    out = jax.ShapeDtypeStruct
    return (
        out(batch + (2 * m, 3, 4), dtype),
        out(batch + (2 * m, 5, 3), dtype),
        out(batch + (2 * m, 3), dtype),
        *(out(batch + (m,), dtype) for _ in range(4)),
        out(batch + (m,), jnp.bool_),
        out(batch + (m,), jnp.int8),
    )


@jax.jit
def _construct_estimated(pos, quat) -> tuple:
    batch, n, dtype = pos.shape[:-2], pos.shape[-2], pos.dtype
    scratch = (  # the kernel's own: unit quaternions, their signs, ghost poses, reference positions
        jax.ShapeDtypeStruct(batch + (n, 4), dtype),
        jax.ShapeDtypeStruct(batch + (n,), dtype),
        jax.ShapeDtypeStruct(batch + (2, 7), dtype),
        jax.ShapeDtypeStruct(batch + (3,), dtype),
    )
    shapes = _field_shapes(batch, (n - 1) // 2, dtype) + scratch
    call = jax.ffi.ffi_call(_TARGETS_ESTIMATED[jnp.dtype(dtype)][0], shapes)
    fields_then_scratch = call(pos, quat, zero_norm=np.float64(ZERO_QUATERNION_NORM))
    return fields_then_scratch[: len(_motion.FIELDS)]


@jax.jit
def _construct(pos, quat, t_even, u_even, t_mid, t_mid_estimate, u_mid_estimate) -> tuple:
    batch, m, dtype = pos.shape[:-2], t_even.shape[-2] - 1, pos.dtype
    shapes = _field_shapes(batch, m, dtype)
    given = t_mid is not None
    mid, u_mid = (t_mid, jnp.zeros((0,), dtype)) if given else (t_mid_estimate, u_mid_estimate)
    call = jax.ffi.ffi_call(_TARGETS[jnp.dtype(dtype)][0], shapes)
    return call(pos, quat, t_even, u_even, mid, u_mid, given_mid=given)


def evaluate(quat_control: Array, numerator_control: Array, origins: Array, t: ArrayLike, mode: str,
             body_points: ArrayLike | None = None) -> tuple[Array, Array] | Array:
    """The evaluation kernel, called eagerly (:func:`eager_kernel`): ``mode`` "position"
    (*b, *t, 3), "quaternion" (*b, *t, 4), "pose" (both, one pass) or "points"
    (*b, *t, *p, 3) of ``body_points (*p, 3)``, from the control arrays of a
    :class:`Motion` at parameters ``t`` (cast to its dtype); what ``_motion._position_at``,
    ``_quaternion_at`` and ``_points_at`` compute, to rounding. One jitted program a mode:
    the casts and reshapes are in it, so a call is one dispatch."""
    if not _registered():
        raise RuntimeError("jaxmotion's compiled kernel is not built (see docs/guides/speed.md)")
    return _eager_evaluation(mode)(quat_control, numerator_control, origins, t, body_points)


def eager_kernel(qc: Array, wc: Array, cc: Array, t: ArrayLike, body_points: ArrayLike | None = None) -> bool:
    """True where :func:`evaluate` applies to arguments held as values (not traced): the
    kernel is available and not switched off, the control arrays are float32 or float64 with
    segments, and they and the parameters and body points that are arrays live on one CPU
    device (in a process with one device, all do)."""
    if (switched_off() or not available() or qc.dtype not in _TARGETS or wc.dtype != qc.dtype
            or cc.dtype != qc.dtype or qc.shape[-3] == 0):
        return False
    return _only_one_cpu_device() or _on_one_cpu_device([a for a in (qc, wc, cc, t, body_points)
                                                        if isinstance(a, jax.Array)])


def traceable(qc: Array, wc: Array, cc: Array, t, body_points=None) -> bool:
    """True where a traced evaluation (under the caller's ``jit``, ``vmap`` or ``grad``)
    runs the kernel through :func:`evaluate_traced`: some argument is a tracer, the kernel
    is available and not switched off (read when the caller's function is traced), the
    control arrays are float32 or float64 with segments, and this process sees one CPU
    device. With several (forced host devices, ``jax.distributed``) a traced operand may be
    sharded, and XLA would gather the operands of the kernel's custom call onto every
    device; there the jitted JAX programs run, which XLA partitions."""
    if not any(isinstance(a, jax.core.Tracer) for a in (qc, wc, cc, t, body_points)):
        return False
    if switched_off() or not available():
        return False
    if jnp.dtype(qc.dtype) not in _TARGETS or wc.dtype != qc.dtype or cc.dtype != qc.dtype or qc.shape[-3] == 0:
        return False
    return len(jax.devices("cpu")) == 1


def evaluate_traced(quat_control: Array, numerator_control: Array, origins: Array, t: Array, mode: str,
                    body_points: Array | None = None) -> tuple[Array, Array] | Array:
    """:func:`evaluate` for traced code: on CPU the kernel's custom call, on any other
    platform the jitted JAX programs (``jax.lax.platform_dependent``, decided when XLA
    compiles). Derivatives (``jvp``, ``grad``, ``jacfwd``, ...) are those of the JAX programs
    (a ``custom_jvp``), so they equal the traced JAX programs' to rounding; under ``vmap``
    over the parameters, over the motions, or over both (each motion at its own) the kernel
    runs once on the whole batch, as it does under a vmap over body points alone (a
    ``custom_vmap`` rule); a vmap over body points with motions or parameters runs the JAX
    programs. ``t`` and ``body_points (*p, 3)`` are cast to the motion's dtype."""
    dtype = quat_control.dtype
    body = np.zeros((0, 3), dtype) if body_points is None else jnp.asarray(body_points, dtype)
    out = _traced(mode)(quat_control, numerator_control, origins, jnp.asarray(t, dtype), body.reshape(-1, 3))
    return _point_sets(out, body) if mode == "points" else out


def _point_sets(points: Array, body: Array) -> Array:
    """The kernel's points ``(..., P, 3)`` of the flattened ``body (*p, 3)`` as ``(..., *p, 3)``."""
    return points.reshape(points.shape[:-2] + body.shape[:-1] + (3,))


def _programs(qc, wc, cc, t, body, mode: str, per_motion: bool = False):
    """The jitted JAX programs of ``_motion``: what the kernel computes, in its layout
    (``per_motion``: vmapped over the motions' batch axes, each with its own parameters)."""
    if per_motion:
        one = functools.partial(_programs, mode=mode)
        for _ in range(qc.ndim - 3):
            one = jax.vmap(one, in_axes=(0, 0, 0, 0, None))
        return one(qc, wc, cc, t, body)
    if mode == "points":
        return _motion._points_at(qc, wc, cc, t, body)
    return _motion._frame_program(qc, wc, cc, t, mode)


def _kernel_call(qc, wc, cc, t, body, mode: str, per_motion: bool = False):
    """The kernel's outputs for ``mode``: an array, or (position, quaternion) for "pose"."""
    position, quaternion, points = _evaluate(qc, wc, cc, t, body, mode, per_motion)
    if mode == "pose":
        return position, quaternion
    return position if mode == "position" else quaternion if mode == "quaternion" else points


@functools.cache
def _traced(mode: str, per_motion: bool = False):
    """The traced evaluation of one mode: a custom_jvp (the JAX programs' derivatives)
    around a custom_vmap (the batching rule below) around the platform switch. The
    parameters are shared by the motions, or (``per_motion``) ``t (*b, *s)`` gives each
    motion its own."""

    def on_platform(qc, wc, cc, t, body):
        return jax.lax.platform_dependent(
            qc, wc, cc, t, body, cpu=functools.partial(_kernel_call, mode=mode, per_motion=per_motion),
            default=functools.partial(_programs, mode=mode, per_motion=per_motion))

    batched = jax.custom_batching.custom_vmap(on_platform)

    @batched.def_vmap
    def _rule(axis_size, in_batched, qc, wc, cc, t, body):
        # custom_vmap puts every batched axis first. The kernel evaluates each motion of
        # its batch at every parameter (shared), or at its own (per motion). A batch of
        # parameters alone, shared, lands behind the motions' own batch axes (moved to the
        # front); a batch of motions is the kernel's leading batch axis, at parameters of
        # their own where those are batched too (or per motion already), shared ones
        # repeated for each. A batch of body points alone is one call on all of them (the
        # batch axis moved to the front). Other combinations (body points batched with
        # motions or parameters; per motion, a batch of parameters alone) run the JAX
        # programs, vmapped.
        qc_b, wc_b, cc_b, t_b, body_b = in_batched

        def stacked(a, is_batched):
            return a if is_batched else jnp.broadcast_to(a, (axis_size,) + a.shape)

        motions_b = qc_b or wc_b or cc_b
        lead = qc.ndim - 3 - int(qc_b)  # the motions' own batch axes
        if body_b and not (motions_b or t_b):  # body (A, P, 3): the A * P points at once
            out = batched(qc, wc, cc, t, body.reshape(-1, 3))  # (*b, *t, A * P, 3)
            out = jnp.moveaxis(out.reshape(out.shape[:-2] + body.shape[:2] + (3,)), -3, 0)
        elif body_b or (per_motion and not motions_b):
            axes = tuple(0 if b else None for b in in_batched)
            programs = functools.partial(_programs, mode=mode, per_motion=per_motion)
            out = jax.vmap(programs, in_axes=axes)(qc, wc, cc, t, body)
        elif not motions_b:  # shared parameters, batched
            out = jax.tree.map(lambda a: jnp.moveaxis(a, lead, 0), batched(qc, wc, cc, t, body))
        elif not (t_b or per_motion):  # a batch of motions at shared parameters
            out = batched(stacked(qc, qc_b), stacked(wc, wc_b), stacked(cc, cc_b), t, body)
        else:  # a batch of motions, each at parameters of its own
            qc, wc, cc = stacked(qc, qc_b), stacked(wc, wc_b), stacked(cc, cc_b)
            if not per_motion:  # t (B, *s): repeat each row for the motions' own batch axes
                t = jnp.broadcast_to(jnp.expand_dims(t, tuple(range(1, 1 + lead))), qc.shape[:-3] + t.shape[1:])
            out = _traced(mode, True)(qc, wc, cc, stacked(t, t_b), body)
        return out, jax.tree.map(lambda _: True, out)

    @jax.custom_jvp
    def traced(qc, wc, cc, t, body):
        return batched(qc, wc, cc, t, body)

    @traced.defjvp
    def _jvp(primals, tangents):
        return jax.jvp(functools.partial(_programs, mode=mode, per_motion=per_motion), primals, tangents)

    return traced


@functools.cache
def _eager_evaluation(mode: str):
    """The jitted program of :func:`evaluate` for one mode, ``f(qc, wc, cc, t, body)``."""

    def run(qc, wc, cc, t, body):  # body None: no points
        body = jnp.zeros((0, 3), qc.dtype) if body is None else jnp.asarray(body, qc.dtype)
        t = jnp.asarray(t, qc.dtype)
        out = _kernel_call(qc, wc, cc, t, body.reshape(-1, 3), mode)
        return _point_sets(out, body) if mode == "points" else out

    return jax.jit(run)


def _evaluate(qc, wc, cc, t, body, mode, per_motion=False) -> tuple:
    """The kernel's three outputs. ``t`` is shared by the motions (every motion at every
    parameter: ``(*b, *t.shape, ...)``), or, ``per_motion``, ``(*b, *s)``: motion i at its
    own parameters ``t[i]``, ``(*b, *s, ...)``."""
    batch, dtype = qc.shape[:-3], qc.dtype
    lead = batch + (t.shape[len(batch):] if per_motion else t.shape)
    code = _MODES[mode]
    sizes = (3 if code & 1 else 0, 4 if code & 2 else 0)
    shapes = (
        *(jax.ShapeDtypeStruct(lead + (d,) if d else (0,), dtype) for d in sizes),
        jax.ShapeDtypeStruct(lead + (body.shape[0], 3) if mode == "points" else (0,), dtype),
    )
    call = jax.ffi.ffi_call(_TARGETS_EVALUATE[jnp.dtype(dtype)][0], shapes)
    return call(qc, wc, cc, t.reshape(-1), body, mode=np.int64(code), t_per_motion=per_motion)
