import jax

# Tests run in float64 and forbid implicit rank promotion; the package sets neither.
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
