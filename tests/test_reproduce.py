"""The reproduction script on a tiny budget: policies written and loadable, a model
interrupted mid-training continues from its checkpoint to the same policies, and a
second call skips what is done."""

import json

import jax
import numpy as np
import pytest

import navjax
from navjax import training
from navjax.training import checkpoint

pytestmark = pytest.mark.slow
TINY = [
    "env.num_envs=8",
    "env.episode_budget=50",
    "env.params.num_cylinders=8",
    "env.params.num_boxes=8",
    "agent.hidden=[32,32]",
    "agent.batch_size=32",
    "agent.buffer_size=4096",
    "train.total_env_steps=1600",
    "train.learning_starts=200",
    "train.updates_per_iter=1",
    "train.iters_per_chunk=50",
    "train.eval_episodes=0",
]


@pytest.fixture(scope="module")
def reproduce(load_benchmark):
    return load_benchmark("reproduce")


@pytest.fixture(scope="module")
def straight(reproduce, tmp_path_factory):
    out = tmp_path_factory.mktemp("straight")
    seconds = reproduce.train_seeds("ours", [0, 1], out, TINY)
    return out, seconds


def actor_leaves(run):
    return [np.asarray(x) for x in jax.tree.leaves(navjax.load_policy(run).params)]


def records(run):
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return [
        {k: v for k, v in json.loads(line).items() if "time" not in k and "per_s" not in k}
        for line in lines
    ]


def test_policies_written_and_loadable(straight):
    out, seconds = straight
    assert seconds > 0
    for seed in (0, 1):
        run = out / "policies" / f"ours-seed{seed}"
        policy = navjax.load_policy(run)
        action = policy(np.zeros(83, np.float32))
        assert action.shape == (2,) and np.all(np.abs(action) <= 1)
        summary = json.loads((run / "summary.json").read_text())
        assert summary["seed"] == seed and summary["env_steps"] == 1600
        assert len(records(run)) == 4
    # The two seeds are different networks.
    a, b = (actor_leaves(out / "policies" / f"ours-seed{s}") for s in (0, 1))
    assert any(not np.array_equal(x, y) for x, y in zip(a, b, strict=True))


class StopAfter(training.Sink):
    """Ctrl-C after chunk n."""

    def __init__(self, n):
        self.n = n

    def chunk(self, run, records):
        if records[0]["chunk"] == self.n:
            raise KeyboardInterrupt


def test_interrupted_model_continues_to_the_same_policies(reproduce, straight, tmp_path):
    out, work = tmp_path / "results", tmp_path / "work"
    with pytest.raises(training.Interrupted):
        reproduce.train_seeds("ours", [0, 1], out, TINY, work, 100, sinks=[StopAfter(2)])
    assert not (out / "policies").exists()
    assert checkpoint.steps(work / "ours") == [2]
    assert reproduce.train_seeds("ours", [0, 1], out, TINY, work) > 0
    assert not (work / "ours").exists()  # checkpoints deleted once the policies are written
    for seed in (0, 1):
        ref, run = (o / "policies" / f"ours-seed{seed}" for o in (straight[0], out))
        for x, y in zip(actor_leaves(ref), actor_leaves(run), strict=True):
            np.testing.assert_array_equal(x, y)
        assert records(run) == records(ref)


def test_second_call_skips_what_is_done(reproduce, straight, capsys):
    out = straight[0]
    args = ["--models", "ours", "--seeds", "2", "--out", str(out), "--no-sweep", *TINY]
    assert reproduce.main(args) == 0
    printed = capsys.readouterr().out
    assert "ours: all 2 seeds done, skipped" in printed
    log = json.loads((out / "reproduce.json").read_text())
    assert log["machine"]["cores"] >= 1 and "ours" not in log["models"]
