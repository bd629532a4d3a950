"""benchmarks/paper_protocol.py: exports at training budgets from one vmapped run, the
exact sign-flip test, the paper's convergence measure and the report."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

import navjax
from navjax import config


@pytest.fixture(scope="module")
def pp(load_benchmark):
    return load_benchmark("paper_protocol")


def test_every_config_is_the_papers_regime(pp):
    for model in (*pp.MODELS, *pp.WIDE):
        cfg = config.load(pp.CONFIGS / f"{model}.yaml")
        assert cfg.env.num_envs == 1 and cfg.agent.buffer_size == 10_000
        assert cfg.train.updates_per_iter == 1 and cfg.env.episode_budget == 400
        assert cfg.train.max_episodes == 400
        wide = model in pp.WIDE
        assert cfg.agent.hidden == ([256, 256] if wide else [64, 64])
    assert config.load(pp.CONFIGS / "td3.yaml").agent.algo == "td3"
    assert config.load(pp.CONFIGS / "ddpg.yaml").env.state_space == "baseline"
    assert config.load(pp.CONFIGS / "model2.yaml").env.reward_schedule == "model2"


def test_the_sign_flip_test_is_exact(pp):
    assert pp.sign_flip_p([1, 2, 3, 4, 5]) == pytest.approx(1 / 32)
    assert pp.sign_flip_p([-1, -2, -3, -4, -5]) == pytest.approx(1.0)
    # Sum 2: of the 8 sign patterns of (1, -1, 2), 3 sum to 2 or more; zeros count twice.
    assert pp.sign_flip_p([1.0, -1.0, 2.0, 0.0, 0.0]) == pytest.approx(3 / 8)


def test_convergence_reads_the_return_curve(pp):
    # 100 chunks of 4 episodes: returns rise linearly over episodes 0-200, then flat.
    chunks, done = [], 0
    for _ in range(100):
        done += 4
        r = min(done, 200) * 1.0
        chunks.append([done, 4, 4 * r])
    at = pp.convergence({"curve": [chunks], "budgets": [400]})[0]
    assert 170 <= at <= 215  # 90% of the way from the start to the plateau


SMALL = ["agent.hidden=[8,8]", "agent.batch_size=16", "train.learning_starts=50",
         "train.iters_per_chunk=100"]  # fmt: skip


@pytest.fixture(scope="module")
def whole(pp, tmp_path_factory):
    """A small SAC of two seeds to budgets of 2 and 4 episodes, in one call."""
    out = tmp_path_factory.mktemp("whole")
    return out, pp.train_model("sac", [0, 1], [2, 4], out, SMALL)


@pytest.mark.slow
def test_a_run_exports_every_seed_at_each_budget(pp, whole):
    out, rec = whole
    assert rec["seeds"] == [0, 1] and rec["machine"]["cores"] >= 1
    for seed in (0, 1):
        for n in (2, 4):
            where = pp.export_dir(out, "sac", seed, n)
            summary = json.loads((where / "summary.json").read_text())
            assert summary["episodes"] >= n and summary["seed"] == seed
            assert navjax.load_policy(where).state_space == "baseline"
    curve = rec["curve"][0]
    assert curve[-1][0] >= 4 and sum(c[1] for c in curve) == curve[-1][0]
    assert "stretches" not in rec and not (out / "sac" / "checkpoints").exists()


@pytest.mark.slow
def test_a_run_stopped_at_each_chunk_goes_on_bit_for_bit(pp, whole, tmp_path):
    """Past its deadline a run checkpoints after one chunk and returns None; called again
    it goes on from the checkpoint, and the whole makes the same exports and curve as
    the run in one call. Called once more, it trains nothing."""
    out, rec = whole
    calls, got = 0, None
    while got is None:
        got = pp.train_model("sac", [0, 1], [2, 4], tmp_path, SMALL, deadline=0.0)
        calls += 1
        if got is None:
            assert (tmp_path / "sac" / "checkpoints").is_dir()
    assert calls == len(rec["curve"][0]) > 1
    assert got["curve"] == rec["curve"]
    assert [s["to_chunk"] for s in got["stretches"]] == list(range(1, calls + 1))
    assert not (tmp_path / "sac" / "checkpoints").exists()
    for seed in (0, 1):
        for n in (2, 4):
            a = navjax.load_policy(pp.export_dir(out, "sac", seed, n)).params
            b = navjax.load_policy(pp.export_dir(tmp_path, "sac", seed, n)).params
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
                np.testing.assert_array_equal(x, y)
    again = pp.train_model("sac", [0, 1], [2, 4], tmp_path, SMALL, deadline=0.0)
    assert again == json.loads((tmp_path / "sac" / "train.json").read_text())


def test_a_checkpoint_of_another_run_is_refused_in_one_line(pp, tmp_path, capsys):
    from navjax.training import checkpoint

    (tmp_path / "sac" / "checkpoints" / "3").mkdir(parents=True)
    manifest = {"format": 1, "step": 3, "identity": {"seeds": [7]}, "signature": {}, "files": {}}
    (tmp_path / "sac" / "checkpoints" / "3" / checkpoint.MANIFEST).write_text(json.dumps(manifest))
    code = pp.main(["--models", "sac", "--seeds", "2", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "another run" in err, err


def test_the_report_tests_each_claim(pp):
    rng = np.random.default_rng(0)
    results = {}
    for m, level in (("ours", 90), ("sac", 80)):
        results[m] = {str(s): {"400": {sc: level + rng.normal() for sc in pp.SCENES}}
                      for s in range(5)}  # fmt: skip
    rows = pp.tests(results, "400", pp.CLAIMS)
    assert [r["claim"] for r in rows] == ["ours > sac"]
    assert rows[0]["over_seeds"]["p"] == pytest.approx(1 / 32)
    assert rows[0]["over_scenes"]["p"] == pytest.approx(1 / 1024)
    text = pp.report(None, results, {})
    assert "| ours > sac | 5 |" in text and "density-5" in text


def test_convergence_by_rs_is_the_first_budget_near_the_best(pp):
    curves = {"0": (10, 50, 95, 100, 60), "1": (80, 20, 30, 40, 50), "2": (0, 0, 0, 0, 0)}
    budgets = ("100", "200", "400", "1000", "3000")
    results = {"ours": {s: {b: dict.fromkeys(pp.SCENES, v) for b, v in zip(budgets, c, strict=True)}
                        for s, c in curves.items()}}  # fmt: skip
    # 95 >= 0.9 * 100 at 400; 80 is the best of seed 1; all zeros reach 0 at once.
    assert pp.rs_convergence(results, "ours") == [400, 100, 100]
    assert pp.rs_convergence(results, "sac") == []
    assert "| 400, 100, 100 |" in pp.report(None, results, {"ours": _record(pp)})


def _record(pp):
    """A train.json record of three seeds with flat return curves."""
    machine = {"cpu": "test", "cores": 2, "matmul_gflops": 1.0}
    return {"seeds": [0, 1, 2], "train_seconds": 1.0, "budgets": [100], "machine": machine,
            "curve": [[[e, 1, 1.0] for e in range(1, 101)] for _ in range(3)]}  # fmt: skip


def test_the_long_results_are_the_docs_table(pp):
    """results/paper-protocol-long: every model's five seeds at each budget to 3,000
    episodes, and their mean Rs over the ten scenes (with the seeds' range from 1,000 on)
    the table of docs/paper-protocol.md."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    rs = json.loads((root / "results" / "paper-protocol-long" / "results.json").read_text())["rs"]
    doc = (root / "docs" / "paper-protocol.md").read_text()
    for model in pp.MODELS:
        seeds = rs[model]
        assert sorted(seeds) == ["0", "1", "2", "3", "4"]
        cells = []
        for b in ("100", "200", "400", "1000", "3000"):
            per = np.array([[seeds[s][b][sc] for sc in pp.SCENES] for s in seeds])
            cell = f"{per.mean():.1f}"
            if int(b) >= 1000:
                cell += f" [{per.mean(1).min():.0f}, {per.mean(1).max():.0f}]"
            cells.append(cell)
        assert f"| {model} | " + " | ".join(cells) + " |" in doc, (model, cells)


def test_the_wide_results_are_the_docs_table(pp):
    """results/paper-protocol-width: each export loads as the paper's 2 x 256 actor, and
    the mean Rs per budget is the table of docs/paper-protocol.md."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = root / "results" / "paper-protocol-width"
    rs = json.loads((out / "results.json").read_text())["rs"]
    doc = (root / "docs" / "paper-protocol.md").read_text()
    for model, label in (("paper-width", "ours"), ("paper-width-sac", "sac")):
        seeds = rs[model]
        assert sorted(seeds) == ["0", "1", "2"]
        # As the report's mean: over a (seeds, scenes) array.
        means = [np.array([[seeds[s][b][sc] for sc in pp.SCENES] for s in seeds]).mean()
                 for b in ("100", "200", "400")]  # fmt: skip
        assert (
            f"| {label}, 2 x 256 (3 seeds) | " + " | ".join(f"{m:.1f}" for m in means) + " |" in doc
        )
    policy = navjax.load_policy(out / "paper-width" / "seed0" / "e400")
    kernel = policy.params["params"]["MLP_0"]["Dense_0"]["kernel"]
    assert kernel.shape == (83, 256) and policy.state_space == "proposed"
