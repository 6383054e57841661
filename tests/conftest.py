import os
import shutil
import tempfile

import jax
from hypothesis import HealthCheck, settings

# Tests run in float64 and forbid implicit rank promotion; the package sets neither.
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

# One persistent XLA compilation cache per test run, shared by the xdist workers and the
# processes they start (notebook kernels, benchmark commands) through the environment: the
# same programs (tune's solver, set-up and finish stages, the construction) are otherwise
# compiled again in every process. Tracing is unaffected (tests that count traces still
# count them); the directory is removed at the end of the run. JAX_COMPILATION_CACHE_DIR set
# by the caller is used as it is and kept. A size limit makes JAX lock the cache (with the
# filelock package, a test dependency): without it a process may read an entry that
# another is still writing.
_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE and "PYTEST_XDIST_WORKER" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxmotion-tests-xla-")
    os.environ["JAX_COMPILATION_CACHE_MAX_SIZE"] = str(4 * 2**30)
    os.environ["JAXMOTION_TEST_CACHE_OWNER"] = str(os.getpid())
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
if "JAX_COMPILATION_CACHE_MAX_SIZE" in os.environ:
    jax.config.update("jax_compilation_cache_max_size", int(os.environ["JAX_COMPILATION_CACHE_MAX_SIZE"]))


def pytest_unconfigure(config):
    if os.environ.get("JAXMOTION_TEST_CACHE_OWNER") == str(os.getpid()):
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)

# Fuzzing (tests/test_fuzz.py): the default profile is deterministic so that CI is
# reproducible; HYPOTHESIS_PROFILE=long runs many more, random examples.
settings.register_profile("ci", max_examples=150, deadline=None, derandomize=True, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=5000, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
