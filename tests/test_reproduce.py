"""The reproduction script on a tiny budget: policies written and loadable, a model
interrupted mid-training continues from its checkpoint to the same policies, and a
second call skips what is done; on Ray the same policies, a killed worker's training
continues from its checkpoint, and the results folder takes one reproduction at a time."""

import json
import os
import signal
import threading
import time

import jax
import numpy as np
import pytest

import navjax
from navjax import cluster, training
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


class ChunkLog(training.Sink):
    """Each chunk a process trains, as a line "pid chunk" of ``path``, a second apart
    (time for a test to kill the process mid-run)."""

    def __init__(self, path):
        self.path = path

    def chunk(self, run, records):
        with open(self.path, "a") as f:
            f.write(f"{os.getpid()} {records[0]['chunk']}\n")
        time.sleep(1.0)


def same_policies(a, b):
    for seed in (0, 1):
        ref, run = (o / "policies" / f"ours-seed{seed}" for o in (a, b))
        for x, y in zip(actor_leaves(ref), actor_leaves(run), strict=True):
            np.testing.assert_array_equal(x, y)
        assert records(run) == records(ref)


def test_on_ray_the_policies_of_a_local_run(reproduce, straight, ray_local, tmp_path, capsys):
    out, work = tmp_path / "results", tmp_path / "work"
    args = ["--models", "ours", "--seeds", "2", "--out", str(out), "--no-sweep", "--ray"]
    assert reproduce.main([*args, "--work-dir", str(work), *TINY]) == 0
    assert "ours: 2 seeds trained in" in capsys.readouterr().out
    same_policies(straight[0], out)
    assert json.loads((out / "reproduce.json").read_text())["models"]["ours"]["seeds"] == [0, 1]


def test_on_ray_a_killed_training_continues_from_its_checkpoint(
    reproduce, straight, ray_local, tmp_path
):
    out, work, log = tmp_path / "results", tmp_path / "work", tmp_path / "chunks.txt"

    def kill_after_a_checkpoint():
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            if (work / "ours").is_dir() and checkpoint.steps(work / "ours"):
                holder = json.loads((work / "ours" / training.LOCK_FILE).read_text())
                os.kill(holder["pid"], signal.SIGKILL)
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_after_a_checkpoint, daemon=True)
    killer.start()
    task = cluster.Task(
        reproduce.train_seeds,
        ("ours", [0, 1], out, TINY, work, 1),
        dict(sinks=[ChunkLog(log)], progress=False),
        name="ours",
        num_cpus=2,
    )
    cluster.run([task], ray=ray_local)
    killer.join()
    lines = [tuple(map(int, line.split())) for line in log.read_text().splitlines()]
    pids = list(dict.fromkeys(pid for pid, _ in lines))
    assert len(pids) == 2, lines  # killed once, retried once
    second = [chunk for pid, chunk in lines if pid == pids[1]]
    assert second[0] > 1 and second == list(range(second[0], 5))  # from the checkpoint on
    same_policies(straight[0], out)


def test_a_second_reproduction_on_one_folder_is_refused(reproduce, tmp_path, capsys):
    out = tmp_path / "results"
    out.mkdir()
    with training.RunLock(out):
        code = reproduce.main(["--models", "ours", "--out", str(out), "--no-sweep", *TINY])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "in use by process" in err and "\n" not in err


def test_a_bad_override_stops_before_anything_trains(reproduce, tmp_path, capsys, monkeypatch):
    def no_ray(*_):
        raise AssertionError("Ray started for a config that cannot train")

    monkeypatch.setattr(cluster, "connect", no_ray)
    out = tmp_path / "results"
    code = reproduce.main(["--models", "ours", "--out", str(out), "--ray", "agent.algo=ppo"])
    assert code == 2 and not (out / "policies").exists()
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ours: ") and "algo" in err and "\n" not in err
