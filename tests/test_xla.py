"""navjax.xla: flat random draws (cheaper to compile) are jax.random's own numbers; a
recent matmul measurement is reused only when asked."""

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


def test_a_recent_matmul_measurement_is_reused_only_when_asked(monkeypatch):
    calls = []
    real = xla._square()
    monkeypatch.setattr(xla, "_square", lambda: lambda a: calls.append(1) or real(a))
    monkeypatch.setattr(xla, "_MEASURED", {})
    first = xla.matmul_gflops(n=64, repeats=2)
    assert first > 0 and len(calls) == 3  # a warm-up and two timed products
    assert xla.matmul_gflops(n=64, repeats=2, max_age_s=60) == first and len(calls) == 3
    xla.matmul_gflops(n=64, repeats=2)  # max_age_s 0: measured again
    assert len(calls) == 6
    xla._MEASURED[(64, 2)] = (xla._MEASURED[(64, 2)][0] - 120, first)  # two minutes old
    xla.matmul_gflops(n=64, repeats=2, max_age_s=60)
    assert len(calls) == 9
    monkeypatch.setattr(xla, "matmul_gflops", lambda max_age_s: max_age_s)
    assert xla.machine(max_age_s=300)["matmul_gflops"] == 300  # passed on
