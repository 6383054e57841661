"""Builds the construction's CPU kernel, jaxmotion/_kernel.cc, against the XLA FFI headers
that jaxlib ships, and jaxmotion/_host.cc, helpers on host buffers (CSV text, the scan of
the input checks); the rest of the project is in pyproject.toml.

Both extensions are optional: without a C++17 compiler the build goes on without them,
``jaxmotion.interpolate`` uses its pure-JAX stages (docs/guides/speed.md), and ``write_csv`` and
the input checks do the same work in Python (the same results, slower).
"""

import importlib.util
import os

from setuptools import Extension, setup


def _xla_ffi_include() -> str:
    spec = importlib.util.find_spec("jaxlib")  # a build requirement; not imported
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("jaxlib is needed to build jaxmotion's kernel (its XLA FFI headers)")
    return os.path.join(list(spec.submodule_search_locations)[0], "include")


setup(
    ext_modules=[
        Extension(
            "jaxmotion._kernel",
            sources=["jaxmotion/_kernel.cc"],
            include_dirs=[_xla_ffi_include()],
            language="c++",
            # Portable code (no -march=native, so a built wheel runs on any machine of its
            # platform); on x86-64 the kernel also has an AVX2+FMA build, picked at run time.
            # Multiply-adds are contracted, as XLA does (the pair step needs it on dense data);
            # -fno-math-errno lets the compiler use the vector square root (no errno is read).
            extra_compile_args=["-std=c++17", "-O3", "-ffp-contract=fast", "-fno-math-errno", "-fvisibility=hidden",
                                "-Wno-attributes", "-Wno-psabi"],
            optional=True,
        ),
        # CSV text of float64 rows, each number as repr() writes it (write_csv), and the scan of
        # the eager input checks; Python does the same where this is not built
        Extension(
            "jaxmotion._host",
            sources=["jaxmotion/_host.cc"],
            language="c++",
            extra_compile_args=["-std=c++17", "-O3", "-fvisibility=hidden", "-pthread"],
            extra_link_args=["-pthread"],  # the scan's threads (std::thread)
            optional=True,
        ),
    ]
)
