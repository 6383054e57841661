"""The coloured (block-banded) jacobian of tune's solver against plain forward and reverse
mode, and against tune with the dense jacobian."""

import jax
import jax.numpy as jnp
import numpy as np
from helpers import check_grads

from jaxmotion._banded import Band, banded_jacobian


def test_banded_jacobian_is_the_derivative():
    # residuals of neighbouring blocks (span 2), nonlinear in z and in the arguments: the
    # stored jacobian equals forward mode in z, in the arguments and in both, and reverse mode
    rng = np.random.default_rng(0)
    blocks, size = 6, 3

    def fn(z, args):
        a, b = args
        r0 = jnp.sin(a[:, None] * z) * b[0]  # block k alone
        r1 = (z[:-1] * z[1:]).sum(-1) * b[1]  # blocks k, k+1
        return jnp.concatenate([r0.reshape(-1), r1])

    homes = np.concatenate([np.repeat(np.arange(blocks), size), np.arange(blocks - 1)])
    f = banded_jacobian(fn, Band.of(homes, 2, blocks, size))
    z, dz = (jnp.asarray(rng.normal(size=(blocks, size))) for _ in range(2))
    args = (jnp.asarray(rng.normal(size=blocks)), jnp.asarray(rng.normal(size=2)))
    dargs = (jnp.asarray(rng.normal(size=blocks)), jnp.asarray(rng.normal(size=2)))
    np.testing.assert_allclose(f(z, args), fn(z, args), rtol=1e-15)
    in_z = lambda g: lambda z: g(z, args)  # noqa: E731
    in_args = lambda g: lambda a, b: g(z, (a, b))  # noqa: E731
    both = lambda g: lambda z, a, b: g(z, (a, b))  # noqa: E731
    for wrap, primals, tangents in ((in_z, (z,), (dz,)), (in_args, args, dargs), (both, (z, *args), (dz, *dargs))):
        np.testing.assert_allclose(jax.jvp(wrap(f), primals, tangents)[1], jax.jvp(wrap(fn), primals, tangents)[1],
                                   rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(jax.jacrev(in_z(f))(z), jax.jacfwd(in_z(fn))(z), rtol=1e-13, atol=1e-14)
    check_grads(lambda z, a: jnp.sum(f(z, (a, args[1])) ** 2), (z, args[0]), rtol=1e-6)


def test_a_support_that_is_too_small_gives_a_wrong_jacobian_and_a_dense_one_is_right():
    # the layout is a promise: the coloured products add the columns of blocks span apart,
    # so a residual reaching further than declared mixes them up; span = all blocks is dense
    blocks, size = 5, 2
    fn = lambda z, _: jnp.stack([z[0, 0] * z[2, 1], z[1, 0] + z[4, 1] ** 2])  # noqa: E731
    z = jnp.arange(1.0, 11.0).reshape(blocks, size)
    true = jax.jacfwd(lambda x: fn(x, None))(z)
    wrong = banded_jacobian(fn, Band.of(np.array([0, 1]), 2, blocks, size))
    dense = banded_jacobian(fn, Band.of(np.array([0, 0]), blocks, blocks, size))
    jac = lambda g: jax.jacfwd(lambda x: g(x, None))(z)  # noqa: E731
    assert not np.allclose(jac(wrong), true)
    np.testing.assert_array_equal(jac(dense), true)
