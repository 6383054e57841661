// The construction's CPU kernel: the pair step (jaxmotion/_pair.py, pair_fields) and the
// motion (jaxmotion/_interpolate.py, _assemble_components) in one pass over the pairs,
// called from JAX through XLA FFI (jaxmotion/_native.py). Two handlers: construct, from the
// inputs stage's complete inputs, and construct_estimated, from the poses as given, which
// also does that stage for the default estimators (_quaternion.align_quaternions,
// _estimate.BesselPositions and ProjectedBessel) before the pairs.
//
// Why: XLA CPU does not fuse the pair kernel's ~60 loops with each other or with the
// motion's, so its intermediates go through memory (and through freshly faulted pages) once
// N leaves the cache; one loop that keeps a pair in registers writes only the outputs.
// This is a transcription of the two Python functions, operation for operation, in the
// same order and with the same tolerances; tests/test_native.py checks the two against each
// other on every kind of pair, in float64 and float32. Keep them in step.
//
// Layouts (row-major, *batch flattened to B motions of n = 2m+1 poses):
//   in:  pos (B, n, 3), quat (B, n, 4) unit and sign-aligned, t_even (B, m+1, 3),
//        u_even (B, m+1, 4), t_mid (B, m, 3) given or estimated, u_mid (B, m, 4) the
//        estimates at the odd poses (read only when the attribute given_mid is false)
//   out: quat_control (B, 2m, 3, 4), numerator_control (B, 2m, 5, 3), origins (B, 2m, 3),
//        rho1, sigma0, sigma2, lam1 (B, m), admissible (B, m) bool, status (B, m) int8
//        (PairStatus).
//   construct_estimated: in pos (B, n, 3), quat (B, n, 4) of any norm and sign; out the
//        same, then its scratch qhat (B, n, 4), sign (B, n), ghost (B, 2, 7), reference (B, 3).
#include <Python.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <utility>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

// Every helper is inlined into run_pairs_body, so that it is compiled for the instruction
// set of the function that calls it (see run_pairs).
#define JM_INLINE inline __attribute__((always_inline))

// PairStatus codes (jaxmotion/_status.py).
constexpr int8_t kOk = 0, kFixedAxis = 1, kConstant = 2, kInSubspace = 3, kNonfinite = 4, kDegenerate = 5,
                 kRhoNonpositive = 6, kLambdaNonpositive = 7, kSigmaNonpositive = 8, kRepeated = 10,
                 kOutOfRange = 11;
// PARAMETER_RANGE (jaxmotion/_status.py): an admissible pair's parameters lie in it.
constexpr double kParamLow = 1e-3, kParamHigh = 1e3;

// The loop runs on packs of W = 32 / sizeof(E) pairs, one pair per lane (GCC/Clang vector
// extensions: 4 x float64 or 8 x float32, one AVX2 register; SSE2 or NEON halves elsewhere).
// A pack P holds one number of W pairs, a mask M (same-width integers, 0 or -1 per lane) one
// condition of W pairs. Every ternary of the Python is a select, every branch is computed
// for all lanes and selected, exactly as jnp.where does.
template <typename E>
struct Packs;
template <>
struct Packs<double> {
  typedef double P __attribute__((vector_size(32)));
  typedef int64_t M __attribute__((vector_size(32)));
  typedef int64_t I;
  static constexpr I kExpMask = 0x7ff0000000000000LL, kAbsMask = 0x7fffffffffffffffLL;
};
template <>
struct Packs<float> {
  typedef float P __attribute__((vector_size(32)));
  typedef int32_t M __attribute__((vector_size(32)));
  typedef int32_t I;
  static constexpr I kExpMask = 0x7f800000, kAbsMask = 0x7fffffff;
};

template <typename E>
struct Lanes {
  using P = typename Packs<E>::P;
  using M = typename Packs<E>::M;
  using I = typename Packs<E>::I;
  static constexpr int W = int(sizeof(P) / sizeof(E));

  static JM_INLINE P splat(E x) {
    P r;
    for (int l = 0; l < W; ++l) r[l] = x;
    return r;
  }
  static JM_INLINE M splat_mask(I x) {
    M r;
    for (int l = 0; l < W; ++l) r[l] = x;
    return r;
  }
  static JM_INLINE bool any(M c) {
    I r = 0;
    for (int l = 0; l < W; ++l) r |= c[l];
    return r != 0;
  }
#if defined(__GNUC__) && !defined(__clang__)  // GCC's vector ?: (a blend instruction where there is one)
  static JM_INLINE P sel(M c, P a, P b) { return c ? a : b; }
  static JM_INLINE M sel(M c, M a, M b) { return c ? a : b; }
#else
  static JM_INLINE P sel(M c, P a, P b) { return (P)((c & (M)a) | (~c & (M)b)); }  // c ? a : b
  static JM_INLINE M sel(M c, M a, M b) { return (c & a) | (~c & b); }
#endif
  static JM_INLINE P abs(P a) { return (P)((M)a & splat_mask(Packs<E>::kAbsMask)); }
  static JM_INLINE M isfinite(P a) {
    const M e = splat_mask(Packs<E>::kExpMask);
    return ((M)a & e) != e;
  }
  // Whether every one of K packs is finite, per lane: x * 0 is 0 for finite x and NaN for
  // inf or NaN, so one multiply-add a number (two chains) and one compare at the end.
  template <int K>
  static JM_INLINE M all_finite(const P* v) {
    const P zero = splat(E(0));
    P a = zero, b = zero;
    for (int i = 0; i + 1 < K; i += 2) a = a + v[i] * zero, b = b + v[i + 1] * zero;
    if constexpr (K % 2 == 1) a = a + v[K - 1] * zero;
    a = a + b;
    return a == a;
  }
  static JM_INLINE P max(P a, P b) { return sel(a < b, b, a); }  // std::max(a, b)
  static JM_INLINE P sqrt(P a) {  // vectorised by the compiler (-fno-math-errno)
    P r;
    for (int l = 0; l < W; ++l) r[l] = __builtin_sqrt(a[l]);
    return r;
  }

  // a[c][l] <-> a[l][c]: W packs as a W x W block, transposed in place. log2(W) stages; the
  // stage of distance d swaps bit d of the row and column indices (one interleave or lane
  // permute each on AVX2). This is how the loop turns rows of memory into packs and back.
  static JM_INLINE void transpose(P* a) {
#if defined(__GNUC__) && !defined(__clang__)
    stage<1>(a);
    stage<2>(a);
    if constexpr (W > 4) stage<4>(a);
#else
    P t[W];
    for (int c = 0; c < W; ++c)
      for (int l = 0; l < W; ++l) t[l][c] = a[c][l];
    for (int l = 0; l < W; ++l) a[l] = t[l];
#endif
  }
  // Lane l's D consecutive numbers at rows[l], for each l, as D packs (out[c][l] = rows[l][c]),
  // W numbers of each row at a time (block b; unrolled at compile time).
  template <int D, int b = 0>
  static JM_INLINE void load_rows(const E* const* rows, P* out) {
    if constexpr (b < D) {
      constexpr int k = std::min(W, D - b);
      P t[W];
      for (int l = 0; l < W; ++l) {
        if constexpr (k == W) {
          t[l] = load(rows[l] + b);
        } else {
          t[l] = splat(E(0));
          for (int c = 0; c < k; ++c) t[l][c] = rows[l][b + c];
        }
      }
      transpose(t);
      for (int c = 0; c < k; ++c) out[b + c] = t[c];
      load_rows<D, b + W>(rows, out);
    }
  }
  // The inverse: packs in[0..D) to lane l's D consecutive numbers at rows[l].
  template <int D, int b = 0>
  static JM_INLINE void store_rows(const P* in, E* const* rows) {
    if constexpr (b < D) {
      constexpr int k = std::min(W, D - b);
      P t[W];
      for (int c = 0; c < W; ++c) t[c] = c < k ? in[b + c] : splat(E(0));
      transpose(t);
      for (int l = 0; l < W; ++l) {
        if constexpr (k == W) {
          store(rows[l] + b, t[l]);
        } else {
          for (int c = 0; c < k; ++c) rows[l][b + c] = t[l][c];
        }
      }
      store_rows<D, b + W>(in, rows);
    }
  }
  // {x, a[0], ..., a[W-2]}: each lane's neighbour before it, x before lane 0.
  static JM_INLINE P shift_in(P a, E x) {
    P r;
    r[0] = x;
    for (int l = 1; l < W; ++l) r[l] = a[l - 1];
    return r;
  }
  // W consecutive numbers at any (element-aligned) address.
  typedef E Unaligned __attribute__((vector_size(sizeof(P)), aligned(alignof(E)), may_alias));
  static JM_INLINE P load(const E* src) { return P(*reinterpret_cast<const Unaligned*>(src)); }
  static JM_INLINE void store(E* dst, P v) { *reinterpret_cast<Unaligned*>(dst) = Unaligned(v); }

 private:
#if defined(__GNUC__) && !defined(__clang__)
  template <int d, int... j>
  static JM_INLINE void stage(P* a, std::integer_sequence<int, j...>) {
    const M lo = {I((j & d) ? W + j - d : j)...}, hi = {I((j & d) ? W + j : j + d)...};
    for (int i = 0; i < W; ++i) {
      if (i & d) continue;
      const P x = __builtin_shuffle(a[i], a[i + d], lo), y = __builtin_shuffle(a[i], a[i + d], hi);
      a[i] = x, a[i + d] = y;
    }
  }
  template <int d>
  static JM_INLINE void stage(P* a) {
    stage<d>(a, std::make_integer_sequence<int, W>());
  }
#endif
};
template <>
JM_INLINE Lanes<float>::P Lanes<float>::sqrt(P a) {
  P r;
  for (int l = 0; l < W; ++l) r[l] = __builtin_sqrtf(a[l]);
  return r;
}

template <typename P>
struct V4 {
  P x[4];
  P& operator[](int i) { return x[i]; }
  const P& operator[](int i) const { return x[i]; }
};

template <typename P>
JM_INLINE P dot4(const V4<P>& a, const V4<P>& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]; }
template <typename P>  // a + c b
JM_INLINE V4<P> axpy(const V4<P>& a, P c, const V4<P>& b) {
  V4<P> r;
  for (int i = 0; i < 4; ++i) r[i] = a[i] + c * b[i];
  return r;
}
template <typename P>
JM_INLINE V4<P> sub(const V4<P>& a, const V4<P>& b) {  // a + (-1) b
  V4<P> r;
  for (int i = 0; i < 4; ++i) r[i] = a[i] - b[i];
  return r;
}
template <typename P>
JM_INLINE V4<P> scale(P c, const V4<P>& a) {
  V4<P> r;
  for (int i = 0; i < 4; ++i) r[i] = c * a[i];
  return r;
}
template <typename P>
JM_INLINE P det3(const P* a, const P* b, const P* c) {
  return a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
}

template <typename E>
struct Pair {
  using P = typename Lanes<E>::P;
  using M = typename Lanes<E>::M;
  V4<P> q01, mid, q12;
  P rho, sigma0, sigma2, lam;
  M code;
};

// _pair.pair_fields for W pairs.
template <typename E>
JM_INLINE Pair<E> solve_pair(const V4<typename Lanes<E>::P>& Q0, const V4<typename Lanes<E>::P>& Q1,
                             const V4<typename Lanes<E>::P>& Q2, const V4<typename Lanes<E>::P>& U0,
                             const V4<typename Lanes<E>::P>& U2, E tol, E tol_c) {
  using L = Lanes<E>;
  using P = typename L::P;
  using M = typename L::M;
  const P zero = L::splat(E(0)), one = L::splat(E(1));
  auto norm_of_sq = [&](P sq) { return L::sel(sq > zero, L::sqrt(sq), zero); };     // _pair._norm
  auto inv_norm = [&](P sq) { return L::sel(sq > zero, one / L::sqrt(sq), zero); };  // _pair._inv_norm
  auto safe_div = [&](P num, P den, M ok) { return L::sel(ok, num / den, zero); };   // _pair._safe_div

  const P inputs[20] = {Q0[0], Q0[1], Q0[2], Q0[3], Q1[0], Q1[1], Q1[2], Q1[3], Q2[0], Q2[1],
                        Q2[2], Q2[3], U0[0], U0[1], U0[2], U0[3], U2[0], U2[1], U2[2], U2[3]};
  const M finite = L::template all_finite<20>(inputs);
  const P n_u0 = norm_of_sq(dot4(U0, U0)), n_u2 = norm_of_sq(dot4(U2, U2));
  const V4<P> d20 = sub(Q2, Q0), d10 = sub(Q1, Q0);

  // Orthonormal basis of S = span(u0, Q2 - Q0, u2): Gram-Schmidt, each step twice.
  V4<P> basis[3];
  M residual[3];
  const V4<P>* columns[3] = {&U0, &d20, &U2};
  for (int j = 0; j < 3; ++j) {
    V4<P> v = *columns[j];
    const P size_sq = dot4(v, v);
    for (int twice = 0; twice < 2; ++twice)
      for (int f = 0; f < j; ++f) v = axpy(v, -dot4(v, basis[f]), basis[f]);
    const P res_sq = dot4(v, v);
    residual[j] = res_sq > (tol_c * tol_c) * size_sq;
    basis[j] = scale(inv_norm(res_sq), v);
  }
  const M rank3 = residual[0] & residual[1] & residual[2];
  const V4<P>&a = basis[0], &b = basis[1], &c = basis[2];  // n_hat = cross4(a, b, c)
  const P p0 = a[0] * b[1] - a[1] * b[0], p1 = a[0] * b[2] - a[2] * b[0], p2 = a[0] * b[3] - a[3] * b[0];
  const P p3 = a[1] * b[2] - a[2] * b[1], p4 = a[1] * b[3] - a[3] * b[1], p5 = a[2] * b[3] - a[3] * b[2];
  const V4<P> n_hat = {{-p3 * c[3] + p4 * c[2] - p5 * c[1], p1 * c[3] - p2 * c[2] + p5 * c[0],
                        -p0 * c[3] + p2 * c[1] - p4 * c[0], p0 * c[2] - p1 * c[1] + p3 * c[0]}};

  // rho1 from (6); 1 when Q0 and Q1 both lie in S.
  const P nq0 = dot4(n_hat, Q0), nq1 = dot4(n_hat, Q1);
  const M in_s = rank3 & (L::abs(nq0) <= tol_c) & (L::abs(nq1) <= tol_c);
  const M ok_rho = L::abs(nq1) > tol * L::abs(nq0);
  const P g_rho = L::sel(in_s, one, safe_div(nq0, nq1, ok_rho & ~in_s));

  // Cramer's rule (12) on D = F^T [u0, dQ0, dQ1, u2].
  const V4<P> mid_g = scale(g_rho, Q1);
  const V4<P> dq0 = sub(mid_g, Q0), dq1 = sub(Q2, mid_g);
  P cu0[3], cq0[3], cq1[3], cu2[3];
  for (int f = 0; f < 3; ++f) {
    cu0[f] = dot4(basis[f], U0);
    cq0[f] = dot4(basis[f], dq0);
    cq1[f] = dot4(basis[f], dq1);
    cu2[f] = dot4(basis[f], U2);
  }
  const P d1 = det3(cq0, cq1, cu2), d2 = det3(cu0, cq1, cu2), d3 = det3(cu0, cq0, cu2), d4 = det3(cu0, cq0, cq1);
  const P d_scale = n_u0 * n_u2 * L::sqrt(L::max(dot4(dq0, dq0), dot4(dq1, dq1)));
  const M ok_d2 = L::abs(d2) > tol * d_scale, ok_d3 = L::abs(d3) > tol * d_scale;
  const M generic_ok = rank3 & (ok_rho | in_s) & ok_d2 & ok_d3;
  const P inv_d3 = safe_div(one, d3, ok_d3);
  const P g_sigma0 = E(2) * safe_div(d1, d2, ok_d2), g_sigma2 = E(2) * d4 * inv_d3, g_lam = d2 * inv_d3;
  const E tol_c2 = tol_c * tol_c;
  const M constant = (L::max(n_u0, n_u2) <= tol_c) & (L::max(dot4(d10, d10), dot4(d20, d20)) <= tol_c2);

  // One fixed axis: everything in the plane span(Q0, e), closed form with rho1 = 1.
  const V4<P> pp1 = axpy(Q1, -dot4(Q1, Q0), Q0), pp2 = axpy(Q2, -dot4(Q2, Q0), Q0);
  const P sp1 = dot4(pp1, pp1), sp2 = dot4(pp2, pp2);
  const M use1 = sp1 >= sp2;
  V4<P> perp;
  for (int i = 0; i < 4; ++i) perp[i] = L::sel(use1, pp1[i], pp2[i]);
  const P perp_sq = L::max(sp1, sp2);
  const V4<P> e = scale(inv_norm(perp_sq), perp);
  auto off_plane_sq = [&](const V4<P>& v) {
    const V4<P> w = axpy(axpy(v, -dot4(v, Q0), Q0), -dot4(v, e), e);
    return dot4(w, w);
  };
  const M planar = (perp_sq > zero) & (off_plane_sq(Q1) <= tol_c2) & (off_plane_sq(Q2) <= tol_c2) &
                   (off_plane_sq(U0) <= tol_c2 * L::max(n_u0 * n_u0, one)) &
                   (off_plane_sq(U2) <= tol_c2 * L::max(n_u2 * n_u2, one));
  // The closed form, where some lane of the pack has one fixed axis (its values are
  // selected nowhere else; skipping it changes no result).
  P tan0 = zero, tan1 = zero, f_lam = zero, f_sigma0 = zero, f_sigma2 = zero;
  V4<P> tau2 = {{zero, zero, zero, zero}};
  if (L::any(planar)) {
    const P x1 = dot4(Q1, Q0), y1 = dot4(Q1, e), x2 = dot4(Q2, Q0), y2 = dot4(Q2, e);
    const P r1 = L::sqrt(x1 * x1 + y1 * y1);
    const P r2_sq = x2 * x2 + y2 * y2;
    const P inv_r2 = inv_norm(r2_sq);
    const P r2 = r2_sq * inv_r2;
    const P den0 = r1 + x1, den1 = r1 * r2 + x1 * x2 + y1 * y2;
    tan0 = safe_div(y1, den0, den0 > zero), tan1 = safe_div(x1 * y2 - y1 * x2, den1, den1 > zero);
    for (int i = 0; i < 4; ++i) tau2[i] = (-y2 * Q0[i] + x2 * e[i]) * inv_r2;
    const P u0e = dot4(U0, e), u2t = dot4(U2, tau2);
    const P tol_p = L::splat(tol), minus_one = L::splat(E(-1));
    const M ok_t0 = L::abs(tan0) > tol;
    const M ok_u0 = L::abs(u0e) > tol * L::max(n_u0, tol_p), ok_u2 = L::abs(u2t) > tol * L::max(n_u2, tol_p);
    f_lam = L::sel(ok_t0, tan1 / tan0, minus_one);
    f_sigma0 = L::sel(ok_u0, E(2) * (tan0 / u0e), minus_one);
    f_sigma2 = L::sel(ok_u2, E(2) * (tan1 / u2t), minus_one);
  }

  // Select, in order of precedence: constant, fixed axis, poses in S, generic, fallback.
  const M is_const = constant, is_planar = ~constant & planar;
  const M cramer = ~constant & ~planar & generic_ok;  // poses in S or generic
  const M is_generic = cramer & ~in_s, taken = constant | planar | generic_ok;
  Pair<E> out;
  out.rho = L::sel(is_generic, g_rho, one);
  out.sigma0 = L::sel(is_planar, f_sigma0, L::sel(cramer, g_sigma0, one));
  out.sigma2 = L::sel(is_planar, f_sigma2, L::sel(cramer, g_sigma2, one));
  out.lam = L::sel(is_planar, f_lam, L::sel(cramer, g_lam, one));
  const P half_sigma0 = E(0.5) * out.sigma0, half_sigma2 = E(-0.5) * out.sigma2;
  for (int i = 0; i < 4; ++i) {
    out.mid[i] = out.rho * Q1[i];
    const P g01 = Q0[i] + half_sigma0 * U0[i], g12 = Q2[i] + half_sigma2 * U2[i];
    const P f01 = Q0[i] + tan0 * e[i], f12 = Q2[i] + (-tan1) * tau2[i];
    out.q01[i] = L::sel(is_const, Q0[i], L::sel(is_planar, f01, g01));
    out.q12[i] = L::sel(is_const, Q2[i], L::sel(is_planar, f12, g12));
  }
  auto code_of = [](int8_t c) { return L::splat_mask(typename L::I(c)); };
  M code = L::sel(is_const, code_of(kConstant),
                  L::sel(is_planar, code_of(kFixedAxis),
                         L::sel(cramer & in_s, code_of(kInSubspace), L::sel(cramer, code_of(kOk), code_of(kDegenerate)))));
  const P lo = L::splat(E(kParamLow)), hi = L::splat(E(kParamHigh));
  const M extreme = (out.rho < lo) | (out.lam < lo) | (out.sigma0 < lo) | (out.sigma2 < lo) | (out.rho > hi) |
                    (out.lam > hi) | (out.sigma0 > hi) | (out.sigma2 > hi);
  code = L::sel(taken & extreme, code_of(kOutOfRange), code);
  code = L::sel(taken & ((out.sigma0 <= zero) | (out.sigma2 <= zero)), code_of(kSigmaNonpositive), code);
  code = L::sel(taken & (out.lam <= zero), code_of(kLambdaNonpositive), code);
  code = L::sel(taken & (out.rho <= zero), code_of(kRhoNonpositive), code);
  out.code = L::sel(finite, code, code_of(kNonfinite));
  return out;
}

// _interpolate._numerator: the quartic numerator of one segment relative to the position of
// its first pose, 5 x 3 control points, and that position.
template <typename E, typename P>
JM_INLINE void numerator(const V4<P>& p0, const V4<P>& p1, const V4<P>& p2, const P* c_a, const P* c_b, const P* d_a,
                         const P* d_b, P* out, P* origin_out) {
  const P r[5] = {dot4(p0, p0), dot4(p0, p1), (E(2) * dot4(p0, p2) + E(4) * dot4(p1, p1)) / E(6), dot4(p1, p2),
                  dot4(p2, p2)};
  const P dr0 = E(4) * (r[1] - r[0]), dr1 = E(4) * (r[4] - r[3]);
  for (int i = 0; i < 3; ++i) {
    const P half = E(0.5) * (c_b[i] - c_a[i]);
    const P ra = -half, rb = half;
    const P w0 = r[0] * ra, w3 = r[4] * rb;
    const P w1 = w0 + (r[0] * d_a[i] + dr0 * ra) / E(3);
    const P w2 = w3 - (r[4] * d_b[i] + dr1 * rb) / E(3);
    const P w[5] = {w0, E(0.25) * w0 + E(0.75) * w1, E(0.5) * w1 + E(0.5) * w2, E(0.75) * w2 + E(0.25) * w3, w3};
    for (int k = 0; k < 5; ++k) out[3 * k + i] = w[k] + r[k] * half;
    origin_out[i] = c_a[i];
  }
}

template <typename T>
struct Job {
  int64_t m;
  bool given_mid;
  T tol, tol_c;
  // Complete inputs (construct): pos, unit sign-aligned quat, t_even, u_even, t_mid, u_mid.
  const T *pos, *quat, *t_even, *u_even, *t_mid, *u_mid;
  // Raw inputs (construct_estimated): pos and quat as given, and the scratch of the first
  // phases: qhat (B, n, 4) the unit quaternions, sign (B, n) -1 where the aligned one is
  // -qhat, else 1, ghost (B, 2, 7) the extrapolated poses (quaternion, position) before
  // and after.
  T zero_norm;
  T* qhat;
  T* sign;
  T* ghost;
  T* reference;  // (B, 3): each motion's first finite position (_estimate.reference_position)
  T *quat_control, *numerator_control, *origins, *rho1, *sigma0, *sigma2, *lam1;
  bool* admissible;
  int8_t* status;
};

// One pack's inputs: the poses and tangent data of W pairs.
template <typename E>
struct PackInputs {
  using P = typename Lanes<E>::P;
  V4<P> Q0, Q1, Q2, U0, U2, U_mid;  // U_mid: the odd-pose estimate (given_mid false)
  P C0[3], C1[3], C2[3], t0[3], t2[3], t_mid[3];
};

// construct: the inputs of pairs idx[0..W) from the complete arrays.
template <typename E>
JM_INLINE PackInputs<E> load_given(const Job<E>& job, const int64_t* idx, const int64_t* motion,
                                   const int64_t* within) {
  using L = Lanes<E>;
  using P = typename L::P;
  constexpr int W = L::W;
  const int64_t m = job.m, n = 2 * m + 1;
  const E *q[W], *C[W], *u[W], *t[W], *tm[W], *um[W];
  for (int l = 0; l < W; ++l) {
    const int64_t i = idx[l], b = motion[l], k = within[l];
    q[l] = job.quat + (b * n + 2 * k) * 4;
    C[l] = job.pos + (b * n + 2 * k) * 3;
    u[l] = job.u_even + (b * (m + 1) + k) * 4;
    t[l] = job.t_even + (b * (m + 1) + k) * 3;
    tm[l] = job.t_mid + i * 3;
    um[l] = job.u_mid + i * 4;
  }
  PackInputs<E> in;
  P qs[12], Cs[9], us[8], ts[6];  // poses 2k .. 2k+2, and the tangent data at 2k, 2k+2
  L::template load_rows<12>(q, qs);
  L::template load_rows<9>(C, Cs);
  L::template load_rows<8>(u, us);
  L::template load_rows<6>(t, ts);
  L::template load_rows<3>(tm, in.t_mid);
  if (!job.given_mid) L::template load_rows<4>(um, in.U_mid.x);
  for (int c = 0; c < 4; ++c) {
    in.Q0[c] = qs[c], in.Q1[c] = qs[4 + c], in.Q2[c] = qs[8 + c];
    in.U0[c] = us[c], in.U2[c] = us[4 + c];
  }
  for (int c = 0; c < 3; ++c) {
    in.C0[c] = Cs[c], in.C1[c] = Cs[3 + c], in.C2[c] = Cs[6 + c];
    in.t0[c] = ts[c], in.t2[c] = ts[3 + c];
  }
  return in;
}

// _estimate._bessel at row w of a window x[w - 2 .. w + 2] (rows of D components): the
// central rule where its rows are finite, else the forward one, else the backward one.
template <typename E, int D>
JM_INLINE void bessel_at(const typename Lanes<E>::P (*x)[D], int w, typename Lanes<E>::P* out) {
  using L = Lanes<E>;
  using P = typename L::P;
  using M = typename L::M;
  P central[D], forward[D], backward[D];
  for (int c = 0; c < D; ++c) {
    central[c] = E(0.5) * (x[w + 1][c] - x[w - 1][c]);
    forward[c] = E(0.5) * (E(-3) * x[w][c] + E(4) * x[w + 1][c] - x[w + 2][c]);
    backward[c] = E(0.5) * (E(3) * x[w][c] - E(4) * x[w - 1][c] + x[w - 2][c]);
  }
  const M ok_c = L::template all_finite<D>(central), ok_f = L::template all_finite<D>(forward);
  for (int c = 0; c < D; ++c) out[c] = L::sel(ok_c, central[c], L::sel(ok_f, forward[c], backward[c]));
}

// The estimates (ProjectedBessel's u, BesselPositions' t) at the first pose of the pair
// with flat index next, kept from the pack before, whose last lane made them at its last
// pose: a pack of W consecutive pairs of one motion shares each even pose between two
// lanes, so it makes two estimates a lane instead of three. next is -1 where there is none.
template <typename E>
struct EvenCarry {
  int64_t next = -1;
  E u[4], t[3];
};

// The ProjectedBessel and BesselPositions estimates at window row w (the pose there).
template <typename E>
JM_INLINE void estimate_at(const typename Lanes<E>::P (*qw)[4], const typename Lanes<E>::P (*cw)[3], int w,
                           V4<typename Lanes<E>::P>& u, typename Lanes<E>::P* t) {
  using P = typename Lanes<E>::P;
  P mq[4];
  bessel_at<E, 4>(qw, w, mq);
  bessel_at<E, 3>(cw, w, t);
  const P d = mq[0] * qw[w][0] + mq[1] * qw[w][1] + mq[2] * qw[w][2] + mq[3] * qw[w][3];
  for (int i = 0; i < 4; ++i) u[i] = mq[i] - d * qw[w][i];
}

// construct_estimated: aligned unit quaternions and positions at poses 2k-2 .. 2k+4 of
// each lane's pair (the rows _estimate._stencil reads: ghosts at -1 and n, NaN beyond),
// then BesselPositions and ProjectedBessel at 2k, 2k+1, 2k+2 (of the positions relative to
// the motion's first finite one, _estimate.relative_estimate); at 2k from carry where it holds them
// (the same operations on the same rows: the same numbers), and carry updated.
template <typename E>
JM_INLINE PackInputs<E> load_estimated(const Job<E>& job, const int64_t* idx, const int64_t* motion,
                                       const int64_t* within, int owned, EvenCarry<E>& carry) {
  using L = Lanes<E>;
  using P = typename L::P;
  constexpr int W = L::W;
  const int64_t m = job.m, n = 2 * m + 1;
  int64_t first[W], row0[W];  // the lane's motion's first pose, its window's first row
  bool interior = true;
  for (int l = 0; l < W; ++l) {
    const int64_t b = motion[l], k = within[l];
    first[l] = b * n, row0[l] = 2 * k - 2;
    interior = interior & (row0[l] >= 0) & (row0[l] + 6 <= n - 1);
  }
  // lanes 0 .. W-1 are W consecutive pairs of one motion, so lane l's last pose is lane
  // l+1's first
  const bool chained = owned == W && motion[0] == motion[W - 1];
  P qw[7][4], cw[7][3], cr[7][3];  // cr: cw relative to the motion's reference position
  P x0[3];
  {
    const E* c0[W];
    for (int l = 0; l < W; ++l) c0[l] = job.reference + motion[l] * 3;
    L::template load_rows<3>(c0, x0);
  }
  if (interior) {  // each lane's 7 rows are consecutive poses of its motion
    const E *qh[W], *c[W], *sg[W];
    for (int l = 0; l < W; ++l) {
      const int64_t r = first[l] + row0[l];
      qh[l] = job.qhat + r * 4, c[l] = job.pos + r * 3, sg[l] = job.sign + r;
    }
    P s[7];
    L::template load_rows<28>(qh, &qw[0][0]);
    L::template load_rows<21>(c, &cw[0][0]);
    L::template load_rows<7>(sg, s);
    for (int w = 0; w < 7; ++w) {
      for (int i = 0; i < 4; ++i) qw[w][i] = s[w] * qw[w][i];  // exact: a sign
      for (int i = 0; i < 3; ++i) cr[w][i] = cw[w][i] - x0[i];
    }
  } else {  // the two pairs at each end of a motion: rows clamped, then ghosts and NaN pads
    for (int w = 0; w < 7; ++w) {
      const E *qh[W], *c[W], *sg[W];
      for (int l = 0; l < W; ++l) {
        const int64_t r = std::min<int64_t>(std::max<int64_t>(row0[l] + w, 0), n - 1) + first[l];
        qh[l] = job.qhat + r * 4, c[l] = job.pos + r * 3, sg[l] = job.sign + r;
      }
      P s;
      L::template load_rows<4>(qh, qw[w]);
      L::template load_rows<3>(c, cw[w]);
      L::template load_rows<1>(sg, &s);
      for (int i = 0; i < 4; ++i) qw[w][i] = s * qw[w][i];
      for (int i = 0; i < 3; ++i) cr[w][i] = cw[w][i] - x0[i];
      for (int l = 0; l < W; ++l) {  // rows past the ends: ghosts (relative already), NaN pads
        const int64_t r = row0[l] + w;
        if (r >= 0 && r < n) continue;
        const E* g = job.ghost + (first[l] / n * 2 + (r < 0 ? 0 : 1)) * 7;
        const bool pad = r < -1 || r > n;
        for (int i = 0; i < 4; ++i) qw[w][i][l] = pad ? std::numeric_limits<E>::quiet_NaN() : g[i];
        for (int i = 0; i < 3; ++i) cr[w][i][l] = pad ? std::numeric_limits<E>::quiet_NaN() : g[4 + i];
      }
    }
  }
  PackInputs<E> in;  // poses 2k + j at window rows 2 + j
  estimate_at<E>(qw, cr, 3, in.U_mid, in.t_mid);
  estimate_at<E>(qw, cr, 4, in.U2, in.t2);
  if (chained && carry.next == idx[0]) {  // the first pose's from the pack before, the others' from lane l - 1
    for (int i = 0; i < 4; ++i) in.U0[i] = L::shift_in(in.U2[i], carry.u[i]);
    for (int i = 0; i < 3; ++i) in.t0[i] = L::shift_in(in.t2[i], carry.t[i]);
  } else {
    estimate_at<E>(qw, cr, 2, in.U0, in.t0);
  }
  carry.next = chained && within[W - 1] + 1 < m ? idx[W - 1] + 1 : -1;
  for (int i = 0; i < 4; ++i) carry.u[i] = in.U2[i][W - 1];
  for (int i = 0; i < 3; ++i) carry.t[i] = in.t2[i][W - 1];
  for (int i = 0; i < 4; ++i) in.Q0[i] = qw[2][i], in.Q1[i] = qw[3][i], in.Q2[i] = qw[4][i];
  for (int i = 0; i < 3; ++i) in.C0[i] = cw[2][i], in.C1[i] = cw[3][i], in.C2[i] = cw[4][i];
  return in;
}

// Pairs [lo, hi) of the flattened (B, m) batch, W at a time (the last pack repeats pair
// hi - 1 in its spare lanes and stores only the pairs it owns).
template <typename E, bool kEstimated>
JM_INLINE void run_pairs_body(const Job<E>& job, int64_t lo, int64_t hi) {
  using L = Lanes<E>;
  using P = typename L::P;
  using M = typename L::M;
  constexpr int W = L::W;
  const E four_eps = E(4) * std::numeric_limits<E>::epsilon();
  const E reg = job.tol_c * job.tol_c;
  const P zero = L::splat(E(0)), one = L::splat(E(1));
  const int64_t m = job.m;
  int64_t b0 = lo / m, k0 = lo - b0 * m;  // pair i0's motion and its index there
  EvenCarry<E> carry;
  for (int64_t i0 = lo; i0 < hi; i0 += W) {
    const int owned = int(std::min<int64_t>(W, hi - i0));
    int64_t idx[W], motion[W], within[W];  // each lane's pair: flat, its motion, its index there
    for (int l = 0; l < W; ++l) {
      const int d = std::min(l, owned - 1);
      int64_t b = b0, k = k0 + d;
      while (k >= m) k -= m, ++b;
      idx[l] = i0 + d, motion[l] = b, within[l] = k;
    }
    for (k0 += W; k0 >= m;) k0 -= m, ++b0;
    const PackInputs<E> in =
        kEstimated ? load_estimated(job, idx, motion, within, owned, carry) : load_given(job, idx, motion, within);
    const V4<P>&Q0 = in.Q0, &Q1 = in.Q1, &Q2 = in.Q2;
    const Pair<E> p = solve_pair<E>(Q0, Q1, Q2, in.U0, in.U2, job.tol, job.tol_c);

    // The odd-pose tangent: given, or t1 = kappa T1 (docs/theory.md, §4; _assemble_components).
    P kappa = one;
    if (!job.given_mid) {
      V4<P> dq;
      for (int c = 0; c < 4; ++c) dq[c] = E(2) * (p.mid[c] - p.q01[c]) / p.rho;
      const V4<P> ta = axpy(dq, -dot4(dq, Q1), Q1), tb = axpy(in.U_mid, -dot4(in.U_mid, Q1), Q1);
      kappa = (dot4(ta, tb) + reg) / (dot4(tb, tb) + reg);
      kappa = L::sel(L::isfinite(kappa) & (kappa > zero), kappa, one);
    }
    P t1[3], d0[3], d1[3], d2[3];
    for (int c = 0; c < 3; ++c) {
      t1[c] = kappa * in.t_mid[c];  // exact: kappa = 1 where t_mid is given
      d0[c] = p.sigma0 * in.t0[c];
      d1[c] = p.lam * t1[c];
      d2[c] = p.sigma2 * in.t2[c];
    }
    P qc[24], wc[30], cc[6];
    for (int c = 0; c < 4; ++c) {
      qc[c] = Q0[c], qc[4 + c] = p.q01[c], qc[8 + c] = p.mid[c];
      qc[12 + c] = p.mid[c], qc[16 + c] = p.q12[c], qc[20 + c] = Q2[c];
    }
    numerator<E>(Q0, p.q01, p.mid, in.C0, in.C1, d0, t1, wc, cc);
    numerator<E>(p.mid, p.q12, Q2, in.C1, in.C2, d1, d2, wc + 15, cc + 3);

    // _flagged_motion: repeated poses, then non-finite control points.
    const M finite =
        L::template all_finite<24>(qc) & L::template all_finite<30>(wc) & L::template all_finite<6>(cc);
    M rep0 = (in.C0[0] == in.C1[0]) & (in.C0[1] == in.C1[1]) & (in.C0[2] == in.C1[2]);
    M rep1 = (in.C1[0] == in.C2[0]) & (in.C1[1] == in.C2[1]) & (in.C1[2] == in.C2[2]);
    for (int c = 0; c < 4; ++c) {
      rep0 = rep0 & (L::abs(Q1[c] - Q0[c]) <= four_eps);
      rep1 = rep1 & (L::abs(Q2[c] - Q1[c]) <= four_eps);
    }
    M s = L::sel(rep0 | rep1, L::splat_mask(kRepeated), p.code);
    s = L::sel(finite, s, L::splat_mask(kNonfinite));
    if (owned == W) {  // a full pack: W consecutive pairs, their rows of memory transposed
      E *qo[W], *wo[W], *co[W];
      for (int l = 0; l < W; ++l) {
        qo[l] = job.quat_control + (i0 + l) * 24, wo[l] = job.numerator_control + (i0 + l) * 30;
        co[l] = job.origins + (i0 + l) * 6;
      }
      L::template store_rows<24>(qc, qo);
      L::template store_rows<30>(wc, wo);
      L::template store_rows<6>(cc, co);
      L::store(job.rho1 + i0, p.rho), L::store(job.sigma0 + i0, p.sigma0);
      L::store(job.sigma2 + i0, p.sigma2), L::store(job.lam1 + i0, p.lam);
      for (int l = 0; l < W; ++l) job.status[i0 + l] = int8_t(s[l]), job.admissible[i0 + l] = s[l] <= kInSubspace;
      continue;
    }
    for (int l = 0; l < owned; ++l) {
      const int64_t i = i0 + l;
      E* qo = job.quat_control + i * 24;
      E* wo = job.numerator_control + i * 30;
      E* co = job.origins + i * 6;
      for (int c = 0; c < 24; ++c) qo[c] = qc[c][l];
      for (int c = 0; c < 30; ++c) wo[c] = wc[c][l];
      for (int c = 0; c < 6; ++c) co[c] = cc[c][l];
      job.status[i] = int8_t(s[l]);
      job.admissible[i] = s[l] <= kInSubspace;
      job.rho1[i] = p.rho[l], job.sigma0[i] = p.sigma0[l], job.sigma2[i] = p.sigma2[l], job.lam1[i] = p.lam[l];
    }
  }
}

// _quaternion.align_quaternions, first half: the unit quaternions of W rows, as
// align_quaternions makes them (the norm after scaling by the largest component; NaN below
// zero_norm).
template <typename E>
JM_INLINE void unit_pack(const E* const* rows, E zero_norm, typename Lanes<E>::P* out) {
  using L = Lanes<E>;
  using P = typename L::P;
  const P zero = L::splat(E(0)), one = L::splat(E(1)), nan = L::splat(std::numeric_limits<E>::quiet_NaN());
  P q[4];
  L::template load_rows<4>(rows, q);
  P big = L::abs(q[0]);
  for (int c = 1; c < 4; ++c) {
    const P a = L::abs(q[c]);
    big = L::sel(big != big, big, L::sel((a != a) | (a > big), a, big));  // jnp.max: NaN wins
  }
  const P safe = L::sel(big > zero, big, one);
  for (int c = 0; c < 4; ++c) out[c] = q[c] / safe;
  P norm = big * L::sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3]);
  norm = L::sel(norm >= L::splat(zero_norm), norm, nan);
  const P f = big / norm;
  for (int c = 0; c < 4; ++c) out[c] = out[c] * f;
}

// Poses [lo, hi) of the flattened (B, n) batch, W at a time: qhat, and sign = -1 where
// qhat_j . qhat_{j-1} < 0 (j > 0 in its motion), else 1 (the flips; run_signs makes them
// the running sign).
template <typename E>
JM_INLINE void run_unit_body(const Job<E>& job, int64_t lo, int64_t hi) {
  using L = Lanes<E>;
  using P = typename L::P;
  using M = typename L::M;
  constexpr int W = L::W;
  const int64_t n = 2 * job.m + 1;
  // The unit quaternion of pose lo - 1, which belongs to another task: computed again here
  // by the same code (the same number).
  E prev[4] = {E(0), E(0), E(0), E(0)};
  int64_t j_in_motion = lo % n;
  if (j_in_motion != 0) {
    const E* rows[W];
    for (int l = 0; l < W; ++l) rows[l] = job.quat + (lo - 1) * 4;
    P u[4];
    unit_pack(rows, job.zero_norm, u);
    for (int c = 0; c < 4; ++c) prev[c] = u[c][0];
  }
  for (int64_t j0 = lo; j0 < hi; j0 += W) {
    const int owned = int(std::min<int64_t>(W, hi - j0));
    const E* rows[W];
    E* out[W];
    M first;  // lanes at the first pose of a motion
    for (int l = 0; l < W; ++l) {
      rows[l] = job.quat + (j0 + std::min(l, owned - 1)) * 4, out[l] = job.qhat + (j0 + l) * 4;
      int64_t j = j_in_motion + l;
      while (j >= n) j -= n;
      first[l] = j == 0 ? -1 : 0;
    }
    j_in_motion = (j_in_motion + W) % n;
    P u[4], d = L::splat(E(0));
    unit_pack(rows, job.zero_norm, u);
    for (int c = 0; c < 4; ++c) d += u[c] * L::shift_in(u[c], prev[c]);  // with the pose before
    const P sign = L::sel(~first & (d < L::splat(E(0))), L::splat(E(-1)), L::splat(E(1)));
    if (owned == W) {
      L::template store_rows<4>(u, out);
      L::store(job.sign + j0, sign);
    } else {
      for (int l = 0; l < owned; ++l) {
        for (int c = 0; c < 4; ++c) out[l][c] = u[c][l];
        job.sign[j0 + l] = sign[l];
      }
    }
    for (int c = 0; c < 4; ++c) prev[c] = u[c][W - 1];
  }
}

// Second half, motions [lo, hi): the running product of the flips, then the ghosts of
// _estimate._ghosts from the aligned end poses (positions relative to the motion's first
// finite one, which it stores in job.reference).
template <typename E>
void run_signs(const Job<E>& job, int64_t lo, int64_t hi) {
  const int64_t n = 2 * job.m + 1;
  for (int64_t b = lo; b < hi; ++b) {
    E* f = job.sign + b * n;
    bool negative = false;
    for (int64_t j = 0; j < n; ++j) {
      negative = negative != (f[j] < E(0));
      f[j] = negative ? E(-1) : E(1);
    }
    // the first finite position, zero if there is none (_estimate.reference_position)
    E* ref = job.reference + b * 3;
    ref[0] = ref[1] = ref[2] = E(0);
    for (int64_t j = 0; j < n; ++j) {
      const E* c = job.pos + (b * n + j) * 3;
      if (std::isfinite(c[0]) && std::isfinite(c[1]) && std::isfinite(c[2])) {
        ref[0] = c[0], ref[1] = c[1], ref[2] = c[2];
        break;
      }
    }
    // aligned pose j: quaternion (c < 4), position relative to the reference (c >= 4; what
    // _interpolate._complete_inputs gives the estimator, _estimate.relative_estimate)
    auto x = [&](int64_t j, int c) {
      return c < 4 ? f[j] * job.qhat[(b * n + j) * 4 + c]  // exact: a sign
                   : job.pos[(b * n + j) * 3 + c - 4] - ref[c - 4];
    };
    E* g = job.ghost + b * 14;
    for (int c = 0; c < 7; ++c) {
      if (n >= 4) {
        g[c] = E(4) * x(0, c) - E(6) * x(1, c) + E(4) * x(2, c) - x(3, c);
        g[7 + c] = E(4) * x(n - 1, c) - E(6) * x(n - 2, c) + E(4) * x(n - 3, c) - x(n - 4, c);
      } else {
        g[c] = E(3) * x(0, c) - E(3) * x(1, c) + x(2, c);
        g[7 + c] = E(3) * x(n - 1, c) - E(3) * x(n - 2, c) + x(n - 3, c);
      }
    }
  }
}

// --- Evaluation (jaxmotion/_motion.py: _locate, _frame, _unit, _points_at) ---------------
// Per sample k of motion b: segment j = clip(floor(t_k), 0, seg - 1), s = t_k - j, the
// quadratic q and quartic w of segment j at s (Bernstein sums), and from them the outputs
// the mode asks for: the position v = c + w / |q|^2 (c the position of its first pose) and the unit
// quaternion q / |q|, or the
// body points v + R(q) p̂. A NaN parameter gives NaN outputs (segment 0 read, as XLA's
// saturating conversion and take(mode="clip") do).
//   in:  quat_control (B, seg, 3, 4), numerator_control (B, seg, 5, 3), origins (B, seg, 3),
//        t (S) shared by the motions, or (B, S), each motion its own (t_per_motion), body
//        (P, 3) (points mode only)
//   out: position (B, S, 3), quaternion (B, S, 4) (each empty where not asked for), or
//        points (B, S, P, 3)
enum EvalMode : int64_t { kPosition = 1, kQuaternion = 2, kPose = 3, kPoints = 4 };

template <typename E>
struct EvalJob {
  const E *qc = nullptr, *wc = nullptr, *cc = nullptr, *t = nullptr, *body = nullptr;
  int64_t seg = 0, samples = 0, points = 0;
  bool t_per_motion = false;  // t (B, S): sample i = b * S + k reads t[i], else t[k]
  E *position = nullptr, *quaternion = nullptr, *out_points = nullptr;
};

template <typename E, int64_t kMode>
JM_INLINE void run_eval_body(const EvalJob<E>& job, int64_t lo, int64_t hi) {
  using L = Lanes<E>;
  using P = typename L::P;
  constexpr int W = L::W;
  constexpr bool kFrame = (kMode & kPosition) || kMode == kPoints;  // v needed
  const E last = E(job.seg - 1);
  // The lanes past hi (the last pack of a task) read zero control points from spare_rows
  // and write their (NaN) outputs to spare, so that every sample goes through the same code.
  alignas(64) E spare_rows[16] = {};
  E spare[4];
  int64_t b = lo / job.samples, k = lo - b * job.samples;  // sample i = b * samples + k
  for (int64_t i0 = lo; i0 < hi; i0 += W) {
    // per lane: its parameter, its segment's control points and its sample index
    const E* qrow[W];
    const E* wrow[W];
    const E* crow[W];
    int64_t at[W];  // sample index, or -1 past hi
    P s;
    for (int l = 0; l < W; ++l) {
      if (i0 + l < hi) {
        const E t = job.t[job.t_per_motion ? i0 + l : k];
        E j = std::floor(t);
        j = j > last ? last : (j < E(0) ? E(0) : j);  // clip; NaN stays NaN
        const int64_t seg = j >= E(0) && j <= last ? int64_t(j) : 0;
        s[l] = t - j;
        qrow[l] = job.qc + (b * job.seg + seg) * 12, wrow[l] = job.wc + (b * job.seg + seg) * 15;
        crow[l] = job.cc + (b * job.seg + seg) * 3;
        at[l] = i0 + l;
        if (++k == job.samples) k = 0, ++b;
      } else {
        s[l] = E(0), qrow[l] = spare_rows, wrow[l] = spare_rows, crow[l] = spare_rows, at[l] = -1;
      }
    }
    const P one = L::splat(E(1)), o = one - s;
    P Q[12];
    L::template load_rows<12>(qrow, Q);
    const P b0 = o * o, b1 = L::splat(E(2)) * s * o, b2 = s * s;
    P q[4];
    for (int c = 0; c < 4; ++c) q[c] = b0 * Q[c] + b1 * Q[4 + c] + b2 * Q[8 + c];
    const P r = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    const P inv = one / L::sqrt(r);
    E* rows[W];
    auto point_rows = [&](E* base, int64_t stride, int64_t offset) {
      for (int l = 0; l < W; ++l) rows[l] = at[l] >= 0 ? base + at[l] * stride + offset : spare;
    };
    if constexpr (kMode & kQuaternion) {
      P out[4];
      for (int c = 0; c < 4; ++c) out[c] = q[c] * inv;
      point_rows(job.quaternion, 4, 0);
      L::template store_rows<4>(out, rows);
    }
    if constexpr (kFrame) {
      P Wc[15], Cc[3];
      L::template load_rows<15>(wrow, Wc);
      L::template load_rows<3>(crow, Cc);
      const P o2 = o * o, s2 = s * s, four = L::splat(E(4));
      const P c0 = o2 * o2, c1 = four * s * o2 * o, c2 = L::splat(E(6)) * s2 * o2, c3 = four * s2 * s * o,
              c4 = s2 * s2;
      const P inv2 = inv * inv;
      P v[3];
      for (int c = 0; c < 3; ++c)
        v[c] = Cc[c] + (c0 * Wc[c] + c1 * Wc[3 + c] + c2 * Wc[6 + c] + c3 * Wc[9 + c] + c4 * Wc[12 + c]) * inv2;
      if constexpr (kMode & kPosition) {
        point_rows(job.position, 3, 0);
        L::template store_rows<3>(v, rows);
      }
      if constexpr (kMode == kPoints) {  // _quaternion.rotation_matrix: M(q) / |q|^2, by inv2 = 1 / |q|^2
        const P q0 = q[0], q1 = q[1], q2 = q[2], q3 = q[3], two = L::splat(E(2));
        const P R[9] = {(q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) * inv2, two * (q1 * q2 - q0 * q3) * inv2,
                        two * (q1 * q3 + q0 * q2) * inv2,                two * (q1 * q2 + q0 * q3) * inv2,
                        (q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3) * inv2, two * (q2 * q3 - q0 * q1) * inv2,
                        two * (q1 * q3 - q0 * q2) * inv2,                two * (q2 * q3 + q0 * q1) * inv2,
                        (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * inv2};
        for (int64_t p = 0; p < job.points; ++p) {
          const E* x = job.body + p * 3;
          const P x0 = L::splat(x[0]), x1 = L::splat(x[1]), x2 = L::splat(x[2]);
          P out[3];
          for (int c = 0; c < 3; ++c) out[c] = R[3 * c] * x0 + R[3 * c + 1] * x1 + R[3 * c + 2] * x2 + v[c];
          point_rows(job.out_points, job.points * 3, p * 3);
          L::template store_rows<3>(out, rows);
        }
      }
    }
  }
}

// Fused multiply-adds: XLA contracts a*b + c into one rounding, and the pair step needs it
// on dense data (h = 0.01: median parameter error 1.1e-9 without, within the precision law's
// 1.9e-10 with; tests/test_precision.py). x86-64 has FMA from x86-64-v3 (AVX2 + FMA,
// Haswell and later) on: each phase picks that build of its body at run time, the baseline
// one elsewhere. The build compiles with -ffp-contract=fast, so aarch64 contracts too.
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define JM_X86_DISPATCH 1
template <typename E, bool kEstimated>
__attribute__((target("avx2,fma"))) void run_pairs_fma(const Job<E>& job, int64_t lo, int64_t hi) {
  run_pairs_body<E, kEstimated>(job, lo, hi);
}
template <typename E>
__attribute__((target("avx2,fma"))) void run_unit_fma(const Job<E>& job, int64_t lo, int64_t hi) {
  run_unit_body(job, lo, hi);
}

template <typename E, int64_t kMode>
__attribute__((target("avx2,fma"))) void run_eval_fma(const EvalJob<E>& job, int64_t lo, int64_t hi) {
  run_eval_body<E, kMode>(job, lo, hi);
}
#endif

inline bool has_fma() {
#ifdef JM_X86_DISPATCH
  static const bool fma = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return fma;
#else
  return false;
#endif
}

template <typename E, bool kEstimated>
void run_pairs(const Job<E>& job, int64_t lo, int64_t hi) {
#ifdef JM_X86_DISPATCH
  if (has_fma()) return run_pairs_fma<E, kEstimated>(job, lo, hi);
#endif
  run_pairs_body<E, kEstimated>(job, lo, hi);
}

template <typename E>
void run_unit(const Job<E>& job, int64_t lo, int64_t hi) {
#ifdef JM_X86_DISPATCH
  if (has_fma()) return run_unit_fma(job, lo, hi);
#endif
  run_unit_body(job, lo, hi);
}

template <typename E, int64_t kMode>
void run_eval(const EvalJob<E>& job, int64_t lo, int64_t hi) {
#ifdef JM_X86_DISPATCH
  if (has_fma()) return run_eval_fma<E, kMode>(job, lo, hi);
#endif
  run_eval_body<E, kMode>(job, lo, hi);
}

// Ask the kernel to back a fresh output buffer with transparent huge pages, as NumPy does
// for arrays of 4 MiB and more (numpy/_core/src/multiarray/alloc.c). The outputs are XLA's
// fresh allocations: every 4 KiB page is faulted in (and zeroed) on first write, which on a
// VM costs about 0.7 ms/MB; a 2 MiB page is one fault (10^6 pairs: 300 -> 180 ms a call).
// Advice only: contents and ownership are unchanged, errors (no THP, "never") are ignored.
inline void advise_huge_pages(void* data, size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  constexpr uintptr_t kHuge = uintptr_t(1) << 21;
  if (bytes < (size_t(1) << 22)) return;
  const uintptr_t lo = (reinterpret_cast<uintptr_t>(data) + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t hi = (reinterpret_cast<uintptr_t>(data) + bytes) & ~(kHuge - 1);
  if (hi > lo) madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE);
#else
  (void)data, (void)bytes;
#endif
}

// At most this many chunks a task in parallel_for: enough that a slowed thread's share moves
// to the others, few enough that the chunks stay long streams (10^5 pairs: 3125 a chunk).
constexpr int64_t kChunksPerTask = 16;

// run(lo, hi) over [0, total) on XLA's intra-op thread pool. The range is cut into chunks
// of at least min_share items, fixed by total alone; the caller and up to num_threads - 1
// pool tasks take them in turn from a shared counter until none is left. A thread slowed
// down (its core shared with another guest, a task that starts late) so does less of the
// work instead of holding up the rest (on this 2-core VM one core at times ran at half
// speed: a static half then took 2x). Each chunk is one call of run, whichever thread runs
// it, so the results do not depend on the threads. Returns when every chunk is done; a
// pool task that starts later finds no chunk left and touches only the shared counter.
template <typename F>
void parallel_for(int64_t total, int64_t min_share, ffi::ThreadPool& pool, const F& run) {
  const int64_t most = std::max<int64_t>(1, total / std::max<int64_t>(1, min_share));
  const int64_t tasks = std::min<int64_t>(std::max<int64_t>(1, pool.num_threads()), most);
  if (tasks <= 1) return run(int64_t(0), total);
  struct Shared {
    std::atomic<int64_t> next{0};
    std::mutex mu;
    std::condition_variable all_done;
    int64_t done = 0;
  };
  const auto shared = std::make_shared<Shared>();
  const int64_t chunks = std::min<int64_t>(tasks * kChunksPerTask, most);
  // the caller's frame (run) is only reached for a chunk taken, and the caller returns only
  // when all are done, so a task that takes none may outlive it
  const auto work = [shared, chunks, total, &run] {
    for (int64_t c; (c = shared->next.fetch_add(1, std::memory_order_relaxed)) < chunks;) {
      run(total * c / chunks, total * (c + 1) / chunks);
      std::lock_guard<std::mutex> lock(shared->mu);
      if (++shared->done == chunks) shared->all_done.notify_one();
    }
  };
  for (int64_t t = 1; t < tasks; ++t) pool.Schedule([work] { work(); });
  work();
  std::unique_lock<std::mutex> lock(shared->mu);
  shared->all_done.wait(lock, [&] { return shared->done == chunks; });
}

template <ffi::DataType D>
using Out = ffi::Result<ffi::Buffer<D>>;

// What both handlers share: the batch of pairs from rho1's shape (..., m) (job.m, and total
// pairs; nothing more is done for 0), the poses pos (B, n, 3) and quat (B, n, 4) and the
// outputs, their sizes checked, and the job's fields for them.
template <ffi::DataType D>
ffi::Error bind_common(Job<ffi::NativeType<D>>& job, int64_t& total, ffi::Buffer<D>& pos, ffi::Buffer<D>& quat,
                       Out<D>& quat_control, Out<D>& numerator_control, Out<D>& origins, Out<D>& rho1,
                       Out<D>& sigma0, Out<D>& sigma2, Out<D>& lam1, Out<ffi::PRED>& admissible,
                       Out<ffi::S8>& status) {
  using T = ffi::NativeType<D>;
  const auto dims = rho1->dimensions();
  if (dims.size() < 1) return ffi::Error::InvalidArgument("rho1: expected shape (..., m)");
  job.m = dims.back(), total = rho1->element_count();
  if (total == 0) return ffi::Error::Success();
  if (quat_control->element_count() != total * 24 || numerator_control->element_count() != total * 30 ||
      origins->element_count() != total * 6 ||
      sigma0->element_count() != total || sigma2->element_count() != total || lam1->element_count() != total ||
      admissible->element_count() != total || status->element_count() != total)
    return ffi::Error::InvalidArgument("jaxmotion kernel: inconsistent output sizes");
  const int64_t n = 2 * job.m + 1, motions = total / job.m;
  if (pos.element_count() != motions * n * 3 || quat.element_count() != motions * n * 4)
    return ffi::Error::InvalidArgument("jaxmotion kernel: inconsistent pose sizes");
  job.pos = pos.typed_data(), job.quat = quat.typed_data();
  const T eps = std::numeric_limits<T>::epsilon();
  job.tol = T(64) * eps, job.tol_c = eps < T(1e-10) ? std::sqrt(eps) : T(32) * eps;
  job.quat_control = quat_control->typed_data(), job.numerator_control = numerator_control->typed_data();
  job.origins = origins->typed_data();
  job.rho1 = rho1->typed_data(), job.sigma0 = sigma0->typed_data(), job.sigma2 = sigma2->typed_data();
  job.lam1 = lam1->typed_data(), job.admissible = admissible->typed_data(), job.status = status->typed_data();
  advise_huge_pages(job.quat_control, size_t(total) * 24 * sizeof(T));
  advise_huge_pages(job.numerator_control, size_t(total) * 30 * sizeof(T));
  advise_huge_pages(job.origins, size_t(total) * 6 * sizeof(T));
  for (T* field : {job.rho1, job.sigma0, job.sigma2, job.lam1}) advise_huge_pages(field, size_t(total) * sizeof(T));
  return ffi::Error::Success();
}

constexpr int64_t kMinPairsPerTask = 256;

// From complete inputs (the inputs stage's): see the layouts at the top.
template <ffi::DataType D>
ffi::Error construct(ffi::ThreadPool pool, ffi::Buffer<D> pos, ffi::Buffer<D> quat, ffi::Buffer<D> t_even,
                     ffi::Buffer<D> u_even, ffi::Buffer<D> t_mid, ffi::Buffer<D> u_mid, bool given_mid,
                     Out<D> quat_control, Out<D> numerator_control, Out<D> origins, Out<D> rho1,
                     Out<D> sigma0, Out<D> sigma2, Out<D> lam1, Out<ffi::PRED> admissible, Out<ffi::S8> status) {
  using T = ffi::NativeType<D>;
  Job<T> job{};
  int64_t total = 0;
  ffi::Error err = bind_common<D>(job, total, pos, quat, quat_control, numerator_control, origins, rho1, sigma0,
                                  sigma2, lam1, admissible, status);
  if (err.failure() || total == 0) return err;
  const int64_t m = job.m, motions = total / m;
  if (t_even.element_count() != motions * (m + 1) * 3 || u_even.element_count() != motions * (m + 1) * 4 ||
      t_mid.element_count() != motions * m * 3 || (!given_mid && u_mid.element_count() != motions * m * 4))
    return ffi::Error::InvalidArgument("jaxmotion construct: inconsistent input sizes");
  job.given_mid = given_mid;
  job.t_even = t_even.typed_data(), job.u_even = u_even.typed_data();
  job.t_mid = t_mid.typed_data(), job.u_mid = u_mid.typed_data();
  parallel_for(total, kMinPairsPerTask, pool, [&](int64_t lo, int64_t hi) { run_pairs<T, false>(job, lo, hi); });
  return ffi::Error::Success();
}

// From raw inputs, with the default estimates (interpolate's inputs stage with
// BesselPositions and ProjectedBessel, no tangent data): pos (B, n, 3) and quat (B, n, 4)
// as given (any norm, either sign). Three phases: unit quaternions and flips (parallel over
// poses), signs and ghosts (over motions), the pairs (parallel over pairs).
template <ffi::DataType D>
ffi::Error construct_estimated(ffi::ThreadPool pool, ffi::Buffer<D> pos, ffi::Buffer<D> quat, double zero_norm,
                               Out<D> quat_control, Out<D> numerator_control, Out<D> origins, Out<D> rho1,
                               Out<D> sigma0, Out<D> sigma2, Out<D> lam1, Out<ffi::PRED> admissible,
                               Out<ffi::S8> status,
                               Out<D> qhat, Out<D> sign, Out<D> ghost, Out<D> reference) {
  using T = ffi::NativeType<D>;
  Job<T> job{};
  int64_t total = 0;
  ffi::Error err = bind_common<D>(job, total, pos, quat, quat_control, numerator_control, origins, rho1, sigma0,
                                  sigma2, lam1, admissible, status);
  if (err.failure() || total == 0) return err;
  const int64_t m = job.m, n = 2 * m + 1, motions = total / m;
  if (qhat->element_count() != motions * n * 4 || sign->element_count() != motions * n ||
      ghost->element_count() != motions * 14 || reference->element_count() != motions * 3)
    return ffi::Error::InvalidArgument("jaxmotion construct_estimated: inconsistent sizes");
  job.given_mid = false, job.zero_norm = T(zero_norm);
  job.qhat = qhat->typed_data(), job.sign = sign->typed_data(), job.ghost = ghost->typed_data();
  job.reference = reference->typed_data();
  advise_huge_pages(job.qhat, size_t(motions * n) * 4 * sizeof(T));
  advise_huge_pages(job.sign, size_t(motions * n) * sizeof(T));
  parallel_for(motions * n, 2 * kMinPairsPerTask, pool, [&](int64_t lo, int64_t hi) { run_unit<T>(job, lo, hi); });
  parallel_for(motions, 64, pool, [&](int64_t lo, int64_t hi) { run_signs<T>(job, lo, hi); });
  parallel_for(total, kMinPairsPerTask, pool, [&](int64_t lo, int64_t hi) { run_pairs<T, true>(job, lo, hi); });
  return ffi::Error::Success();
}

// Evaluation: see EvalMode for the layouts; mode is an EvalMode. Samples split over XLA's
// intra-op threads, at least 4096 a task (256 with many body points).
template <ffi::DataType D>
ffi::Error evaluate(ffi::ThreadPool pool, ffi::Buffer<D> quat_control, ffi::Buffer<D> numerator_control,
                    ffi::Buffer<D> origins, ffi::Buffer<D> t, ffi::Buffer<D> body, int64_t mode, bool t_per_motion, Out<D> position,
                    Out<D> quaternion, Out<D> points) {
  using T = ffi::NativeType<D>;
  const auto dims = quat_control.dimensions();
  if (dims.size() < 3) return ffi::Error::InvalidArgument("quat_control: expected shape (..., seg, 3, 4)");
  EvalJob<T> job;
  job.seg = dims[dims.size() - 3], job.points = body.element_count() / 3, job.t_per_motion = t_per_motion;
  if (job.seg == 0) return ffi::Error::InvalidArgument("jaxmotion evaluate: no segments");
  const int64_t motions = quat_control.element_count() / (job.seg * 12);
  if (t_per_motion && motions > 0 && t.element_count() % motions != 0)
    return ffi::Error::InvalidArgument("jaxmotion evaluate: per-motion parameters not a multiple of the motions");
  job.samples = t_per_motion ? (motions ? t.element_count() / motions : 0) : t.element_count();
  const int64_t total = motions * job.samples;
  if (numerator_control.element_count() != motions * job.seg * 15 || origins.element_count() != motions * job.seg * 3)
    return ffi::Error::InvalidArgument("jaxmotion evaluate: inconsistent control sizes");
  const bool pos = mode & kPosition, quat = mode & kQuaternion, pts = mode == kPoints;
  if (position->element_count() != (pos ? total * 3 : 0) || quaternion->element_count() != (quat ? total * 4 : 0) ||
      points->element_count() != (pts ? total * job.points * 3 : 0))
    return ffi::Error::InvalidArgument("jaxmotion evaluate: inconsistent output sizes");
  if (total == 0 || (pts && job.points == 0)) return ffi::Error::Success();
  job.qc = quat_control.typed_data(), job.wc = numerator_control.typed_data(), job.cc = origins.typed_data();
  job.t = t.typed_data();
  job.body = body.typed_data();
  job.position = position->typed_data(), job.quaternion = quaternion->typed_data();
  job.out_points = points->typed_data();
  advise_huge_pages(job.position, size_t(position->element_count()) * sizeof(T));
  advise_huge_pages(job.quaternion, size_t(quaternion->element_count()) * sizeof(T));
  advise_huge_pages(job.out_points, size_t(points->element_count()) * sizeof(T));
  const int64_t share = pts ? std::max<int64_t>(256, 4096 / std::max<int64_t>(1, job.points)) : 4096;
  auto go = [&](auto run) { parallel_for(total, share, pool, run); };
  switch (mode) {
    case kPosition: go([&](int64_t lo, int64_t hi) { run_eval<T, kPosition>(job, lo, hi); }); break;
    case kQuaternion: go([&](int64_t lo, int64_t hi) { run_eval<T, kQuaternion>(job, lo, hi); }); break;
    case kPose: go([&](int64_t lo, int64_t hi) { run_eval<T, kPose>(job, lo, hi); }); break;
    case kPoints: go([&](int64_t lo, int64_t hi) { run_eval<T, kPoints>(job, lo, hi); }); break;
    default: return ffi::Error::InvalidArgument("jaxmotion evaluate: unknown mode");
  }
  return ffi::Error::Success();
}

}  // namespace

// The handlers' signatures: the thread pool, then buffers and attributes in the order of
// the functions above (construct: 6 inputs, given_mid, the 9 Motion fields; estimated: 2
// inputs, zero_norm, the fields and 4 scratch buffers; evaluate: 5 inputs, mode, t_per_motion,
// 3 outputs).
#define JM_ARGS2(D) .Arg<ffi::Buffer<D>>().Arg<ffi::Buffer<D>>()
#define JM_RETS3(D) .Ret<ffi::Buffer<D>>().Ret<ffi::Buffer<D>>().Ret<ffi::Buffer<D>>()
#define JM_FIELDS(D) \
  JM_RETS3(D) JM_RETS3(D).Ret<ffi::Buffer<D>>().Ret<ffi::Buffer<ffi::PRED>>().Ret<ffi::Buffer<ffi::S8>>()
#define JM_BIND(D) \
  ffi::Ffi::Bind().Ctx<ffi::ThreadPool>() JM_ARGS2(D) JM_ARGS2(D) JM_ARGS2(D).Attr<bool>("given_mid") JM_FIELDS(D)
#define JM_BIND_ESTIMATED(D) \
  ffi::Ffi::Bind().Ctx<ffi::ThreadPool>() JM_ARGS2(D).Attr<double>("zero_norm") JM_FIELDS(D) JM_RETS3(D) \
      .Ret<ffi::Buffer<D>>()
#define JM_BIND_EVALUATE(D) \
  ffi::Ffi::Bind().Ctx<ffi::ThreadPool>() JM_ARGS2(D) JM_ARGS2(D).Arg<ffi::Buffer<D>>().Attr<int64_t>("mode") \
      .Attr<bool>("t_per_motion") \
      JM_RETS3(D)

XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxmotion_construct_f64, construct<ffi::F64>, JM_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxmotion_construct_f32, construct<ffi::F32>, JM_BIND(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxmotion_construct_estimated_f64, construct_estimated<ffi::F64>,
                              JM_BIND_ESTIMATED(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxmotion_construct_estimated_f32, construct_estimated<ffi::F32>,
                              JM_BIND_ESTIMATED(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxmotion_evaluate_f64, evaluate<ffi::F64>, JM_BIND_EVALUATE(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxmotion_evaluate_f32, evaluate<ffi::F32>, JM_BIND_EVALUATE(ffi::F32));

// The Python module: one PyCapsule per handler, for jax.ffi.register_ffi_target.
static PyModuleDef kernel_module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "XLA FFI handlers of the construction's CPU kernel (see _kernel.cc).", -1,
                                    nullptr};

PyMODINIT_FUNC PyInit__kernel(void) {
  PyObject* module = PyModule_Create(&kernel_module);
  if (module == nullptr) return nullptr;
  const struct {
    const char* name;
    void* handler;
  } handlers[] = {{"construct_f64", reinterpret_cast<void*>(jaxmotion_construct_f64)},
                  {"construct_f32", reinterpret_cast<void*>(jaxmotion_construct_f32)},
                  {"construct_estimated_f64", reinterpret_cast<void*>(jaxmotion_construct_estimated_f64)},
                  {"construct_estimated_f32", reinterpret_cast<void*>(jaxmotion_construct_estimated_f32)},
                  {"evaluate_f64", reinterpret_cast<void*>(jaxmotion_evaluate_f64)},
                  {"evaluate_f32", reinterpret_cast<void*>(jaxmotion_evaluate_f32)}};
  for (const auto& h : handlers) {
    PyObject* capsule = PyCapsule_New(h.handler, nullptr, nullptr);
    if (capsule == nullptr || PyModule_AddObject(module, h.name, capsule) < 0) {
      Py_XDECREF(capsule);
      Py_DECREF(module);
      return nullptr;
    }
  }
  return module;
}
