"""Programs kept traced and lowered between processes (`navjax.stored`)."""

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from navjax import stored

ROOT = Path(__file__).resolve().parents[1]


class State(NamedTuple):
    x: jax.Array
    n: jax.Array


CALLS = []


def step(state, scale):
    CALLS.append(1)  # once per trace
    y = jnp.sin(state.x) * scale + jnp.cumsum(state.x)
    return State(y, state.n + 1), {"mean": y.mean()}


def program(identity="a"):
    return stored.Program(step, "test.step", {"id": identity}, donate_argnums=(0,))


def fresh():
    return State(jnp.linspace(0.0, 1.0, 64), jnp.zeros((), jnp.int32)), jnp.float32(0.5)


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setattr(stored, "folder", lambda: tmp_path / "programs")
    return tmp_path / "programs"


def test_a_kept_program_runs_without_tracing_and_as_the_plain_jit(store):
    plain = jax.jit(step)(*fresh())
    CALLS.clear()
    first = program()(*fresh())
    assert len(CALLS) == 1 and len(list(store.glob("*.jaxprog"))) == 1
    again = program()  # another process would start so: nothing of it in memory
    shapes = again.eval_shape(*fresh())
    second = again(*fresh())
    assert len(CALLS) == 1  # read, not traced
    assert jax.tree.structure(second) == jax.tree.structure(plain)
    assert jax.tree.map(lambda s: (s.shape, s.dtype), shapes) == jax.tree.map(
        lambda a: (a.shape, a.dtype), second
    )
    for a, b, c in zip(*(jax.tree.leaves(r) for r in (plain, first, second)), strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)


def test_python_numbers_are_arguments_too(store):
    a = program()(fresh()[0], 0.5)  # the state is donated: a fresh one each
    b = jax.jit(step)(fresh()[0], 0.5)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def test_another_identity_or_shape_is_another_program(store):
    CALLS.clear()
    program("a")(*fresh())
    program("b")(*fresh())
    state, scale = fresh()
    program("a")(State(jnp.zeros(8), state.n), scale)
    assert len(CALLS) == 3 and len(list(store.glob("*.jaxprog"))) == 3


def test_a_torn_entry_is_traced_again_and_replaced(store):
    expected = program()(*fresh())
    (entry,) = store.glob("*.jaxprog")
    entry.write_bytes(entry.read_bytes()[:100])
    CALLS.clear()
    again = program()(*fresh())
    assert len(CALLS) == 1 and entry.stat().st_size > 100
    for a, b in zip(jax.tree.leaves(expected), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(a, b)


def test_off_without_a_cache_and_for_several_devices(store, monkeypatch):
    mesh = jax.sharding.Mesh(np.array(jax.devices()[:2]), ("d",))
    split = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("d"))
    state, scale = fresh()
    program()(State(jax.device_put(state.x, split), state.n), scale)
    assert not store.exists()  # over two devices: the plain jit
    monkeypatch.setattr(stored, "folder", lambda: None)
    program()(*fresh())
    assert not store.exists()


def test_what_export_cannot_keep_runs_as_the_plain_jit(store):
    seen = []

    def noisy(x):
        jax.debug.callback(lambda v: seen.append(float(v)), x.sum())
        return x * 2

    out = stored.Program(noisy, "test.noisy", {})(jnp.ones(3))
    np.testing.assert_array_equal(out, 2 * np.ones(3))
    assert seen == [3.0] and not list(store.glob("*.jaxprog"))


@pytest.mark.slow
def test_a_second_process_loads_the_run_programs(tmp_path):
    # Two runs of one config, each a process of its own, with one compilation cache:
    # the second traces none of the init, the chunk and the pool, and trains the same bits.
    code = (
        "from navjax.xla import configure_cache; configure_cache()\n"
        "import sys, json, jax, navjax\n"
        "from navjax import config, training\n"
        "from navjax.training import compiled\n"
        "cfg = config.load('configs/smoke.yaml', ['train.total_env_steps=800', "
        "f'run_dir={sys.argv[1]}'])\n"
        "calls = []\n"
        "programs = compiled.programs(cfg)\n"
        "for p in programs[1:]:\n"
        "    f = p.fn\n"
        "    p.fn = lambda *a, f=f: (calls.append(1), f(*a))[1]\n"
        "r = training.train(cfg, progress=False, say=lambda *a: None)\n"
        "leaves = jax.tree.leaves(navjax.load_policy(r.run_dir).params)\n"
        "print(json.dumps({'traced': len(calls), 'sum': [float(x.sum()) for x in leaves]}))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["NAVJAX_CACHE_DIR"] = str(tmp_path / "cache")
    outs = []
    for i in range(2):
        cmd = [sys.executable, "-c", code, str(tmp_path / f"runs{i}")]
        out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-3000:]
        outs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert outs[0]["traced"] == 3 and outs[1]["traced"] == 0
    assert outs[0]["sum"] == outs[1]["sum"]
