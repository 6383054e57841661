"""Sampled smooth motions with exact derivatives, and reference implementations."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mpmath
import numpy as np


def qmul(p, q):
    p0, p1, p2, p3 = np.moveaxis(p, -1, 0)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    return np.stack([
        p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
        p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
        p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
        p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
    ], axis=-1)


def qexp(v):
    """exp of the pure quaternion (0, v): (cos|v|, sin|v| v/|v|)."""
    a = np.linalg.norm(v, axis=-1, keepdims=True)
    sinc = np.where(a > 1e-12, np.sin(a) / np.where(a > 1e-12, a, 1.0), 1.0 - a * a / 6)
    return np.concatenate([np.cos(a), sinc * v], axis=-1)


class SmoothMotion:
    """A random smooth rigid motion: position a trigonometric curve, orientation
    Q(s) = exp(θ(s)) ⊗ Q_ref with θ a polynomial. Derivatives by complex-step-free
    central differences of order 8 (accurate to ~1e-13)."""

    def __init__(self, rng: np.random.Generator, scale: float = 1.0):
        self.a = rng.normal(size=(3, 3)) * scale
        self.f = rng.uniform(0.5, 2.0, size=(3,))
        self.c = rng.normal(size=(3, 3)) * 0.8
        q = rng.normal(size=4)
        self.qref = q / np.linalg.norm(q)

    def position(self, s):
        s = np.asarray(s)[..., None]
        return self.a[0] * np.sin(self.f * s) + self.a[1] * np.cos(0.7 * self.f * s) + self.a[2] * s**2 * 0.3

    def quaternion(self, s):
        s = np.asarray(s)[..., None]
        theta = self.c[0] * s + self.c[1] * s**2 * 0.5 + self.c[2] * np.sin(s)
        return qmul(qexp(0.5 * theta), np.broadcast_to(self.qref, theta.shape[:-1] + (4,)))

    @staticmethod
    def _diff(f, s, h=1e-3):
        w = [1 / 280, -4 / 105, 1 / 5, -4 / 5, 0, 4 / 5, -1 / 5, 4 / 105, -1 / 280]
        return sum(wk * f(s + (k - 4) * h) for k, wk in enumerate(w)) / h

    def samples(self, h: float, n: int, start: float = 0.0):
        """Poses at s_j = start + j h and exact derivatives per unit knot (d/dj = h d/ds)."""
        s = start + h * np.arange(n)
        return (self.position(s), self.quaternion(s),
                h * self._diff(self.position, s), h * self._diff(self.quaternion, s))


def exact_pair(q0, q1, q2, u0, u2) -> np.ndarray:
    """50-digit solution of Q2 = a u0 + b u2 + c Q0 + d Q1 (docs/theory.md, §2) -> (ρ1, σ0, σ2, λ1) =
    (d / (1 - c), 2a / c, 2b, -c), from the inputs as given (floats, or mpmath numbers)."""
    mpmath.mp.dps = 50
    mp = [[x if isinstance(x, mpmath.mpf) else mpmath.mpf(float(x)) for x in v] for v in (u0, u2, q0, q1, q2)]
    a = mpmath.matrix([[v[r] for v in mp[:4]] for r in range(4)])
    aa, b, c, d = mpmath.lu_solve(a, mpmath.matrix(mp[4]))
    return np.array([float(d / (1 - c)), float(2 * aa / c), float(2 * b), float(-c)])


def exact_off_subspace(q0, q1, q2, u0, u2) -> np.ndarray:
    """50-digit distances of Q0 and Q1 from S = span(u0, Q2 - Q0, u2), the 3-space of R^4
    that POSES_IN_SUBSPACE tests them against (|n . Q| for the unit normal n of S), from the
    inputs as given."""
    mpmath.mp.dps = 50
    mp0, mp1, mp2, mu0, mu2 = ([mpmath.mpf(float(x)) for x in v] for v in (q0, q1, q2, u0, u2))
    v = [mu0, [b - a for a, b in zip(mp0, mp2)], mu2]
    exact_q = [mp0, mp1]

    def det(x):  # det[u0, Q2 - Q0, u2, x] = n . x, n the (unscaled) normal of S
        return mpmath.det(mpmath.matrix([[v[0][r], v[1][r], v[2][r], x[r]] for r in range(4)]))

    normal = mpmath.sqrt(sum(det([int(i == r) for r in range(4)]) ** 2 for i in range(4)))
    return np.array([float(abs(det(q)) / normal) for q in exact_q])


def stage_inputs(pos, quat, tangents=None, mid_tangents=None) -> tuple:
    """The pure-JAX inputs stage's complete inputs ``(pos, quat, t_even, u_even, t_mid,
    t_mid_estimate, u_mid_estimate)`` of eager ``interpolate(..., throw=False)`` with the
    default estimators (float32's PrecisionWarning silenced: known for slow motions)."""
    import warnings

    import jaxmotion as jm
    from jaxmotion import _interpolate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", jm.PrecisionWarning)
        prepared = _interpolate.prepare_inputs(pos, quat, tangents, None, mid_tangents, throw=False)
        return (prepared[0], *_interpolate._stage_inputs(*prepared, jm.BesselPositions(), jm.ProjectedBessel()))


def exact_default_inputs(quaternions) -> tuple[list, list]:
    """The default inputs of the rotation step in 50 digits, from float quaternions
    ``(n, 4)`` (n >= 5, all finite) as given: unit, sign-aligned Q_j and the ProjectedBessel
    tangents u_j (central rule, ghost poses from the cubic through the four end poses),
    as lists of n rows of 4 mpmath numbers; the reference for the estimates' rounding."""
    mpmath.mp.dps = 50
    q = [[mpmath.mpf(float(x)) for x in row] for row in quaternions]
    q = [[x / mpmath.sqrt(sum(y * y for y in row)) for x in row] for row in q]
    for j in range(1, len(q)):
        if sum(a * b for a, b in zip(q[j], q[j - 1])) < 0:
            q[j] = [-x for x in q[j]]
    n = len(q)
    before = [4 * q[0][c] - 6 * q[1][c] + 4 * q[2][c] - q[3][c] for c in range(4)]
    after = [4 * q[n - 1][c] - 6 * q[n - 2][c] + 4 * q[n - 3][c] - q[n - 4][c] for c in range(4)]
    ext = [before, *q, after]
    u = []
    for j in range(n):
        m = [(ext[j + 2][c] - ext[j][c]) / 2 for c in range(4)]
        d = sum(a * b for a, b in zip(m, q[j]))
        u.append([m[c] - d * q[j][c] for c in range(4)])
    return q, u


def paper_qr_pair(Q0, Q1, Q2, u0, u2):
    """The paper's own route for one pair, straight from Section 4: QR, (6), (12)."""
    F, _ = np.linalg.qr(np.stack([u0, Q2 - Q0, u2], axis=1))
    rho1 = np.linalg.det(np.column_stack([F, Q0])) / np.linalg.det(np.column_stack([F, Q1]))
    dQ0 = rho1 * Q1 - Q0
    dQ1 = Q2 - rho1 * Q1
    D = F.T @ np.stack([u0, dQ0, dQ1, u2], axis=1)
    Di = [np.linalg.det(np.delete(D, i, axis=1)) for i in range(4)]
    sigma0 = 2 * Di[0] / Di[1]
    sigma2 = 2 * Di[3] / Di[2]
    lam1 = Di[1] / Di[2]
    return rho1, sigma0, sigma2, lam1


@functools.cache
def gradient_programs(f, n):
    """The two compiled programs of :func:`check_grads` for f of n arguments, made once per f
    (tests of the same f share them): the jvp at a point along a direction, whose primal
    output also gives the differences' values, and the gradient."""
    jvp = jax.jit(lambda args, dirs: jax.jvp(f, tuple(args), tuple(dirs)))
    return jvp, jax.jit(jax.grad(f, argnums=tuple(range(n))))


def check_grads(f, args, eps=2e-6, rtol=2e-5, atol=1e-9, *, seed=0, count=2, forward=True, reverse=True, fixed=(),
                compile=True, grads=None):
    """Forward (``forward``) and reverse mode (``reverse``) of the scalar ``f(*args)`` against
    Richardson-extrapolated central differences along ``count`` random directions d (the
    construction is strongly nonlinear in q and u, whose system has condition ~6 h^-3, so
    plain differences need tiny steps). Arguments numbered in ``fixed`` are held.

    The points a ± e d (e = eps, eps/2) are formed in float64 on the host, and both
    derivatives are applied to the displacements as rounded (x(e) - x(-e)), not to e d: the
    rounding of a step at large arguments (times ~ 100) cancels out. With ``compile`` the
    values and the jvp come from one compiled jvp program and the gradient from a second,
    shared by calls with the same ``f``; without it ``f`` is called as given (``forward``
    must be False) and the gradient is ``grads`` or ``jax.grad(f)`` called eagerly.
    Returns the largest relative errors of the jvp and of the vjp (None where not checked).
    """
    args = [np.asarray(a, np.float64) for a in args]
    if compile:
        run, grad = gradient_programs(f, len(args))
        value = lambda points: float(run(points, [np.zeros_like(a) for a in args])[0])  # noqa: E731
    else:
        if forward:
            raise ValueError("forward checks need compile=True (the jvp program)")
        grad = lambda *a: jax.grad(f, argnums=tuple(range(len(a))))(*a)  # noqa: E731
        value = lambda points: float(f(*points))  # noqa: E731
    if reverse and grads is None:
        grads = grad(*args)
    rng = np.random.default_rng(seed)
    errors = {"jvp": [], "vjp": []}
    combine = lambda m: (4 * m[1] / eps - m[0] / (2 * eps)) / 3  # noqa: E731  (Richardson)
    for _ in range(count):
        dirs = [rng.normal(size=a.shape) for a in args]
        dirs = [np.zeros_like(d) if k in fixed else d for k, d in enumerate(dirs)]
        points = [[a + e * d for a, d in zip(args, dirs)] for e in (eps, -eps, eps / 2, -eps / 2)]
        values = [value(p) for p in points]
        fd = combine([values[0] - values[1], values[2] - values[3]])
        moves = [[x - y for x, y in zip(points[i], points[i + 1])] for i in (0, 2)]
        checks = []
        if forward:
            checks.append(("jvp", combine([float(run(args, m)[1]) for m in moves])))
        if reverse:
            checks.append(("vjp", combine([sum(float(np.sum(np.asarray(g) * x)) for g, x in zip(grads, m))
                                           for m in moves])))
        for name, val in checks:
            assert np.isfinite(val), name
            np.testing.assert_allclose(val, fd, rtol=rtol, atol=atol, err_msg=name)
            errors[name].append(abs(val - fd) / abs(fd))
    return tuple(max(errors[k]) if errors[k] else None for k in ("jvp", "vjp"))


def closest_distance(curve, t_centre, target, *, rounds: int = 6, k: int = 41):
    """min over t in [t_centre - 1/2, t_centre + 1/2] of dist(curve(t), target), by nested grids.

    ``curve(t) -> (..., len(t), d)`` with batch axes matching ``t_centre (..., P)`` and
    ``target (..., P, d)``; returns ``(..., P)``. Each round shrinks the window around the best
    sample by (k-1)/2, so the parameter is resolved to about 20^-rounds.
    """
    centre = np.asarray(t_centre, dtype=np.float64)
    half = 0.5
    for _ in range(rounds):
        grid = centre[..., None] + np.linspace(-half, half, k)  # (..., P, k)
        shape = grid.shape
        values = np.asarray(curve(grid.reshape(shape[:-2] + (-1,)))).reshape(shape + (-1,))
        dist = np.linalg.norm(values - np.asarray(target)[..., None, :], axis=-1)
        best = np.take_along_axis(grid, dist.argmin(axis=-1)[..., None], axis=-1)[..., 0]
        centre, half = best, 2 * half / (k - 1)
    return dist.min(axis=-1)


class CompileCounter:
    """Counts the programs JAX traces and compiles inside a ``with`` block (jax.monitoring's
    compile events): ``traces`` and ``compiles``, zero when every call hit a compiled program."""

    _TRACE = "/jax/core/compile/jaxpr_trace_duration"
    _COMPILE = "/jax/core/compile/backend_compile_duration"

    def __enter__(self) -> CompileCounter:
        self.traces = self.compiles = 0
        jax.monitoring.register_event_duration_secs_listener(self._listen)
        return self

    def _listen(self, event: str, duration: float, **kwargs) -> None:
        self.traces += event == self._TRACE
        self.compiles += event == self._COMPILE

    def __exit__(self, *exc) -> None:
        from jax._src import monitoring

        monitoring.unregister_event_duration_listener(self._listen)


def tuning_state(pos, quat, t, u, t_ref, u_ref, tangent_scale=1.0, quat_tangent_scale=0.1):
    """The TuningState that objectives see for the motion built from tangents t (n, 3) at every
    pose and u (m+1, 4) at the even poses, every pair counted (its motion: ``.motion``): the
    state tune's solver builds (``_tune._state``)."""
    from jaxmotion._tune import _state

    scales = (jnp.asarray(tangent_scale), jnp.asarray(quat_tangent_scale))
    return _state(pos, quat, t, u, t_ref, u_ref, scales, jnp.ones(quat.shape[0] // 2, bool))
