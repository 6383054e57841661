"""Collision queries against dense sampling of the signed distance, exact roots, tangential
contacts, contacts at knots, batching, and the root finder itself."""

import dataclasses
from math import comb

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import SmoothMotion
from scipy.optimize import brentq

import jaxmotion as jm
from jaxmotion._roots import bernstein_to_power, roots_unit_interval

# compiled once per degree and batch shape; called eagerly, each of its operations (the
# refinement loops included) would be compiled on its own for every new shape
roots_jit = jax.jit(roots_unit_interval)
_EPS = np.finfo(np.float64).eps


def _bernstein_from_roots(roots, lead=1.0):
    a = (np.poly1d(roots, r=True) * lead).coeffs[::-1]
    d = len(a) - 1
    return np.array([sum(comb(k, i) / comb(d, i) * a[i] for i in range(k + 1)) for k in range(d + 1)])


# atol: 10x the measured error (rtol 0). Simple roots: 6.8e-15 measured; the cluster of 8:
# 3.1e-12. Double and triple roots: measured 0 to 3e-16, but the rounded coefficients only
# determine such a root to ~sqrt(eps) = 1.5e-8, hence 1e-7.
@pytest.mark.parametrize("roots,expected,direction,atol", [
    ([0.1, 0.3, 0.6, 0.9], [0.1, 0.3, 0.6, 0.9], [-1, 1, -1, 1], 7e-14),
    ([0.5, 0.5, 2.0, 3.0], [0.5], [0], 1e-7),                       # double root: tangential
    ([0.2, 0.2, 0.7, 0.7], [0.2, 0.7], [0, 0], 1e-7),
    ([-1.0, 2.0, 3.0, 4.0], [], [], 0.0),                           # no root in [0, 1]
    ([0.0, 0.3, 1.5, -0.5], [0.0, 0.3], [1, -1], 7e-14),            # root at an end
    ([0.5, 0.5, 0.5, 2.0], [0.5], [0], 1e-7),                       # triple root: crossing, slope 0
    ([0.11, 0.12, 0.13, 0.14, 0.5, 0.51, 0.9, 0.99], [0.11, 0.12, 0.13, 0.14, 0.5, 0.51, 0.9, 0.99], None, 3e-11),
])
def test_roots_of_known_polynomials(roots, expected, direction, atol):
    c = jnp.asarray(_bernstein_from_roots(roots, lead=3.0))
    r, d = roots_jit(c)
    got = np.asarray(r)[~np.isnan(np.asarray(r))]
    np.testing.assert_allclose(got, expected, rtol=0, atol=atol)
    if direction is not None:
        assert list(np.asarray(d)[: len(expected)]) == direction


def test_random_polynomials_all_roots_found_and_exclusion_is_sound():
    rng = np.random.default_rng(0)
    count, found = 0, 0
    for d in (4, 8):
        c = rng.normal(size=(4000, d + 1))
        r, _ = roots_jit(jnp.asarray(c))
        r = np.asarray(r)
        power = np.asarray(bernstein_to_power(jnp.asarray(c[:400])))
        a = np.array([np.polynomial.polynomial.Polynomial(ai).roots() for ai in power])
        for ci, ai, ri in zip(c[:400], a, r[:400]):
            real = np.sort(ai.real[(np.abs(ai.imag) < 1e-9) & (ai.real >= 0) & (ai.real <= 1)])
            got = np.sort(ri[~np.isnan(ri)])
            count += real.size
            found += got.size
            np.testing.assert_allclose(got, real, rtol=0, atol=1e-11)  # measured 1.4e-12 (degree 8)
        # exclusion (all coefficients of one sign) only where no root exists
        one_sign = np.all(c > 0, -1) | np.all(c < 0, -1)
        assert np.all(np.isnan(r[one_sign]))
    assert count == found and count > 500


def _random_motion(seed, h=0.35, n=9, batch=()):
    rng = np.random.default_rng(seed)
    motions = [SmoothMotion(rng) for _ in range(int(np.prod(batch)) or 1)]
    data = [m.samples(h, n, start=0.2 * i) for i, m in enumerate(motions)]
    pos = np.array([d[0] for d in data]).reshape(batch + (n, 3))
    quat = np.array([d[1] for d in data]).reshape(batch + (n, 4))
    return jm.interpolate(pos, quat, throw=False)


def _sign_changes(values):
    """Indices i where dense samples (T,) change sign between values[i] and values[i + 1]."""
    s = np.sign(values)
    return np.flatnonzero(s[:-1] * s[1:] < 0)


def _check_against_reference(t, dist, distance_at, found, first, atol):
    """Crossings ``found`` and first contacts ``first (P,)`` of P points against a reference
    that shares no code with the root finder: the signed distances ``dist (P, T)`` at the
    dense parameters ``t`` bracket every root (asserted: away from its sign changes, the
    local minima of a point's |distance| exceed two of its largest steps between samples,
    so no tangency or pair of roots hides between two samples), and scipy's brentq on
    ``distance_at(p, x)`` (point p at parameter x, through the motion's public evaluation)
    finds the root in each bracket. The first contact is then bracketed from both sides: no
    dense sample before it has changed sign, and it is brentq's first root; +inf where no
    sample changes sign. Returns the number of roots."""
    assert np.asarray(found.valid).all()
    ts, ds = np.asarray(found.t), np.asarray(found.direction)
    j = np.arange(ts.shape[-2])[:, None]
    # segment j reports its roots in (j, j + 1] (segment 0 in [0, 1]), NaN after them
    in_segment = ((ts > j) | ((j == 0) & (ts >= 0))) & (ts <= j + 1)
    assert np.all(np.isnan(ts) | in_segment)
    assert np.all(np.isnan(ts[..., :-1]) <= np.isnan(ts[..., 1:]))
    assert np.all(ds[np.isnan(ts)] == 0)
    total = 0
    for p in range(first.shape[0]):
        idx = _sign_changes(dist[p])
        size = np.abs(dist[p])
        dips = np.flatnonzero((size <= np.r_[np.inf, size[:-1]]) & (size <= np.r_[size[1:], np.inf]))
        dips = np.setdiff1d(dips, np.r_[idx, idx + 1])  # local minima of |distance| off the sign changes
        assert np.all(size[dips] > 2 * np.abs(np.diff(dist[p])).max()), (p, t[dips], size[dips])
        keep = ~np.isnan(ts[p].ravel())
        got, direction = ts[p].ravel()[keep], ds[p].ravel()[keep]
        refs = np.array([brentq(lambda x: distance_at(p, x), t[i], t[i + 1], xtol=1e-15, rtol=4 * _EPS)
                         for i in idx])
        assert got.size == refs.size, (p, got, refs)  # none missed, none extra
        np.testing.assert_allclose(got, refs, rtol=0, atol=atol, err_msg=f"point {p}")
        np.testing.assert_array_equal(direction, np.sign(dist[p, idx + 1]), err_msg=f"point {p}")
        assert np.all(np.sign(dist[p, t < first[p]]) == np.sign(dist[p, 0])), (p, first[p])
        if idx.size:
            assert abs(first[p] - refs[0]) <= atol, (p, first[p], refs[0])
        else:
            assert first[p] == np.inf, (p, first[p])
        total += idx.size
    return total


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_moving_points_against_dense_sampling_and_brentq(seed):
    motion = _random_motion(seed)
    rng = np.random.default_rng(100 + seed)
    points = rng.normal(size=(24, 3))
    normal = rng.normal(size=3)
    centre = np.asarray(motion.position(jnp.asarray([motion.num_segments / 2.0])))[0]
    offset = float(normal @ centre + 0.3 * rng.normal())
    t = np.linspace(0.0, motion.num_segments, 40001)
    dist = (np.asarray(motion.points(t, points)) @ normal - offset).T  # (P, T)

    def distance_at(p, x):
        return float(np.asarray(motion.points(np.array([x]), points[p : p + 1]))[0, 0] @ normal - offset)

    found = jm.crossings(motion, points, normal, offset)
    first = np.asarray(jm.first_contact(motion, points, normal, offset))
    # roots exact to rounding: measured 2.2e-15 (2.5 ulp of t ~ 6) over seeds 0-2
    total = _check_against_reference(t, dist, distance_at, found, first, atol=2e-14)
    assert total >= 20
    assert np.isinf(first).sum() >= {0: 0, 1: 6, 2: 1}[seed]  # points that never reach the plane


def test_moving_plane_against_dense_sampling_and_brentq():
    motion = _random_motion(3)
    rng = np.random.default_rng(7)
    normal, offset = np.array([0.3, -0.5, 0.8]), 0.2
    centres = np.asarray(motion.position(jnp.linspace(0, motion.num_segments, 9)))
    points = centres + rng.normal(scale=1.0, size=centres.shape)
    t = np.linspace(0.0, motion.num_segments, 40001)
    rot, v = np.asarray(motion.rotation(t)), np.asarray(motion.position(t))
    n_world = np.einsum("tij,j->ti", rot, normal)
    reach = np.einsum("ti,pi->pt", n_world, points) - np.sum(n_world * v, -1)[None]  # (P, T): distance + offset

    def at(offset):
        def distance_at(p, x):
            r = np.asarray(motion.rotation(np.array([x])))[0] @ normal
            return float(r @ (points[p] - np.asarray(motion.position(np.array([x])))[0]) - offset)
        return distance_at

    found = jm.crossings_moving_plane(motion, normal, offset, points)
    first = np.asarray(jm.first_contact_moving_plane(motion, normal, offset, points))
    # degree-8 roots: measured 1.1e-14 (point 7, slope -2.5)
    assert _check_against_reference(t, reach - offset, at(offset), found, first, atol=1e-13) >= 11
    # an offset beyond every point: the plane never reaches one (all +inf, no crossings)
    far = float(np.abs(reach).max()) + 0.5
    found = jm.crossings_moving_plane(motion, normal, far, points)
    first = np.asarray(jm.first_contact_moving_plane(motion, normal, far, points))
    assert _check_against_reference(t, reach - far, at(far), found, first, atol=1e-13) == 0
    assert np.isinf(first).all()


def test_tangential_contact_and_contact_at_a_knot():
    motion = _random_motion(4)
    normal = np.array([0.0, 0.0, 1.0])
    point = np.zeros((1, 3))
    # the origin's height has a local extremum inside a segment: touch the plane there
    t = np.linspace(0.0, motion.num_segments, 200001)
    z = np.asarray(motion.position(t))[:, 2]
    interior = np.flatnonzero(np.diff(np.sign(np.diff(z))) != 0)[0] + 1
    f = lambda x: float(np.asarray(motion.velocity(np.array([x])))[0, 2])
    t_touch = brentq(f, t[interior - 1], t[interior + 1], xtol=1e-15, rtol=4 * _EPS)
    z_touch = float(np.asarray(motion.position(np.array([t_touch])))[0, 2])
    c = jm.crossings(motion, point, normal, z_touch)
    got = np.asarray(c.t[0]).ravel()
    assert np.sum(~np.isnan(got)) == 1  # touched once, not split into two crossings
    k = np.nanargmin(np.abs(got - t_touch))
    # the level z_touch is z(t_touch) to rounding (1e-16), which moves a double root by
    # ~sqrt(1e-16 / z'') ~ 1e-8 (measured here: 0, the finder lands on the extremum)
    assert abs(got[k] - t_touch) <= 1e-7
    assert np.asarray(c.direction[0]).ravel()[k] == 0
    assert abs(float(jm.first_contact(motion, point, normal, z_touch)[0]) - t_touch) <= 1e-7
    # on the plane exactly at knot 2 (crossing upwards): reported once, at t = 2, and first
    z_knot = float(np.asarray(motion.position(np.array([2.0])))[0, 2])
    assert np.all(z[t < 2.0] < z_knot)
    c = jm.crossings(motion, point, normal, z_knot)
    got = np.asarray(c.t[0]).ravel()
    at_knot = np.abs(got - 2.0) <= 1e-14  # measured: exactly 2
    assert np.sum(at_knot) == 1 and np.asarray(c.direction[0]).ravel()[at_knot][0] == 1
    assert abs(float(jm.first_contact(motion, point, normal, z_knot)[0]) - 2.0) <= 1e-14


def test_batched_equals_unbatched_and_jit():
    motion = _random_motion(5, batch=(3,))
    points = np.random.default_rng(1).normal(size=(5, 3))
    normal, offset = np.array([1.0, 0.2, -0.3]), 0.1
    batched = jm.crossings(motion, points, normal, offset)
    for b in range(3):
        alone = jm.crossings(jax.tree.map(lambda x: x[b], motion), points, normal, offset)
        np.testing.assert_array_equal(np.asarray(batched.t[b]), np.asarray(alone.t))
        np.testing.assert_array_equal(np.asarray(batched.direction[b]), np.asarray(alone.direction))
    first = np.asarray(jm.first_contact(motion, points, normal, offset))
    # the earliest crossing of each motion and point, +inf where there is none (measured: equal)
    earliest = np.min(np.nan_to_num(np.asarray(batched.t), nan=np.inf), axis=(-1, -2))
    assert np.isinf(earliest).sum() == 5 and np.isfinite(earliest).sum() == 10
    np.testing.assert_allclose(first, earliest, rtol=0, atol=1e-14)
    jitted = jax.jit(jm.first_contact)(motion, points, normal, offset)
    np.testing.assert_allclose(np.asarray(jitted), first, rtol=0, atol=1e-14)  # jit fuses differently (measured: equal)
    planes = jax.vmap(jm.first_contact, in_axes=(None, None, 0, 0))(motion, points, np.eye(3), np.zeros(3))
    assert planes.shape == (3, 3, 5)
    for k in range(3):  # each plane as its own query (measured: equal)
        alone = jm.first_contact(motion, points, np.eye(3)[k], 0.0)
        np.testing.assert_allclose(np.asarray(planes[k]), np.asarray(alone), rtol=0, atol=1e-14)


def test_a_tuned_motion_reuses_the_query_traced_for_the_bare_motion(monkeypatch):
    """The query does not read the tuning report, so a motion that carries one (here a
    stand-in pytree of arrays) runs the program traced and compiled for the bare motion:
    a counter in the traced polynomial set-up (it runs once per trace, never when a
    compiled program is reused) sees one trace for both calls."""
    from jaxmotion import _contact

    traces = []
    original = _contact._point_plane_coefficients

    def counted(*args):
        traces.append(args[0])
        return original(*args)

    monkeypatch.setattr(_contact, "_point_plane_coefficients", counted)
    motion = _random_motion(5)
    points, normal = np.random.default_rng(2).normal(size=(3, 3)), np.array([0.0, 0.0, 1.0])
    bare = jm.first_contact(motion, points, normal, 0.1)
    assert len(traces) == 1 and traces[0].tuning is None
    tuned = dataclasses.replace(motion, tuning={"objective": jnp.ones(4), "tangents": jnp.zeros((2, 3))})
    np.testing.assert_array_equal(np.asarray(jm.first_contact(tuned, points, normal, 0.1)), np.asarray(bare))
    jm.first_contact(motion, points, normal, 0.2)  # another plane: the same program too
    assert len(traces) == 1


def test_bad_inputs_name_the_argument():
    motion = _random_motion(6)
    with pytest.raises(ValueError, match="normal: expected shape \\(3,\\)"):
        jm.first_contact(motion, np.zeros((2, 3)), np.ones(2), 0.0)
    with pytest.raises(ValueError, match="normal: expected a non-zero vector"):
        jm.first_contact(motion, np.zeros((2, 3)), np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="points: expected shape \\(P, 3\\)"):
        jm.first_contact(motion, np.zeros(3), np.ones(3), 0.0)
    with pytest.raises(ValueError, match="points: expected finite coordinates"):
        jm.first_contact(motion, np.array([[0, 0, np.nan]]), np.ones(3), 0.0)
    with pytest.raises(ValueError, match="offset: expected a scalar"):
        jm.first_contact_moving_plane(motion, np.ones(3), np.zeros(2), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="normal, offset: expected finite values"):
        jm.crossings(motion, np.zeros((2, 3)), np.array([0.0, np.inf, 1.0]), 0.0)
    with pytest.raises(ValueError, match="normal, offset: expected finite values"):
        jm.crossings_moving_plane(motion, np.ones(3), np.nan, np.zeros((2, 3)))


def test_a_root_within_rounding_of_an_end_is_not_excluded():
    """Bernstein coefficients all negative, the last -2.2e-16: p(1) is zero to rounding, a
    root at the segment's end (seen on a contact exactly at a knot). The convex-hull
    exclusion must not drop it; a clear one-signed row is still excluded."""
    c = jnp.array([[-0.388, -0.254, -0.14, -0.054, -2.2e-16], [-0.388, -0.254, -0.14, -0.054, -1e-3]])
    roots, direction = roots_jit(c)
    np.testing.assert_allclose(np.asarray(roots[0, 0]), 1.0, atol=1e-15)
    assert np.isnan(np.asarray(roots[1])).all()


def _central_jacobian(f, x, h):
    x = np.asarray(x, np.float64)
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e.flat[k] = h
        cols.append((np.asarray(f(jnp.asarray(x + e))) - np.asarray(f(jnp.asarray(x - e)))) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("degree", [4, 8])
def test_root_derivatives_match_finite_differences_in_both_modes(degree):
    """The implicit-function rule against central differences of the roots themselves, on
    random polynomials whose roots in [0, 1] are simple and apart (so that they move
    smoothly); forward and reverse mode agree; NaN entries carry derivative 0."""
    rng = np.random.default_rng(degree)
    c = rng.normal(size=(200, degree + 1))
    roots_of = jax.jit(lambda c: roots_unit_interval(c)[0])
    r = np.asarray(roots_of(jnp.asarray(c)))
    keep = np.array([row[~np.isnan(row)].size > 0 and np.diff(np.r_[0.0, row[~np.isnan(row)], 1.0]).min() >= 0.02
                     for row in r])
    # every program runs on all 200 rows (one shape: each compiled once), the kept rows compared
    rev = np.asarray(jax.jit(jax.vmap(jax.jacrev(roots_of)))(jnp.asarray(c)))[keep]  # (K, d, d+1)
    fwd = np.asarray(jax.jit(jax.vmap(jax.jacfwd(roots_of)))(jnp.asarray(c)))[keep]
    np.testing.assert_allclose(rev, fwd, rtol=1e-9, atol=1e-13)
    h = 1e-5  # the roots carry rounding noise of ~1e-13 / |p'|: a smaller step amplifies it
    fd = np.stack([(np.asarray(roots_of(jnp.asarray(c + h * e))) - np.asarray(roots_of(jnp.asarray(c - h * e))))
                   / (2 * h) for e in np.eye(degree + 1)], axis=-1)[keep]
    r = r[keep]
    found = ~np.isnan(r)
    np.testing.assert_allclose(rev[found], fd[found], rtol=1e-5, atol=1e-7)
    assert np.all(rev[~found] == 0)
    assert found.sum() >= 40


def test_a_tangential_root_has_a_finite_zero_derivative():
    """A double root is not a differentiable function of the coefficients (it splits or
    vanishes); its derivative is 0, never NaN or inf, and the simple root beside it keeps
    its own (compared with the closed form for p = 3 (s - 0.5)^2 (s - 0.8) (s - 2))."""
    c = jnp.asarray(_bernstein_from_roots([0.5, 0.5, 0.8, 2.0], lead=3.0))
    r, d = roots_jit(c)
    assert list(np.asarray(d)[:2]) == [0, -1]
    jac = np.asarray(jax.jit(jax.jacrev(lambda c: roots_unit_interval(c)[0]))(c))
    assert np.all(jac[0] == 0) and np.all(np.isfinite(jac))
    # dx = -B(x) / p'(x) at the simple root x = 0.8: p'(0.8) = 3 (0.3)^2 (0.8 - 2)
    x, deg = 0.8, 4
    basis = np.array([comb(deg, k) * x**k * (1 - x) ** (deg - k) for k in range(deg + 1)])
    np.testing.assert_allclose(jac[1], -basis / (3 * 0.3**2 * (0.8 - 2.0)), rtol=1e-9)


def test_first_contact_is_differentiable_in_the_plane_and_the_poses():
    """Reverse-mode gradients of first_contact through the root finder and the construction:
    against d t*/d offset = 1 / (n . v'(t*)) (the contact condition n . x(t*) = offset), and
    against central differences in the poses' positions (interpolate traced under grad)."""
    rng = np.random.default_rng(11)
    pos, quat, *_ = SmoothMotion(rng).samples(0.35, 9)
    point = np.array([[0.2, -0.1, 0.3]])
    normal = np.array([0.3, -0.5, 0.8])
    motion = jm.interpolate(pos, quat)
    height = np.asarray(motion.points(jnp.linspace(0.0, 8.0, 801), point))[:, 0] @ normal
    offset = float(height[0] + 0.6 * (height.max() - height[0]) if height.max() > height[0] + 0.1
                   else height[0] - 0.6 * (height[0] - height.min()))
    t_star = float(jm.first_contact(motion, point, normal, offset)[0])
    assert 0.0 < t_star < 8.0
    d_offset = float(jax.jit(jax.grad(lambda o: jm.first_contact(motion, point, normal, o)[0]))(offset))
    v_t = jax.jit(jax.jacfwd(lambda t: motion.points(t, point)[0] @ jnp.asarray(normal)))(jnp.asarray(t_star))
    np.testing.assert_allclose(d_offset, 1.0 / float(v_t), rtol=1e-9)

    contact = jax.jit(lambda p: jm.first_contact(jm.interpolate(p, quat), point, normal, offset)[0])
    grad = np.asarray(jax.grad(contact)(jnp.asarray(pos)))
    fd = _central_jacobian(contact, pos, 1e-6).reshape(pos.shape)
    assert np.abs(grad).max() > 1e-3
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7)
