"""Programs compiled ahead in threads (navjax.ahead): the program compiled is the one
called, calls that do not fit it fall back to the jitted function, failures surface
at the call."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from navjax import ahead
from navjax.xla import TRACES, counted


def test_a_program_compiled_ahead_is_the_one_called():
    f = jax.jit(counted("ahead.double")(lambda x: 2 * x))
    x = jnp.arange(3.0)
    program = ahead.compile_ahead(f, jax.ShapeDtypeStruct(x.shape, x.dtype))
    assert program.wait() is not None and program.done()
    assert set(program.times) == {"asked", "began", "lowered", "compiled"}
    assert program.times["asked"] <= program.times["lowered"] <= program.times["compiled"]
    np.testing.assert_array_equal(program(x), [0.0, 2.0, 4.0])
    # Traced once, by the thread; the call ran the compiled program, not a new trace.
    assert TRACES["ahead.double"] == 1


def test_calls_of_another_signature_go_to_the_jitted_function():
    f = jax.jit(counted("ahead.add")(lambda x: x + 1))
    program = ahead.compile_ahead(f, jax.ShapeDtypeStruct((2,), jnp.float32))
    np.testing.assert_array_equal(program(jnp.zeros(3)), [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(program(jnp.zeros(2, jnp.int32)), [1, 1])
    assert TRACES["ahead.add"] == 3


def test_placement_is_part_of_the_signature():
    device = jax.devices()[0]
    placed = jax.sharding.SingleDeviceSharding(device)
    x = jnp.ones(2)
    assert ahead.signature(x) != ahead.signature(jax.device_put(x, device))
    assert ahead.signature(jax.device_put(x, device)) == ahead.signature(
        jax.ShapeDtypeStruct((2,), jnp.float32, sharding=placed)
    )


def test_a_failed_compilation_is_reported_by_the_call():
    def bad(x):
        raise ValueError("no such program")

    program = ahead.compile_ahead(jax.jit(bad), jax.ShapeDtypeStruct((2,), jnp.float32))
    assert program.wait() is None
    with pytest.raises(ValueError, match="no such program"):
        program(jnp.ones(2))


def test_wait_returns_after_every_future():
    f = jax.jit(lambda x, k: x * k)
    programs = [
        ahead.compile_ahead(f, jax.ShapeDtypeStruct((n,), jnp.float32), 2.0) for n in (1, 2, 3)
    ]
    ahead.wait(p.future for p in programs)
    assert all(p.done() for p in programs)
