"""navjax.xla: flat random draws (cheaper to compile) are jax.random's own numbers."""

import jax
import numpy as np
import pytest

from navjax import xla


@pytest.mark.parametrize("shape", [(), (7,), (32, 2), (4, 150, 2)])
def test_flat_draws_are_jax_randoms_numbers(shape):
    key = jax.random.key(11)
    lo, hi = np.array([-1.0, 2.0])[: shape[-1] if shape and shape[-1] <= 2 else 1], 5.0
    np.testing.assert_array_equal(
        xla.uniform(key, shape, minval=lo, maxval=hi),
        jax.random.uniform(key, shape, minval=lo, maxval=hi),
    )
    np.testing.assert_array_equal(xla.normal(key, shape), jax.random.normal(key, shape))
    keys = jax.random.split(key, 3)  # and under vmap, as the environments draw
    np.testing.assert_array_equal(
        jax.vmap(lambda k: xla.normal(k, shape))(keys),
        jax.vmap(lambda k: jax.random.normal(k, shape))(keys),
    )
