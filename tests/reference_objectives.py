"""Objective values written from their definitions, sharing nothing with the package but the
motion's control points.

Each segment is turned into power-basis polynomials, its image X = (v, L vec R) and the
derivatives of X follow from the quotient rule, the angular acceleration from R'' R^T
(R' = [ω]x R), and integrals from Gauss–Legendre rules of any order or scipy's adaptive
quadrature.
"""

from math import comb

import numpy as np
from scipy.integrate import quad


def _power_basis(control):
    """Bernstein control points (d+1, k) -> power-basis coefficients (d+1, k) in s."""
    d = control.shape[0] - 1
    out = np.zeros_like(control)
    for i in range(d + 1):
        for r in range(i, d + 1):
            out[r] += comb(d, i) * comb(d - i, r - i) * (-1) ** (r - i) * control[i]
    return out


def _jet(control, s):
    """(f, f', f'') of a Bézier curve at s (K,): three arrays (K, k)."""
    c = _power_basis(np.asarray(control, np.float64))
    P = np.polynomial.polynomial
    return tuple(P.polyval(s, P.polyder(c, m, axis=0) if m else c).T for m in range(3))


def _product(a, b):
    return (a[0] * b[0], a[1] * b[0] + a[0] * b[1], a[2] * b[0] + 2 * a[1] * b[1] + a[0] * b[2])


def _quotient(f, g):
    """(f/g, (f/g)', (f/g)'') from the jets of f and of a scalar g (trailing axis 1)."""
    f0, f1, f2 = f
    g0, g1, g2 = g
    return (f0 / g0, (f1 * g0 - f0 * g1) / g0**2,
            f2 / g0 - 2 * f1 * g1 / g0**2 - f0 * g2 / g0**2 + 2 * f0 * g1**2 / g0**3)


def _component(jet, i):
    return tuple(x[:, i:i + 1] for x in jet)


def _add(*jets, signs=None):
    signs = signs or (1,) * len(jets)
    return tuple(sum(s * j[k] for s, j in zip(signs, jets)) for k in range(3))


def segment_jets(qc, wc, s, length_scale):
    """X, X', X'' (K, 12) of the image (v, L vec R) of one segment, and R, R'' (K, 3, 3)."""
    q = _jet(qc, s)
    w = _jet(wc, s)
    c = [_component(q, i) for i in range(4)]
    sq = [[_product(c[i], c[j]) for j in range(4)] for i in range(4)]
    norm = _add(*(sq[i][i] for i in range(4)))
    two = lambda jet: tuple(2 * x for x in jet)  # noqa: E731
    # R = M(q) / |q|^2 with M the rotation of a unit quaternion times |q|^2 (scalar first)
    m = [
        [_add(sq[0][0], sq[1][1], sq[2][2], sq[3][3], signs=(1, 1, -1, -1)),
         two(_add(sq[1][2], sq[0][3], signs=(1, -1))), two(_add(sq[1][3], sq[0][2]))],
        [two(_add(sq[1][2], sq[0][3])), _add(sq[0][0], sq[1][1], sq[2][2], sq[3][3], signs=(1, -1, 1, -1)),
         two(_add(sq[2][3], sq[0][1], signs=(1, -1)))],
        [two(_add(sq[1][3], sq[0][2], signs=(1, -1))), two(_add(sq[2][3], sq[0][1])),
         _add(sq[0][0], sq[1][1], sq[2][2], sq[3][3], signs=(1, -1, -1, 1))],
    ]
    rot = [[_quotient(m[a][b], norm) for b in range(3)] for a in range(3)]
    v = _quotient(w, norm)
    x = [np.concatenate([v[k]] + [length_scale * rot[a][b][k] for a in range(3) for b in range(3)], axis=1)
         for k in range(3)]
    as_matrix = lambda k: np.stack([np.concatenate([rot[a][b][k] for b in range(3)], 1) for a in range(3)], 1)  # noqa: E731
    return x, as_matrix(0), as_matrix(2)


def angular_acceleration(r, ddr):
    """ω' from R and R'': d/ds (R' R^T) = R'' R^T + R' R'^T, whose antisymmetric part is
    [ω']x since R' R'^T is symmetric."""
    a = ddr @ np.swapaxes(r, -1, -2)
    a = 0.5 * (a - np.swapaxes(a, -1, -2))
    return np.stack([a[:, 2, 1], a[:, 0, 2], a[:, 1, 0]], axis=-1)


def _gauss(nodes):
    x, w = np.polynomial.legendre.leggauss(nodes)
    return 0.5 * (x + 1), 0.5 * w


def reference_acceleration_energy(motion, length_scale, nodes):
    s, w = _gauss(nodes)
    return sum(float(w @ np.sum(segment_jets(qc, wc, s, length_scale)[0][2] ** 2, axis=1))
               for qc, wc in zip(np.asarray(motion.quat_control), np.asarray(motion.numerator_control)))


def reference_angular_acceleration(motion, nodes):
    s, w = _gauss(nodes)
    total = 0.0
    for qc, wc in zip(np.asarray(motion.quat_control), np.asarray(motion.numerator_control)):
        _, r, ddr = segment_jets(qc, wc, s, 1.0)
        total += float(w @ np.sum(angular_acceleration(r, ddr) ** 2, axis=1))
    return total


def adaptive_integral(motion, integrand):
    """Σ over segments of ∫_0^1 integrand(qc, wc, s) ds by scipy's adaptive quadrature."""
    total = 0.0
    for qc, wc in zip(np.asarray(motion.quat_control), np.asarray(motion.numerator_control)):
        value, _ = quad(lambda s: integrand(qc, wc, np.array([s]))[0], 0.0, 1.0, epsabs=0.0, epsrel=1e-13, limit=200)
        total += value
    return total


def reference_g2_defect(motion, length_scale):
    ends = np.array([0.0, 1.0])
    k = []
    for qc, wc in zip(np.asarray(motion.quat_control), np.asarray(motion.numerator_control)):
        (_, dx, ddx), _, _ = segment_jets(qc, wc, ends, length_scale)
        sq = np.sum(dx * dx, axis=1, keepdims=True)
        tangent = dx / np.sqrt(sq)
        k.append((ddx - np.sum(ddx * tangent, axis=1, keepdims=True) * tangent) / sq)
    k = np.stack(k)  # (2m, 2, 12)
    return float(np.sum((k[1:, 0] - k[:-1, 1]) ** 2))


def reference_barrier(motion, weight=1e-2, margin=1e-4):
    """Σ r^2, r = (x - 1)/sqrt(x) for x >= margin, below it the tangent line at the margin."""
    x = np.stack([np.asarray(getattr(motion, f)) for f in ("rho1", "sigma0", "sigma2", "lam1")])
    inside = (x - 1) / np.sqrt(np.maximum(x, margin))
    outside = (margin - 1) / np.sqrt(margin) + (margin + 1) / (2 * margin**1.5) * (x - margin)
    return weight * float(np.sum(np.where(x >= margin, inside, outside) ** 2))
