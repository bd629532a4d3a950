"""benchmarks/time_to_success.py: the seconds to a held-out level, its table and figure."""

import json

import pytest

from navjax import config


def row(cfg, seed, to90, to95, final=96.0):
    return {
        "config": cfg,
        "seed": seed,
        "seconds_to": {"90": to90, "95": to95},
        "final_Rs": {"value": final},
        "wall_s": 100.0 + seed,
        "heldout_curve": [(10.0, 1000, 50.0), (20.0, 2000, 96.0)],
    }


def test_table_gives_median_and_range_and_counts_misses(load_benchmark, tmp_path):
    tts = load_benchmark("time_to_success")
    rows = [row("a.yaml", 0, 30, 60), row("a.yaml", 1, 50, None), row("a.yaml", 2, 40, 80)]
    md = tts.table(rows)
    want = "| a | 3 | 40 [30, 50] | 70 [60, 80], 1 not reached | 96 [96, 96] | 101 [100, 102] |"
    assert want in md
    tts.figure(rows, tmp_path / "f.png")
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"


def smoke_args(tts, tmp_path, *extra):
    smoke = str(tts.ROOT / "configs" / "smoke.yaml")
    args = ["--configs", smoke, "--seeds", "0", "--heldout-every", "2"]
    args += ["--heldout-episodes", "10", "--target", "0", "--warm-cache", *extra]
    return [*args, "--out", str(tmp_path / "t.json"), "--figure", str(tmp_path / "t.png")]


@pytest.fixture(scope="module")
def local_record(load_benchmark, tmp_path_factory):
    tts = load_benchmark("time_to_success")
    tmp = tmp_path_factory.mktemp("tts")
    assert tts.main(smoke_args(tts, tmp)) == 0
    return json.loads((tmp / "t.json").read_text()), tmp


@pytest.mark.slow
def test_a_real_run_is_timed_from_the_command_start(local_record):
    record, tmp = local_record
    assert record["machine"]["matmul_gflops"] > 0 and "--seeds 0" in record["command"]
    (r,) = record["rows"]
    chunks = config.load(r["config"]).train.total_env_steps // 400
    assert len(r["heldout_curve"]) == chunks // 2 and r["stopped_by"] == "steps"
    times = [c[0] for c in r["heldout_curve"]]
    assert r["startup_s"] > 0 and times == sorted(times) and times[-1] < r["wall_s"]
    assert (tmp / "t.png").stat().st_size > 1000


@pytest.mark.slow
def test_on_ray_the_same_run(load_benchmark, local_record, ray_local, tmp_path):
    pytest.importorskip("ray")
    tts = load_benchmark("time_to_success")
    assert tts.main(smoke_args(tts, tmp_path, "--ray", "--task-cpus", "2")) == 0
    (here,) = local_record[0]["rows"]
    (there,) = json.loads((tmp_path / "t.json").read_text())["rows"]
    assert there["final_Rs"] == here["final_Rs"] and there["env_steps_to"] == here["env_steps_to"]
    assert [c[1:] for c in there["heldout_curve"]] == [c[1:] for c in here["heldout_curve"]]


@pytest.mark.slow
def test_on_ray_a_run_that_fails_is_one_line(load_benchmark, ray_local, tmp_path, capsys):
    pytest.importorskip("ray")
    tts = load_benchmark("time_to_success")
    assert tts.main(smoke_args(tts, tmp_path, "--ray", "--set", "agent.algo=ppo")) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: smoke seed 0: smoke-seed0 exited 2")
