"""Faults from outside the code, each in a process of its own: SIGKILL at random moments
and inside checkpoint and metrics writes, a full disk, a second process on the same run
folder, a lock left by a killed process, an unwritable folder. Every failure is one line
on stderr, never a traceback, and the run then resumes to exactly the state of a run
that was never interrupted.

Processes share the session's compilation cache (conftest), so each costs its start-up
and tracing, not a compilation."""

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from navjax import config, training
from navjax.training import checkpoint

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
HELPER = ROOT / "tests" / "training" / "faulty_run.py"
CHUNKS = 6
TRAIN = [
    "--config",
    str(ROOT / "configs" / "smoke.yaml"),
    "--no-progress",
    f"train.total_env_steps={400 * CHUNKS}",
    "train.checkpoint_every=1",
    "train.eval_episodes=10",
]


def launch(fault, *args, **kw):
    return subprocess.Popen(
        [sys.executable, str(HELPER), fault, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=kw.pop("cwd", ROOT),
        **kw,
    )


def run(fault, *args, timeout=300):
    p = launch(fault, *args)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def no_traceback(err):
    assert "Traceback" not in err and "Exception ignored" not in err, err


def one_error_line(err):
    lines = [x for x in err.strip().splitlines() if not x.startswith("warning: ")]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def final_state(run_dir):
    cfg = config.load(Path(run_dir) / "config.yaml")
    init = training.programs(cfg).init
    return checkpoint.restore(run_dir, jax.eval_shape(init, np.asarray([cfg.seed]))).state


def records(run_dir):
    lines = (Path(run_dir) / "metrics.jsonl").read_text().splitlines()
    return [
        {k: v for k, v in json.loads(x).items() if "time" not in k and "per_s" not in k}
        for x in lines
    ]


def assert_same_run(run_dir, reference):
    for x, y in zip(
        jax.tree.leaves(final_state(run_dir)), jax.tree.leaves(reference["state"]), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert records(run_dir) == reference["records"]
    summary = json.loads((Path(run_dir) / "summary.json").read_text())
    assert summary["eval"]["Rs"] == reference["summary"]["eval"]["Rs"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run, as a process of its own."""
    tmp = tmp_path_factory.mktemp("reference")
    rc, out, err = run("none", *TRAIN, f"run_dir={tmp}")
    assert rc == 0, err
    no_traceback(err)
    run_dir = tmp / "smoke"
    largest = {}
    for step in checkpoint.steps(run_dir):
        files = (run_dir / "checkpoints" / str(step)).rglob("*")
        largest[step] = max(p.stat().st_size for p in files if p.is_file())
    return {
        "dir": run_dir,
        "state": final_state(run_dir),
        "records": records(run_dir),
        "summary": json.loads((run_dir / "summary.json").read_text()),
        "largest": largest,
    }


def test_sigkill_anywhere_then_resume_is_bit_for_bit(reference, tmp_path):
    """One run killed inside each kind of write, and at random moments, then resumed."""
    rc, _, err = run("kill@state-written:2", *TRAIN, f"run_dir={tmp_path}")
    assert rc == -signal.SIGKILL, err
    run_dir = tmp_path / "smoke"
    assert checkpoint.steps(run_dir) == [1]  # the torn save never took chunk 2's name
    assert list((run_dir / "checkpoints").glob(".tmp-*"))
    resume = ["--resume", str(run_dir), "--no-progress"]
    kills = ["kill@manifest-half:2", "kill@renamed:1"]  # and metrics: the test below
    for fault in kills:
        rc, out, err = run(fault, *resume)
        assert rc == -signal.SIGKILL, err
        no_traceback(err)
        # Every metrics record is whole and the chunks run on from 1 without a gap.
        chunks = [r["chunk"] for r in records(run_dir)]
        assert chunks == list(range(1, len(chunks) + 1)) and len(chunks) >= 2
    # And at a random moment (benchmarks/soak.py does this 25 times and more).
    p = launch("none", *resume)
    time.sleep(random.Random(0).uniform(1.0, 8.0))
    p.send_signal(signal.SIGKILL)
    p.communicate()
    rc, out, err = run("none", *resume)
    assert rc == 0, err
    no_traceback(err)
    assert_same_run(run_dir, reference)
    assert not list((run_dir / "checkpoints").glob(".tmp-*"))


def test_a_kill_while_metrics_are_rewritten_loses_no_record(reference, tmp_path):
    run_dir = tmp_path / "smoke"
    shutil.copytree(reference["dir"], run_dir)
    # An extra record past the checkpoint, as a run killed after its chunk leaves.
    with (run_dir / "metrics.jsonl").open("a") as f:
        f.write(json.dumps({**reference["records"][-1], "chunk": CHUNKS + 1}) + "\n")
    before = (run_dir / "metrics.jsonl").read_text()
    text = (run_dir / "config.yaml").read_text()
    (run_dir / "config.yaml").write_text(
        text.replace(f"total_env_steps: {400 * CHUNKS}", f"total_env_steps: {400 * CHUNKS + 400}")
    )
    rc, _, err = run("kill@metrics-rewrite:1", "--resume", str(run_dir), "--no-progress")
    assert rc == -signal.SIGKILL, err
    assert (run_dir / "metrics.jsonl").read_text() == before


def test_a_full_disk_is_one_line_and_the_run_resumes(reference, tmp_path):
    # No file may grow past 20 kB: metrics, TensorBoard events and manifests stay below
    # that, every checkpoint's arrays do not.
    limit = 20_000
    ref = reference["dir"]
    assert all(reference["largest"][s] > limit for s in reference["largest"])
    small = [ref / "metrics.jsonl", *ref.glob("tb/*"), ref / "checkpoints" / "6" / "navjax.json"]
    assert max(p.stat().st_size for p in small) < limit
    # The reference as it stood after chunk 5; chunk 6 then meets a full disk.
    run_dir = tmp_path / "smoke"
    shutil.copytree(ref, run_dir)
    shutil.rmtree(run_dir / "checkpoints" / str(CHUNKS))
    for name in ("summary.json", "policy"):
        shutil.rmtree(run_dir / name) if name == "policy" else (run_dir / name).unlink()
    rc, out, err = run(f"fsize={limit}", "--resume", str(run_dir), "--no-progress")
    assert rc == training.WriteFailed.exit_code, err
    no_traceback(err)
    line = one_error_line(err)
    assert line.startswith(f"error: cannot write checkpoint {CHUNKS} in ")
    assert ": File too large (errno 27); " in line, line
    assert f"the last complete checkpoint is chunk {CHUNKS - 1}" in line
    assert checkpoint.steps(run_dir) == [CHUNKS - 1]
    assert not list((run_dir / "checkpoints").glob(".tmp-*"))  # the torn save is removed
    # Space is back: the run resumes and ends as if nothing had happened.
    rc, out, err = run("none", "--resume", str(run_dir), "--no-progress")
    assert rc == 0, err
    assert_same_run(run_dir, reference)


def test_a_second_process_is_refused_and_a_killed_ones_lock_taken_over(reference, tmp_path):
    run_dir = tmp_path / "smoke"
    shutil.copytree(reference["dir"], run_dir)
    # An unfinished run: one more chunk to go.
    text = (run_dir / "config.yaml").read_text()
    (run_dir / "config.yaml").write_text(
        text.replace(f"total_env_steps: {400 * CHUNKS}", f"total_env_steps: {400 * CHUNKS + 400}")
    )
    holder = launch("hold-lock=120", str(run_dir))
    assert holder.stdout.readline().strip() == "holding"
    rc, out, err = run("none", "--resume", str(run_dir), "--no-progress")
    assert rc == 2
    line = one_error_line(err)
    assert f"is in use by process {holder.pid} since " in line
    holder.send_signal(signal.SIGKILL)
    holder.communicate()
    rc, out, err = run("none", "--resume", str(run_dir), "--no-progress")
    assert rc == 0, err
    assert f"took over the lock of process {holder.pid}" in err and "no longer running" in err
    assert records(run_dir)[-1]["chunk"] == CHUNKS + 1


def test_an_unwritable_run_folder_is_one_line(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    rc, out, err = run("none", *TRAIN, f"run_dir={blocker / 'runs'}")
    assert rc == training.WriteFailed.exit_code
    no_traceback(err)
    assert "cannot create" in one_error_line(err)
    assert os.path.getsize(blocker) == 0
