import os

import jax
from hypothesis import HealthCheck, settings

# Tests run in float64 and forbid implicit rank promotion; the package sets neither.
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

# Fuzzing (tests/test_fuzz.py): the default profile is deterministic so that CI is
# reproducible; HYPOTHESIS_PROFILE=long runs many more, random examples.
settings.register_profile("ci", max_examples=150, deadline=None, derandomize=True, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=5000, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
