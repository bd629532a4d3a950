"""navjax.xla: flat random draws (cheaper to compile) are jax.random's own numbers; a
recent matmul measurement is reused only when asked, this process's own or another's
of the same machine; a tree's all-reduce joins its leaves into one per dtype and sums
the same numbers."""

import json
import time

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


def test_a_trees_all_reduce_is_one_per_dtype_with_the_same_numbers():
    from jax.sharding import Mesh
    from jax.sharding import PartitionSpec as P

    mesh = Mesh(jax.devices()[:2], ("d",))
    key = jax.random.key(5)
    tree = {
        "w": jax.random.normal(key, (2, 3, 4)),
        "b": (jax.random.uniform(key, (2, 5)), jax.random.normal(key, (2,))),
        "count": np.arange(2 * 3, dtype=np.int32).reshape(2, 3),
    }

    def both(reduce):
        def f(t):
            return reduce(jax.tree.map(lambda x: x[0], t), "d")

        return jax.jit(jax.shard_map(f, mesh=mesh, in_specs=P("d"), out_specs=P()))

    for ours, theirs in ((xla.pmean, jax.lax.pmean), (xla.psum, jax.lax.psum)):
        got, want = both(ours)(tree), both(theirs)(tree)
        assert jax.tree.structure(got) == jax.tree.structure(want)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            assert a.dtype == b.dtype and a.shape == b.shape
            np.testing.assert_array_equal(a, b)
        text = both(ours).lower(tree).as_text()
        assert text.count("all_reduce") == 2, text  # float32 and int32


def test_a_recent_matmul_measurement_is_reused_only_when_asked(monkeypatch):
    monkeypatch.setenv("NAVJAX_COMPILATION_CACHE", "0")  # this process's own only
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


def test_another_process_s_recent_measurement_is_reused_on_the_same_devices(monkeypatch, tmp_path):
    monkeypatch.setenv("NAVJAX_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("NAVJAX_COMPILATION_CACHE", raising=False)
    calls = []
    real = xla._square()
    monkeypatch.setattr(xla, "_square", lambda: lambda a: calls.append(1) or real(a))
    monkeypatch.setattr(xla, "_MEASURED", {})
    first = xla.matmul_gflops(n=64, repeats=2)
    (kept,) = (tmp_path / xla.cpu_fingerprint()).glob("matmul-64-2.json")
    record = json.loads(kept.read_text())
    assert record["gflops"] == first and len(calls) == 3
    monkeypatch.setattr(xla, "_MEASURED", {})  # as in another process
    kept.write_text(json.dumps({**record, "gflops": 123.5}))
    assert xla.matmul_gflops(n=64, repeats=2, max_age_s=60) == 123.5 and len(calls) == 3
    assert xla.matmul_gflops(n=64, repeats=2) != 123.5  # max_age_s 0: measured again
    assert len(calls) == 6
    # Too old, other XLA options, a torn file, the cache off: measured again.
    for text in (
        json.dumps({**record, "gflops": 123.5, "at": record["at"] - 120}),
        json.dumps({**record, "gflops": 123.5, "on": {**record["on"], "xla_flags": "-x"}}),
        '{"at": ',
    ):
        monkeypatch.setattr(xla, "_MEASURED", {})
        kept.write_text(text)
        assert xla.matmul_gflops(n=64, repeats=2, max_age_s=60) != 123.5
    monkeypatch.setenv("NAVJAX_COMPILATION_CACHE", "0")
    monkeypatch.setattr(xla, "_MEASURED", {})
    kept.write_text(json.dumps({**record, "gflops": 123.5, "at": time.time()}))
    assert xla.matmul_gflops(n=64, repeats=2, max_age_s=60) != 123.5
    assert len(calls) == 6 + 4 * 3
