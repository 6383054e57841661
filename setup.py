"""Builds the construction's CPU kernel, jaxmotion/_kernel.cc, against the XLA FFI headers
that jaxlib ships (the rest of the project is in pyproject.toml).

The extension is optional: without a C++17 compiler the build goes on without it and
``jaxmotion.interpolate`` uses its pure-JAX stages (README, "Speed").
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
        )
    ]
)
