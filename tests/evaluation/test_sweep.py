"""benchmarks/sweep.py on two policies of one architecture: every paper scene scored, the
tables and figures written, and one compiled evaluation program per scene family
(not per scene, not per policy)."""

import csv
from pathlib import Path

import pytest

from navjax import config, training
from navjax.env import PAPER_SCENES
from navjax.xla import TRACES

pytestmark = pytest.mark.slow
CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture(scope="module")
def two_policies(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runs")
    runs = []
    for seed in (0, 1):
        cfg = config.load(
            CONFIGS / "smoke.yaml", [f"run_dir={tmp}", f"seed={seed}", "train.eval_episodes=0"]
        )
        runs.append(training.train(cfg, progress=False, say=lambda m: None).run_dir)
    return runs


def sweep_args(runs, out, *extra):
    return ["--runs", *map(str, runs), "--episodes", "20", "--no-grid", "--out", str(out), *extra]


def read_rows(out):
    with (out / "sweep.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def local_sweep(load_benchmark, two_policies, tmp_path_factory):
    sweep = load_benchmark("sweep")
    before = TRACES["run_episodes"]
    out = tmp_path_factory.mktemp("sweep")
    sweep.main(sweep_args(two_policies, out))
    return out, TRACES["run_episodes"] - before


def test_one_program_per_scene_family(two_policies, local_sweep):
    out, traces = local_sweep
    # Two families (density: 150 + 150 slots, dynamic: 15 + 15), each evaluated in one
    # program and flown for the trajectory figures in another: four, for both policies.
    assert traces == 4
    rows = read_rows(out)
    assert sorted((r["run"], r["scene"]) for r in rows) == sorted(
        (str(p), s) for p in two_policies for s in PAPER_SCENES
    )
    assert all(int(r["episodes"]) == 20 for r in rows)
    assert "den 1" in (out / "tables.md").read_text()
    assert (out / "figures" / "trajectories_smoke_dynamic-5.png").stat().st_size > 1000


def test_on_ray_the_rows_of_a_local_sweep(
    load_benchmark, two_policies, local_sweep, ray_local, tmp_path
):
    pytest.importorskip("ray")
    sweep = load_benchmark("sweep")
    out = tmp_path / "out"
    sweep.main(sweep_args(two_policies, out, "--ray", "--task-cpus", "1"))
    assert read_rows(out) == read_rows(local_sweep[0])  # every figure, the run as given
    assert (out / "tables.md").read_text() == (local_sweep[0] / "tables.md").read_text()
    figures = sorted(p.name for p in (out / "figures").iterdir())
    assert figures == sorted(p.name for p in (local_sweep[0] / "figures").iterdir())


def test_each_policy_flies_under_its_run_s_fields(load_benchmark, monkeypatch):
    """A correction to the plan follower on a costly ring is flown as its run flew: the
    plan state, the correction's weight and the plan's fields reach every scene's
    params (without them its action would be flown alone)."""
    import numpy as np

    sweep = load_benchmark("sweep")
    seen = []

    def fake_run(policy, env, params, key, episodes, **kw):
        seen.append(params)
        one = np.ones(episodes)
        return {"outcome": one.astype(int), "length": one * 100, "path_length": one * 10.0}

    monkeypatch.setattr(sweep, "run_episodes", fake_run)
    settings = dict(episodes=2, grid_episodes=2, seed=0, dynamics="kinematic", fine=False)
    rows, _ = sweep.evaluate_run("results/policies/generalist-ring-seed0", settings, False)
    assert len(rows) == len(PAPER_SCENES) == len(seen)
    fields = [(p.state_space, p.residual, p.plan_inflate, p.plan_inflate_cost) for p in seen]
    assert set(fields) == {("plan", 0.3, 2, 2.0)}
