"""benchmarks/compile_flags.py: XLA option sets against compile time and trained bits."""

import json

import pytest

TESTS_OWN = "xla_backend_optimization_level=0 xla_cpu_use_fusion_emitters=false"


@pytest.fixture(scope="module")
def bench(load_benchmark):
    return load_benchmark("compile_flags")


def test_option_sets_are_spelt_as_xla_flags(bench):
    assert bench.normalise("") == ""
    assert bench.normalise("xla_a=1  --xla_b=2") == "--xla_a=1 --xla_b=2"


def test_jax_options_and_the_threefry_variant_go_to_their_own_variables(bench, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_user=1")
    env = bench.environment("--xla_a=1 --jax_default_prng_impl=rbg --threefry=unrolled")
    assert env["XLA_FLAGS"] == "--xla_a=1"  # the set's own, not the caller's
    assert env["JAX_DEFAULT_PRNG_IMPL"] == "rbg" and env[bench.THREEFRY_VARIABLE] == "unrolled"
    assert env[bench.JAX_OPTIONS_VARIABLE] == "jax_default_prng_impl"  # checked in the process
    assert "XLA_FLAGS" not in bench.environment("--jax_enable_x64=1")


def test_rounds_are_summarised_and_bits_compared(bench):
    run = {"init_compile_s": 1.0, "chunk_compile_s": 4.0, "chunk_trace_lower_s": 1.0}
    runs = [
        {**run, "chunk_s": [1.0, 2.0, 4.0], "kernels": 9, "state_sha256": "a"},
        {**run, "chunk_compile_s": 6.0, "chunk_s": [1.0, 3.0, 3.0], "kernels": 9,
         "state_sha256": "a"},
    ]  # fmt: skip
    s = bench.summarise(runs, "a")
    assert s["chunk_compile_s"] == [5.0, 4.0, 6.0]
    assert s["later_chunk_s"] == [3.0, 3.0, 3.0]  # the first chunk left out
    assert s["same_bits"] and s["deterministic"]
    assert not bench.summarise(runs, "b")["same_bits"]
    assert bench.summarise([*runs, {"error": "exited 1: x"}], "a") == {"error": "exited 1: x"}


@pytest.mark.slow
def test_the_benchmark_compares_option_sets_in_processes_of_their_own(bench, tmp_path, capsys):
    out = tmp_path / "flags.json"
    args = ["--config", "configs/smoke.yaml", "--rounds", "2", "--chunks", "2", "--out", str(out)]
    # On top of the tests' own options (tests/conftest.py), which compile sooner than
    # XLA's defaults: every set's process, the reference's included, takes them.
    args += ["--base", TESTS_OWN]
    # navjax's own set is always run (the reference); one set XLA does not know.
    flags = ["--flags", "xla_no_such_option=1", "jax_no_such_option=1"]
    assert bench.main([*args, *flags]) == 0
    record = json.loads(out.read_text())
    own, bad = record["sets"][""], record["sets"]["--xla_no_such_option=1"]
    # Two processes with the same options train the same state, bit for bit.
    assert own["deterministic"] and own["same_bits"] and own["kernels"] > 100
    assert len(record["runs"][""]) == 2 and len(record["runs"]["--xla_no_such_option=1"]) == 1
    assert 0 < own["init_compile_s"][0] and 0 < own["chunk_compile_s"][0]
    assert list(bad) == ["error"]  # one line, naming the option
    assert bad["error"].endswith(": Unknown flag in XLA_FLAGS: --xla_no_such_option=1")
    jax_bad = record["sets"]["--jax_no_such_option=1"]["error"]
    assert jax_bad.endswith(": Unknown option --jax_no_such_option: JAX has no option of that name")
    assert record["machine"]["matmul_gflops"] > 0
    table = capsys.readouterr().out
    assert record["base"] == "--" + TESTS_OWN.replace(" ", " --")
    assert "| (the base alone) |" in table and "python benchmarks/compile_flags.py" in table
