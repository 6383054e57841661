// The construction's CPU kernel: the pair step (jaxmotion/_pair.py, pair_fields) and the
// motion (jaxmotion/_interpolate.py, _assemble_components) in one pass over the pairs,
// called from JAX through XLA FFI (jaxmotion/_native.py).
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
//   out: quat_control (B, 2m, 3, 4), numerator_control (B, 2m, 5, 3), rho1, sigma0,
//        sigma2, lam1 (B, m), admissible (B, m) bool, status (B, m) int8 (PairStatus).
#include <Python.h>

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <limits>
#include <mutex>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

// Every helper is inlined into run_pairs_body, so that it is compiled for the instruction
// set of the function that calls it (see run_pairs).
#define JM_INLINE inline __attribute__((always_inline))

// PairStatus codes (jaxmotion/_status.py).
constexpr int8_t kOk = 0, kFixedAxis = 1, kConstant = 2, kInSubspace = 3, kNonfinite = 4, kDegenerate = 5,
                 kRhoNonpositive = 6, kLambdaNonpositive = 7, kSigmaNonpositive = 8, kRepeated = 10;

template <typename T>
struct V4 {
  T x[4];
  T& operator[](int i) { return x[i]; }
  const T& operator[](int i) const { return x[i]; }
};

template <typename T>
JM_INLINE V4<T> load4(const T* p) { return {{p[0], p[1], p[2], p[3]}}; }
template <typename T>
JM_INLINE T dot4(const V4<T>& a, const V4<T>& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]; }
template <typename T>  // a + c b
JM_INLINE V4<T> axpy(const V4<T>& a, T c, const V4<T>& b) {
  V4<T> r;
  for (int i = 0; i < 4; ++i) r[i] = a[i] + c * b[i];
  return r;
}
template <typename T>
JM_INLINE V4<T> scale(T c, const V4<T>& a) {
  V4<T> r;
  for (int i = 0; i < 4; ++i) r[i] = c * a[i];
  return r;
}
template <typename T>  // _pair._norm
JM_INLINE T norm_of_sq(T sq) { return sq > T(0) ? std::sqrt(sq) : T(0); }
template <typename T>  // _pair._inv_norm
JM_INLINE T inv_norm(T sq) { return sq > T(0) ? T(1) / std::sqrt(sq) : T(0); }
template <typename T>  // _pair._safe_div
JM_INLINE T safe_div(T num, T den, bool ok) { return ok ? num / den : T(0); }
template <typename T>
JM_INLINE T det3(const T* a, const T* b, const T* c) {
  return a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
}

template <typename T>
struct Pair {
  V4<T> q01, mid, q12;
  T rho, sigma0, sigma2, lam;
  int8_t code;
};

// _pair.pair_fields for one pair.
template <typename T>
JM_INLINE Pair<T> solve_pair(const V4<T>& Q0, const V4<T>& Q1, const V4<T>& Q2, const V4<T>& U0, const V4<T>& U2, T tol,
                          T tol_c) {
  bool finite = true;
  for (int i = 0; i < 4; ++i)
    finite = finite & std::isfinite(Q0[i]) & std::isfinite(Q1[i]) & std::isfinite(Q2[i]) & std::isfinite(U0[i]) &
             std::isfinite(U2[i]);
  const T n_u0 = norm_of_sq(dot4(U0, U0)), n_u2 = norm_of_sq(dot4(U2, U2));
  const V4<T> d20 = axpy(Q2, T(-1), Q0), d10 = axpy(Q1, T(-1), Q0);

  // Orthonormal basis of S = span(u0, Q2 - Q0, u2): Gram-Schmidt, each step twice.
  V4<T> basis[3];
  bool residual[3];
  const V4<T>* columns[3] = {&U0, &d20, &U2};
  for (int j = 0; j < 3; ++j) {
    V4<T> v = *columns[j];
    const T size_sq = dot4(v, v);
    for (int twice = 0; twice < 2; ++twice)
      for (int f = 0; f < j; ++f) v = axpy(v, -dot4(v, basis[f]), basis[f]);
    const T res_sq = dot4(v, v);
    residual[j] = res_sq > (tol_c * tol_c) * size_sq;
    basis[j] = scale(inv_norm(res_sq), v);
  }
  const bool rank3 = residual[0] & residual[1] & residual[2];
  const V4<T>&a = basis[0], &b = basis[1], &c = basis[2];  // n_hat = cross4(a, b, c)
  const T p0 = a[0] * b[1] - a[1] * b[0], p1 = a[0] * b[2] - a[2] * b[0], p2 = a[0] * b[3] - a[3] * b[0];
  const T p3 = a[1] * b[2] - a[2] * b[1], p4 = a[1] * b[3] - a[3] * b[1], p5 = a[2] * b[3] - a[3] * b[2];
  const V4<T> n_hat = {{-p3 * c[3] + p4 * c[2] - p5 * c[1], p1 * c[3] - p2 * c[2] + p5 * c[0],
                        -p0 * c[3] + p2 * c[1] - p4 * c[0], p0 * c[2] - p1 * c[1] + p3 * c[0]}};

  // rho1 from (6); 1 when Q0 and Q1 both lie in S.
  const T nq0 = dot4(n_hat, Q0), nq1 = dot4(n_hat, Q1);
  const bool in_s = rank3 & (std::fabs(nq0) <= tol_c) & (std::fabs(nq1) <= tol_c);
  const bool ok_rho = std::fabs(nq1) > tol * std::fabs(nq0);
  const T g_rho = in_s ? T(1) : safe_div(nq0, nq1, ok_rho & !in_s);

  // Cramer's rule (12) on D = F^T [u0, dQ0, dQ1, u2].
  const V4<T> mid_g = scale(g_rho, Q1);
  const V4<T> dq0 = axpy(mid_g, T(-1), Q0), dq1 = axpy(Q2, T(-1), mid_g);
  T cu0[3], cq0[3], cq1[3], cu2[3];
  for (int f = 0; f < 3; ++f) {
    cu0[f] = dot4(basis[f], U0);
    cq0[f] = dot4(basis[f], dq0);
    cq1[f] = dot4(basis[f], dq1);
    cu2[f] = dot4(basis[f], U2);
  }
  const T d1 = det3(cq0, cq1, cu2), d2 = det3(cu0, cq1, cu2), d3 = det3(cu0, cq0, cu2), d4 = det3(cu0, cq0, cq1);
  const T d_scale = n_u0 * n_u2 * std::sqrt(std::max(dot4(dq0, dq0), dot4(dq1, dq1)));
  const bool ok_d2 = std::fabs(d2) > tol * d_scale, ok_d3 = std::fabs(d3) > tol * d_scale;
  const bool generic_ok = rank3 & (ok_rho | in_s) & ok_d2 & ok_d3;
  const T inv_d3 = safe_div(T(1), d3, ok_d3);
  const T g_sigma0 = T(2) * safe_div(d1, d2, ok_d2), g_sigma2 = T(2) * d4 * inv_d3, g_lam = d2 * inv_d3;
  const T tol_c2 = tol_c * tol_c;
  const bool constant = (std::max(n_u0, n_u2) <= tol_c) & (std::max(dot4(d10, d10), dot4(d20, d20)) <= tol_c2);

  // One fixed axis: everything in the plane span(Q0, e), closed form with rho1 = 1.
  const V4<T> pp1 = axpy(Q1, -dot4(Q1, Q0), Q0), pp2 = axpy(Q2, -dot4(Q2, Q0), Q0);
  const T sp1 = dot4(pp1, pp1), sp2 = dot4(pp2, pp2);
  const bool use1 = sp1 >= sp2;
  V4<T> perp;
  for (int i = 0; i < 4; ++i) perp[i] = use1 ? pp1[i] : pp2[i];
  const T perp_sq = std::max(sp1, sp2);
  const V4<T> e = scale(inv_norm(perp_sq), perp);
  auto off_plane_sq = [&](const V4<T>& v) {
    const V4<T> w = axpy(axpy(v, -dot4(v, Q0), Q0), -dot4(v, e), e);
    return dot4(w, w);
  };
  const bool planar = (perp_sq > T(0)) & (off_plane_sq(Q1) <= tol_c2) & (off_plane_sq(Q2) <= tol_c2) &
                      (off_plane_sq(U0) <= tol_c2 * std::max(n_u0 * n_u0, T(1))) &
                      (off_plane_sq(U2) <= tol_c2 * std::max(n_u2 * n_u2, T(1)));
  const T x1 = dot4(Q1, Q0), y1 = dot4(Q1, e), x2 = dot4(Q2, Q0), y2 = dot4(Q2, e);
  const T r1 = std::sqrt(x1 * x1 + y1 * y1);
  const T r2_sq = x2 * x2 + y2 * y2;
  const T inv_r2 = inv_norm(r2_sq);
  const T r2 = r2_sq * inv_r2;
  const T den0 = r1 + x1, den1 = r1 * r2 + x1 * x2 + y1 * y2;
  const T tan0 = safe_div(y1, den0, den0 > T(0)), tan1 = safe_div(x1 * y2 - y1 * x2, den1, den1 > T(0));
  V4<T> tau2;
  for (int i = 0; i < 4; ++i) tau2[i] = (-y2 * Q0[i] + x2 * e[i]) * inv_r2;
  const T u0e = dot4(U0, e), u2t = dot4(U2, tau2);
  const bool ok_t0 = std::fabs(tan0) > tol;
  const bool ok_u0 = std::fabs(u0e) > tol * std::max(n_u0, tol), ok_u2 = std::fabs(u2t) > tol * std::max(n_u2, tol);
  const T f_lam = ok_t0 ? tan1 / tan0 : T(-1);
  const T f_sigma0 = ok_u0 ? T(2) * (tan0 / u0e) : T(-1);
  const T f_sigma2 = ok_u2 ? T(2) * (tan1 / u2t) : T(-1);

  // Select, in order of precedence: constant, fixed axis, poses in S, generic, fallback.
  const int branch = constant ? 0 : planar ? 1 : (generic_ok & in_s) ? 2 : generic_ok ? 3 : 4;
  const bool is_const = branch == 0, is_planar = branch == 1, is_generic = branch == 3, taken = branch < 4;
  const bool cramer = branch == 2 || branch == 3;
  static constexpr int8_t codes[5] = {kConstant, kFixedAxis, kInSubspace, kOk, kDegenerate};
  Pair<T> out;
  out.rho = is_generic ? g_rho : T(1);
  out.sigma0 = is_planar ? f_sigma0 : cramer ? g_sigma0 : T(1);
  out.sigma2 = is_planar ? f_sigma2 : cramer ? g_sigma2 : T(1);
  out.lam = is_planar ? f_lam : cramer ? g_lam : T(1);
  for (int i = 0; i < 4; ++i) {
    out.mid[i] = out.rho * Q1[i];
    const T g01 = Q0[i] + (T(0.5) * out.sigma0) * U0[i], g12 = Q2[i] + (T(-0.5) * out.sigma2) * U2[i];
    const T f01 = Q0[i] + tan0 * e[i], f12 = Q2[i] + (-tan1) * tau2[i];
    out.q01[i] = is_const ? Q0[i] : is_planar ? f01 : g01;
    out.q12[i] = is_const ? Q2[i] : is_planar ? f12 : g12;
  }
  int8_t code = codes[branch];
  code = (taken & ((out.sigma0 <= T(0)) | (out.sigma2 <= T(0)))) ? kSigmaNonpositive : code;
  code = (taken & (out.lam <= T(0))) ? kLambdaNonpositive : code;
  code = (taken & (out.rho <= T(0))) ? kRhoNonpositive : code;
  out.code = finite ? code : kNonfinite;
  return out;
}

// _interpolate._numerator: the quartic numerator of one segment, 5 x 3 control points.
template <typename T>
JM_INLINE void numerator(const V4<T>& p0, const V4<T>& p1, const V4<T>& p2, const T* c_a, const T* c_b, const T* d_a,
                      const T* d_b, T* out) {
  const T r[5] = {dot4(p0, p0), dot4(p0, p1), (T(2) * dot4(p0, p2) + T(4) * dot4(p1, p1)) / T(6), dot4(p1, p2),
                  dot4(p2, p2)};
  const T dr0 = T(4) * (r[1] - r[0]), dr1 = T(4) * (r[4] - r[3]);
  for (int i = 0; i < 3; ++i) {
    const T centre = T(0.5) * (c_a[i] + c_b[i]);
    const T ra = c_a[i] - centre, rb = c_b[i] - centre;
    const T w0 = r[0] * ra, w3 = r[4] * rb;
    const T w1 = w0 + (r[0] * d_a[i] + dr0 * ra) / T(3);
    const T w2 = w3 - (r[4] * d_b[i] + dr1 * rb) / T(3);
    const T w[5] = {w0, T(0.25) * w0 + T(0.75) * w1, T(0.5) * w1 + T(0.5) * w2, T(0.75) * w2 + T(0.25) * w3, w3};
    for (int k = 0; k < 5; ++k) out[3 * k + i] = w[k] + r[k] * centre;
  }
}

template <typename T>
struct Job {
  int64_t m;
  bool given_mid;
  T tol, tol_c;
  const T *pos, *quat, *t_even, *u_even, *t_mid, *u_mid;
  T *quat_control, *numerator_control, *rho1, *sigma0, *sigma2, *lam1;
  bool* admissible;
  int8_t* status;
};

// Pairs [lo, hi) of the flattened (B, m) batch.
template <typename T>
JM_INLINE void run_pairs_body(const Job<T>& job, int64_t lo, int64_t hi) {
  const T four_eps = T(4) * std::numeric_limits<T>::epsilon();
  const T reg = job.tol_c * job.tol_c;
  const int64_t m = job.m, n = 2 * m + 1;
  int64_t b = lo / m, k = lo - b * m;
  for (int64_t i = lo; i < hi; ++i, ++k) {
    if (k == m) k = 0, ++b;
    const T* q = job.quat + (b * n + 2 * k) * 4;
    const T* C0 = job.pos + (b * n + 2 * k) * 3;
    const T *C1 = C0 + 3, *C2 = C0 + 6;
    const T* u = job.u_even + (b * (m + 1) + k) * 4;
    const T* t = job.t_even + (b * (m + 1) + k) * 3;
    const V4<T> Q0 = load4(q), Q1 = load4(q + 4), Q2 = load4(q + 8);
    const Pair<T> p = solve_pair(Q0, Q1, Q2, load4(u), load4(u + 4), job.tol, job.tol_c);

    // The odd-pose tangent: given, or t1 = kappa T1 (NOTES; _assemble_components).
    T t1[3];
    const T* tm = job.t_mid + i * 3;
    T kappa = T(1);
    if (!job.given_mid) {
      const V4<T> U = load4(job.u_mid + i * 4);
      V4<T> dq;
      for (int c = 0; c < 4; ++c) dq[c] = T(2) * (p.mid[c] - p.q01[c]) / p.rho;
      const V4<T> ta = axpy(dq, -dot4(dq, Q1), Q1), tb = axpy(U, -dot4(U, Q1), Q1);
      kappa = (dot4(ta, tb) + reg) / (dot4(tb, tb) + reg);
      kappa = (std::isfinite(kappa) & (kappa > T(0))) ? kappa : T(1);
    }
    for (int c = 0; c < 3; ++c) t1[c] = kappa * tm[c];  // exact: kappa = 1 where t_mid is given
    T d0[3], d1[3], d2[3];
    for (int c = 0; c < 3; ++c) {
      d0[c] = p.sigma0 * t[c];
      d1[c] = p.lam * t1[c];
      d2[c] = p.sigma2 * t[3 + c];
    }
    T* qc = job.quat_control + i * 24;
    for (int c = 0; c < 4; ++c) {
      qc[c] = Q0[c], qc[4 + c] = p.q01[c], qc[8 + c] = p.mid[c];
      qc[12 + c] = p.mid[c], qc[16 + c] = p.q12[c], qc[20 + c] = Q2[c];
    }
    T* wc = job.numerator_control + i * 30;
    numerator(Q0, p.q01, p.mid, C0, C1, d0, t1, wc);
    numerator(p.mid, p.q12, Q2, C1, C2, d1, d2, wc + 15);

    // _flagged_motion: repeated poses, then non-finite control points.
    bool finite = true;
    for (int c = 0; c < 24; ++c) finite = finite & std::isfinite(qc[c]);
    for (int c = 0; c < 30; ++c) finite = finite & std::isfinite(wc[c]);
    bool rep0 = (C0[0] == C1[0]) & (C0[1] == C1[1]) & (C0[2] == C1[2]);
    bool rep1 = (C1[0] == C2[0]) & (C1[1] == C2[1]) & (C1[2] == C2[2]);
    for (int c = 0; c < 4; ++c) {
      rep0 = rep0 & (std::fabs(Q1[c] - Q0[c]) <= four_eps);
      rep1 = rep1 & (std::fabs(Q2[c] - Q1[c]) <= four_eps);
    }
    int8_t s = (rep0 | rep1) ? kRepeated : p.code;
    s = finite ? s : kNonfinite;
    job.status[i] = s;
    job.admissible[i] = s <= kInSubspace;
    job.rho1[i] = p.rho, job.sigma0[i] = p.sigma0, job.sigma2[i] = p.sigma2, job.lam1[i] = p.lam;
  }
}

// Fused multiply-adds: XLA contracts a*b + c into one rounding, and the pair step needs it
// on dense data (h = 0.01: median parameter error 1.1e-9 without, within the precision law's
// 1.9e-10 with; tests/test_precision.py). x86-64 has FMA from x86-64-v3 (AVX2 + FMA,
// Haswell and later) on: run_pairs picks that build of the body at run time, the baseline
// one elsewhere. The build compiles with -ffp-contract=fast, so aarch64 contracts too.
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define JM_X86_DISPATCH 1
template <typename T>
__attribute__((target("avx2,fma"))) void run_pairs_fma(const Job<T>& job, int64_t lo, int64_t hi) {
  run_pairs_body(job, lo, hi);
}
#endif

template <typename T>
void run_pairs(const Job<T>& job, int64_t lo, int64_t hi) {
#ifdef JM_X86_DISPATCH
  static const bool fma = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  if (fma) return run_pairs_fma(job, lo, hi);
#endif
  run_pairs_body(job, lo, hi);
}

// Split the pairs over XLA's intra-op thread pool (the caller runs the first share).
template <typename T>
void run_parallel(const Job<T>& job, int64_t total, ffi::ThreadPool& pool) {
  constexpr int64_t kMinPairsPerTask = 4096;
  const int64_t tasks = std::min<int64_t>(std::max<int64_t>(1, pool.num_threads()),
                                          std::max<int64_t>(1, total / kMinPairsPerTask));
  if (tasks <= 1) return run_pairs(job, 0, total);
  std::mutex mu;
  std::condition_variable done;
  int64_t pending = tasks - 1;
  for (int64_t t = 1; t < tasks; ++t) {
    const int64_t lo = total * t / tasks, hi = total * (t + 1) / tasks;
    pool.Schedule([&, lo, hi] {
      run_pairs(job, lo, hi);
      std::lock_guard<std::mutex> lock(mu);
      if (--pending == 0) done.notify_one();
    });
  }
  run_pairs(job, 0, total / tasks);
  std::unique_lock<std::mutex> lock(mu);
  done.wait(lock, [&] { return pending == 0; });
}

template <ffi::DataType D>
ffi::Error construct(ffi::ThreadPool pool, ffi::Buffer<D> pos, ffi::Buffer<D> quat, ffi::Buffer<D> t_even,
                     ffi::Buffer<D> u_even, ffi::Buffer<D> t_mid, ffi::Buffer<D> u_mid, bool given_mid,
                     ffi::Result<ffi::Buffer<D>> quat_control, ffi::Result<ffi::Buffer<D>> numerator_control,
                     ffi::Result<ffi::Buffer<D>> rho1, ffi::Result<ffi::Buffer<D>> sigma0,
                     ffi::Result<ffi::Buffer<D>> sigma2, ffi::Result<ffi::Buffer<D>> lam1,
                     ffi::Result<ffi::Buffer<ffi::PRED>> admissible, ffi::Result<ffi::Buffer<ffi::S8>> status) {
  using T = ffi::NativeType<D>;
  const auto dims = rho1->dimensions();
  if (dims.size() < 1) return ffi::Error::InvalidArgument("rho1: expected shape (..., m)");
  const int64_t m = dims.back(), total = rho1->element_count();
  if (total == 0) return ffi::Error::Success();
  const int64_t n = 2 * m + 1, motions = total / m;
  if (pos.element_count() != motions * n * 3 || quat.element_count() != motions * n * 4 ||
      t_even.element_count() != motions * (m + 1) * 3 || u_even.element_count() != motions * (m + 1) * 4 ||
      t_mid.element_count() != motions * m * 3 || (!given_mid && u_mid.element_count() != motions * m * 4) ||
      quat_control->element_count() != total * 24 || numerator_control->element_count() != total * 30)
    return ffi::Error::InvalidArgument("jaxmotion construct: inconsistent buffer sizes");
  const T eps = std::numeric_limits<T>::epsilon();
  const Job<T> job{m, given_mid, T(64) * eps, eps < T(1e-10) ? std::sqrt(eps) : T(32) * eps,
                   pos.typed_data(), quat.typed_data(), t_even.typed_data(), u_even.typed_data(), t_mid.typed_data(),
                   u_mid.typed_data(), quat_control->typed_data(), numerator_control->typed_data(),
                   rho1->typed_data(), sigma0->typed_data(), sigma2->typed_data(), lam1->typed_data(),
                   admissible->typed_data(), status->typed_data()};
  run_parallel(job, total, pool);
  return ffi::Error::Success();
}

}  // namespace

#define JM_BIND(D)                                                                                                  \
  ffi::Ffi::Bind()                                                                                                  \
      .Ctx<ffi::ThreadPool>()                                                                                       \
      .Arg<ffi::Buffer<D>>()                                                                                        \
      .Arg<ffi::Buffer<D>>()                                                                                        \
      .Arg<ffi::Buffer<D>>()                                                                                        \
      .Arg<ffi::Buffer<D>>()                                                                                        \
      .Arg<ffi::Buffer<D>>()                                                                                        \
      .Arg<ffi::Buffer<D>>()                                                                                        \
      .Attr<bool>("given_mid")                                                                                      \
      .Ret<ffi::Buffer<D>>()                                                                                        \
      .Ret<ffi::Buffer<D>>()                                                                                        \
      .Ret<ffi::Buffer<D>>()                                                                                        \
      .Ret<ffi::Buffer<D>>()                                                                                        \
      .Ret<ffi::Buffer<D>>()                                                                                        \
      .Ret<ffi::Buffer<D>>()                                                                                        \
      .Ret<ffi::Buffer<ffi::PRED>>()                                                                                \
      .Ret<ffi::Buffer<ffi::S8>>()

XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxmotion_construct_f64, construct<ffi::F64>, JM_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(jaxmotion_construct_f32, construct<ffi::F32>, JM_BIND(ffi::F32));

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
                  {"construct_f32", reinterpret_cast<void*>(jaxmotion_construct_f32)}};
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
