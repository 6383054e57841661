// Compiled helpers that work on host (NumPy) buffers, called from Python (not from XLA):
//
// format_rows: rows of float64 numbers as CSV text, each number exactly as Python's repr()
// writes it (the shortest string that reads back to the same double), for
// jaxmotion.write_csv. repr() costs about 1 us a number from Python (10^6 samples of 8
// numbers: 8 s); this formats the same text at about 0.1 us a number. The digits come from
// std::to_chars (C++17: the shortest round-trip digits, the closest to the value among
// them, as Python's dtoa mode 0); the layout follows CPython's format_float_short for repr
// (Python/pystrtod.c): exponent notation when the decimal point position decpt is <= -4 or
// > 16 (mantissa "d[.ddd]", exponent signed with at least two digits), else fixed notation
// with ".0" after an integer; "nan", "inf", "-inf". tests/test_formats.py checks it against
// repr() on random bit patterns, subnormals, zeros and the boundaries.
//
// scan_poses: one pass over the poses that says which of interpolate's eager input checks
// (_validate.prepare_inputs) can find anything, so that the exact NumPy checks, and their
// messages, run only for those (10^5 poses: one pass instead of ~6 ms of NumPy); in parts
// on up to 4 threads from 2 x 2^17 poses on.

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <new>
#include <string>
#include <thread>

namespace {

// Appends repr(x) to out.
void append_repr(double x, std::string& out) {
  if (std::isnan(x)) {
    out += "nan";
    return;
  }
  if (std::isinf(x)) {
    out += x > 0 ? "inf" : "-inf";
    return;
  }
  char buf[40];
  const auto res = std::to_chars(buf, buf + sizeof(buf), x, std::chars_format::scientific);
  const char* p = buf;
  const char* end = res.ptr;
  if (*p == '-') {
    out += '-';
    ++p;
  }
  const char* e = static_cast<const char*>(std::memchr(p, 'e', end - p));
  int exponent = 0;  // "e+05", "e-300"
  std::from_chars(e + 2, end, exponent);
  if (e[1] == '-') exponent = -exponent;
  const int decpt = exponent + 1;         // value = 0.d1d2... x 10^decpt
  if (decpt <= -4 || decpt > 16) {        // to_chars' scientific form is repr's here
    out.append(p, end - p);
    return;
  }
  char digits[24];
  int count = 0;
  for (const char* q = p; q < e; ++q)
    if (*q != '.') digits[count++] = *q;
  if (decpt <= 0) {
    out += "0.";
    out.append(-decpt, '0');
    out.append(digits, count);
  } else if (decpt >= count) {
    out.append(digits, count);
    out.append(decpt - count, '0');
    out += ".0";
  } else {
    out.append(digits, decpt);
    out += '.';
    out.append(digits + decpt, count - decpt);
  }
}

// format_rows(a) -> str: a C-contiguous float64 buffer of 2 dimensions (rows, k), as k
// comma-separated numbers and a newline per row.
PyObject* format_rows(PyObject*, PyObject* arg) {
  Py_buffer view;
  if (PyObject_GetBuffer(arg, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) < 0) return nullptr;
  if (view.ndim != 2 || view.itemsize != 8 || view.format == nullptr || std::strcmp(view.format, "d") != 0) {
    PyBuffer_Release(&view);
    PyErr_SetString(PyExc_TypeError, "format_rows: expected a C-contiguous float64 array of shape (rows, k)");
    return nullptr;
  }
  const Py_ssize_t rows = view.shape[0], k = view.shape[1];
  const double* data = static_cast<const double*>(view.buf);
  std::string out;
  bool no_memory = false;
  Py_BEGIN_ALLOW_THREADS;
  try {
    out.reserve(static_cast<size_t>(rows) * static_cast<size_t>(k) * 20);
    for (Py_ssize_t r = 0; r < rows; ++r) {
      for (Py_ssize_t c = 0; c < k; ++c) {
        if (c) out += ',';
        append_repr(data[r * k + c], out);
      }
      out += '\n';
    }
  } catch (const std::bad_alloc&) {
    no_memory = true;
  }
  Py_END_ALLOW_THREADS;
  PyBuffer_Release(&view);
  if (no_memory) return PyErr_NoMemory();
  PyObject* text = PyUnicode_New(static_cast<Py_ssize_t>(out.size()), 127);  // ASCII
  if (text == nullptr) return nullptr;
  std::memcpy(PyUnicode_DATA(text), out.data(), out.size());
  return text;
}

// Bit 31 set iff x is NaN or inf: its exponent bits (in the high 32-bit word of a double)
// all set, which adding one unit of the exponent then carries into the sign bit (32-bit
// integer operations, which the compiler vectorises on SSE2, unlike a reduction of floats).
inline uint32_t nonfinite_bit(double x) {
  uint64_t bits;
  std::memcpy(&bits, &x, sizeof(bits));
  return (uint32_t(bits >> 32) & 0x7ff00000u) + 0x00100000u;
}
inline uint32_t nonfinite_bit(float x) {
  uint32_t bits;
  std::memcpy(&bits, &x, sizeof(bits));
  return (bits & 0x7f800000u) + 0x00800000u;
}

enum ScanFlag { kPositionsNonfinite = 1, kQuaternionsNonfinite = 2, kNormOutside = 4, kPositionRepeats = 8 };

// What one part of the scan found (the flags before they are combined).
struct ScanPart {
  uint32_t pos_bad = 0, quat_bad = 0;
  int outside = 0, repeats = 0;
};

// Poses [lo, hi) of the flattened (motions, n): non-finite numbers; a squared norm (in
// double) outside [lo2, hi2]; a position equal to the one before it in its motion (the
// pose before lo too, when it is in the same motion: it is only read).
template <typename T>
ScanPart scan_range(const T* pos, const T* quat, Py_ssize_t n, Py_ssize_t lo, Py_ssize_t hi, double lo2,
                    double hi2) {
  ScanPart r;
  for (Py_ssize_t i = lo; i < hi; ++i) {
    const T* x = quat + 4 * i;
    r.quat_bad |= nonfinite_bit(x[0]) | nonfinite_bit(x[1]) | nonfinite_bit(x[2]) | nonfinite_bit(x[3]);
    const double a = x[0], b = x[1], c = x[2], d = x[3];
    const double s = a * a + b * b + c * c + d * d;
    r.outside |= int(!(s >= lo2)) | int(!(s <= hi2));
  }
  for (Py_ssize_t first = lo; first < hi;) {  // the part of one motion in [lo, hi)
    const Py_ssize_t end = std::min(hi, (first / n + 1) * n);
    const T* p = pos + 3 * first;
    r.pos_bad |= nonfinite_bit(p[0]) | nonfinite_bit(p[1]) | nonfinite_bit(p[2]);
    if (first % n != 0) r.repeats |= int(p[0] == p[-3]) & int(p[1] == p[-2]) & int(p[2] == p[-1]);
    for (Py_ssize_t j = first + 1; j < end; ++j) {
      const T* x = pos + 3 * j;
      r.pos_bad |= nonfinite_bit(x[0]) | nonfinite_bit(x[1]) | nonfinite_bit(x[2]);
      r.repeats |= int(x[0] == x[-3]) & int(x[1] == x[-2]) & int(x[2] == x[-1]);
    }
    first = end;
  }
  return r;
}

// At least this many poses a thread in scan (7.3 MB of float64 poses). One thread does not
// fill the memory bandwidth, but starting one (and waking its core) costs; on the 2-core VM
// of the benchmarks two threads took 0.59x the time of one at 4*10^5+1 poses and 0.60x at
// 2*10^6+1 (medians of per-turn ratios), but 0.91x at 2*10^5+1, where the fastest turn took
// 617 us against one thread's 1132 us (median) and the median turn 1170 us.
constexpr Py_ssize_t kScanPosesPerThread = Py_ssize_t(1) << 17;

// At most this many threads in scan.
constexpr Py_ssize_t kScanThreads = 4;

// The flags (ScanFlag) of poses pos (motions, n, 3) and quat (motions, n, 4), split over
// up to kScanThreads threads (the hardware's) from 2 x kScanPosesPerThread poses on; where a
// thread cannot be started its part runs here. Nothing here throws (it runs without the GIL).
template <typename T>
int scan(const T* pos, const T* quat, Py_ssize_t motions, Py_ssize_t n, double lo2, double hi2) {
  const Py_ssize_t total = motions * n;
  Py_ssize_t parts = std::min(kScanThreads, total / kScanPosesPerThread);
  if (parts > 1) {  // glibc reads the count from /sys: once, and only for inputs this large
    static const Py_ssize_t hardware = Py_ssize_t(std::thread::hardware_concurrency());
    parts = std::min(parts, hardware);
  }
  parts = std::max<Py_ssize_t>(parts, 1);
  ScanPart found[kScanThreads];
  std::thread threads[kScanThreads - 1];
  for (Py_ssize_t k = 1; k < parts; ++k) {
    const auto run = [&, k] { found[k] = scan_range(pos, quat, n, total * k / parts, total * (k + 1) / parts, lo2, hi2); };
    try {
      threads[k - 1] = std::thread(run);
    } catch (...) {  // no thread (std::system_error, std::bad_alloc): its part runs here
      run();
    }
  }
  found[0] = scan_range(pos, quat, n, 0, total / parts, lo2, hi2);
  for (std::thread& t : threads)
    if (t.joinable()) t.join();
  ScanPart all;
  for (Py_ssize_t k = 0; k < parts; ++k) {
    const ScanPart& r = found[k];
    all.pos_bad |= r.pos_bad, all.quat_bad |= r.quat_bad, all.outside |= r.outside, all.repeats |= r.repeats;
  }
  return (all.pos_bad >> 31 ? kPositionsNonfinite : 0) | (all.quat_bad >> 31 ? kQuaternionsNonfinite : 0) |
         (all.outside ? kNormOutside : 0) | (all.repeats ? kPositionRepeats : 0);
}

// scan_poses(pos, quat, lo2, hi2) -> int: pos (..., n, 3) and quat (..., n, 4), C-contiguous,
// both float64 or both float32.
PyObject* scan_poses(PyObject*, PyObject* args) {
  PyObject *pos_obj, *quat_obj;
  double lo2, hi2;
  if (!PyArg_ParseTuple(args, "OOdd", &pos_obj, &quat_obj, &lo2, &hi2)) return nullptr;
  Py_buffer pos, quat;
  if (PyObject_GetBuffer(pos_obj, &pos, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) < 0) return nullptr;
  if (PyObject_GetBuffer(quat_obj, &quat, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) < 0) {
    PyBuffer_Release(&pos);
    return nullptr;
  }
  const bool f64 = pos.format && std::strcmp(pos.format, "d") == 0, f32 = pos.format && std::strcmp(pos.format, "f") == 0;
  const bool shapes_ok = pos.ndim >= 2 && quat.ndim == pos.ndim && pos.shape[pos.ndim - 1] == 3 &&
                         quat.shape[quat.ndim - 1] == 4 && pos.len / 3 == quat.len / 4;
  if (!(f64 || f32) || !quat.format || std::strcmp(quat.format, pos.format) != 0 || !shapes_ok) {
    PyBuffer_Release(&pos);
    PyBuffer_Release(&quat);
    PyErr_SetString(PyExc_TypeError, "scan_poses: expected C-contiguous pos (..., n, 3) and quat (..., n, 4), "
                                     "both float64 or both float32");
    return nullptr;
  }
  const Py_ssize_t n = pos.shape[pos.ndim - 2];
  const Py_ssize_t motions = n ? pos.len / pos.itemsize / (3 * n) : 0;
  int flags;
  Py_BEGIN_ALLOW_THREADS;
  flags = f64 ? scan(static_cast<const double*>(pos.buf), static_cast<const double*>(quat.buf), motions, n, lo2, hi2)
              : scan(static_cast<const float*>(pos.buf), static_cast<const float*>(quat.buf), motions, n, lo2, hi2);
  Py_END_ALLOW_THREADS;
  PyBuffer_Release(&pos);
  PyBuffer_Release(&quat);
  return PyLong_FromLong(flags);
}

PyMethodDef methods[] = {
    {"format_rows", format_rows, METH_O,
     "format_rows(a) -> str: rows of a C-contiguous float64 array (rows, k) as CSV lines, each number as "
     "repr() writes it."},
    {"scan_poses", scan_poses, METH_VARARGS,
     "scan_poses(pos, quat, lo2, hi2) -> int: flags 1 non-finite positions, 2 non-finite quaternions, 4 a "
     "squared quaternion norm outside [lo2, hi2], 8 a position equal to the one before it."},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef host_module = {PyModuleDef_HEAD_INIT, "_host", "Compiled helpers on host buffers (see _host.cc).", -1,
                           methods};

}  // namespace

PyMODINIT_FUNC PyInit__host(void) { return PyModule_Create(&host_module); }
