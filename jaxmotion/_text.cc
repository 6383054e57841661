// Rows of float64 numbers as CSV text, each number exactly as Python's repr() writes it
// (the shortest string that reads back to the same double), for jaxmotion.write_csv.
//
// repr() costs about 1 us a number from Python (10^6 samples of 8 numbers: 8 s); this
// formats the same text at about 0.1 us a number. The digits come from std::to_chars
// (C++17: the shortest round-trip digits, the closest to the value among them, as
// Python's dtoa mode 0); the layout follows CPython's format_float_short for repr
// (Python/pystrtod.c): exponent notation when the decimal point position decpt is <= -4
// or > 16 (mantissa "d[.ddd]", exponent signed with at least two digits), else fixed
// notation with ".0" after an integer; "nan", "inf", "-inf". tests/test_formats.py
// checks it against repr() on random bit patterns, subnormals, zeros and the boundaries.

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <charconv>
#include <cmath>
#include <cstring>
#include <new>
#include <string>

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

PyMethodDef methods[] = {
    {"format_rows", format_rows, METH_O,
     "format_rows(a) -> str: rows of a C-contiguous float64 array (rows, k) as CSV lines, each number as "
     "repr() writes it."},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef text_module = {PyModuleDef_HEAD_INIT, "_text", "CSV text of float64 rows (see _text.cc).", -1, methods};

}  // namespace

PyMODINIT_FUNC PyInit__text(void) { return PyModule_Create(&text_module); }
