"""The runner in-process: the run folder it writes, sinks, resume (bit for bit after an
interruption, from the newest usable checkpoint when the latest is torn or corrupt),
checkpoints of another run, the folder lock, divergence, and the command's errors.

Every run here shares one compiled program (the smoke config; only its length and
checkpointing differ, which the program does not depend on)."""

import dataclasses
import json
import os
import pickle
import shutil
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np
import pytest

import navjax
from navjax import config, storage, training
from navjax import train as train_lib
from navjax.training import checkpoint

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
CHUNKS = 6


def smoke(tmp_path, *overrides, chunks=CHUNKS):
    return config.load(
        CONFIGS / "smoke.yaml",
        [
            f"run_dir={tmp_path}",
            f"train.total_env_steps={400 * chunks}",
            "train.checkpoint_every=1",
            "train.eval_episodes=10",
            *overrides,
        ],
    )


def quiet(**kw):
    return dict(progress=False, say=lambda m: None, **kw)


def leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def records(run, name="metrics.jsonl"):
    lines = (Path(run) / name).read_text().splitlines()
    return [
        {k: v for k, v in json.loads(x).items() if "time" not in k and "per_s" not in k}
        for x in lines
    ]


def final_state(run):
    """The training state of a run's newest checkpoint."""
    cfg = config.load(Path(run) / "config.yaml")
    init = training.programs(cfg).init
    seeds = training.read_seeds(Path(run), cfg)
    return checkpoint.restore(run, jax.eval_shape(init, np.asarray(seeds))).state


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run of CHUNKS chunks."""
    tmp = tmp_path_factory.mktemp("reference")
    began = time.time()
    result = training.train(smoke(tmp), **quiet())
    result.timed = (began, time.time())
    return result


class Collect(training.Sink):
    def __init__(self, stop_at=None):
        self.opened, self.chunks, self.closed, self.stop_at = 0, [], 0, stop_at

    def open(self, run):
        self.opened += 1
        self.start = run.start_chunk

    def chunk(self, run, recs):
        self.chunks.append(recs)
        if self.stop_at is not None and recs[0]["chunk"] == self.stop_at:
            raise KeyboardInterrupt

    def close(self, run):
        self.closed += 1


def test_the_run_folder(reference):
    run = reference.run_dir
    assert run.name == "smoke" and reference.seeds == [0]
    assert json.loads((run / "run.json").read_text()) == {"seeds": [0]}
    assert [r["chunk"] for r in records(run)] == list(range(1, CHUNKS + 1))
    assert records(run)[-1]["env_steps"] == 400 * CHUNKS
    assert list((run / "tb").glob("events.out.tfevents.*"))
    # Only the newest two checkpoints are kept, each with its manifest.
    assert checkpoint.steps(run) == [CHUNKS - 1, CHUNKS]
    meta = checkpoint.read_manifest(run, CHUNKS)
    assert meta["format"] == checkpoint.FORMAT and len(meta["records"][0]) == CHUNKS
    assert not list((run / "checkpoints").glob(".tmp-*"))
    policy = navjax.load_policy(run)
    assert policy(np.zeros(83, np.float32)).shape == (2,)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["chunks"] == CHUNKS and summary["seeds_in_program"] == 1
    # The clock's start in Unix time: after the call began, its seconds before the end.
    began, ended = reference.timed
    assert began < summary["started_at"] < summary["started_at"] + summary["total_seconds"] < ended
    assert summary["started_at"] + reference.records[0][0]["time_s"] < ended
    assert summary["machine"]["cores"] >= 1 and summary["machine"]["matmul_gflops"] > 0
    ev = summary["eval"]
    assert ev["episodes"] == 10 and ev["eval_seed"] == 1_000_003
    assert summary["eval_from_confirmation"] is False  # no target stop: its own evaluation
    assert ev["Rs"]["value"] + ev["Rc"]["value"] + ev["Rl"]["value"] == pytest.approx(100)
    assert (run / ".lock").read_text() == ""  # released


def test_final_evaluation_uses_the_evaluation_stream(reference):
    """The summary's numbers are those of evaluate() from eval_key on the config's scene."""
    from navjax.evaluate import eval_key, evaluate

    policy = navjax.load_policy(reference.run_dir)
    cfg = smoke(reference.run_dir.parent)
    again = evaluate(policy, "train", eval_key(1_000_003), 10, **config.env_overrides(cfg))
    summary = json.loads((reference.run_dir / "summary.json").read_text())
    assert again["Rs"] == summary["eval"]["Rs"] and again["N_step"] == summary["eval"]["N_step"]


def test_a_second_run_of_a_name_gets_its_own_folder(reference):
    cfg = smoke(reference.run_dir.parent, chunks=1)
    result = training.train(cfg, **quiet())
    assert result.run_dir.name == "smoke-1"
    assert [r["chunk"] for r in records(reference.run_dir)] == list(range(1, CHUNKS + 1))


def test_sinks_are_called_and_can_be_dropped(tmp_path):
    sink = Collect()
    result = training.train(smoke(tmp_path, chunks=2), sinks=[sink], **quiet())
    assert (sink.opened, sink.closed, sink.start) == (1, 1, 0)
    assert [recs[0]["chunk"] for recs in sink.chunks] == [1, 2]
    assert sink.chunks[-1][0] == result.records[0][-1]
    # Without the JSONL and TensorBoard sinks there is no metrics file and no events.
    assert not (result.run_dir / "metrics.jsonl").exists()
    assert not (result.run_dir / "tb").exists()
    assert (result.run_dir / "summary.json").is_file()


def test_a_pool_that_runs_short_is_named_once(reference, tmp_path, monkeypatch):
    # The pool's count of fresh episodes against a chunk's takes: the first chunk also
    # takes the 8 environments' first episodes.
    recs = reference.records[0]
    trainer = SimpleNamespace(pool_size=4, local_envs=8, devices=1)
    first = 8 + recs[0]["episodes_in_chunk"]
    assert training.records.pool_overrun(recs[:1], trainer) == (
        f"chunk 1 took {first} fresh episodes from a pool of 4 (train.reset_pool): "
        f"{first - 4} flew twice; a larger train.reset_pool draws them all"
    )
    n = 5
    later = {**recs[1], "episodes_in_chunk": n}  # a later chunk that ended 5
    trainer.pool_size = n
    assert training.records.pool_overrun([later], trainer) is None
    trainer.pool_size -= 1
    assert f"took {n} fresh episodes from a pool of {n - 1} " in (
        training.records.pool_overrun([later], trainer)
    )
    trainer.pool_size, trainer.devices = 1, 2
    assert f"took {-(-n // 2)} fresh episodes per device" in (
        training.records.pool_overrun([later], trainer)
    )
    # The smoke config's pool (408) holds every take: no warning.
    trainer = SimpleNamespace(pool_size=408, local_envs=8, devices=1)
    assert all(training.records.pool_overrun([r], trainer) is None for r in recs)
    # The run says it once, however many chunks run short.
    monkeypatch.setattr(training.records, "pool_overrun", lambda new, t: f"short {new[0]['chunk']}")
    warned = []
    training.train(smoke(tmp_path, chunks=2), sinks=[], warn=warned.append, **quiet())
    assert warned == ["short 1"]


def test_interrupted_run_resumes_bit_for_bit(reference, tmp_path):
    sink = Collect(stop_at=3)
    with pytest.raises(training.Interrupted, match="checkpoint at chunk 3; continue with"):
        training.train(smoke(tmp_path), sinks=[*training.default_sinks(False), sink], **quiet())
    run = tmp_path / "smoke"
    assert sink.closed == 1 and checkpoint.steps(run)[-1] == 3
    assert not (run / "summary.json").exists()
    resumed = training.train(smoke(tmp_path), run_dir=run, resume=True, **quiet())
    leaves_equal(resumed.state, reference.state)
    assert records(run) == records(reference.run_dir)


@pytest.mark.slow
def test_runs_and_resumes_of_one_program_compile_it_once(reference, tmp_path):
    from navjax.xla import LOWERINGS, TRACES

    # Traces, and lowerings: a resumed state placed otherwise than a fresh one would
    # lower (and compile) the chunk again without tracing it again.
    before = (TRACES["train.chunk"], TRACES["run_episodes"], LOWERINGS.copy())
    training.train(smoke(tmp_path, "name=a", chunks=2), **quiet())
    with pytest.raises(training.Interrupted):
        training.train(smoke(tmp_path, "name=b"), sinks=[Collect(stop_at=1)], **quiet())
    training.train(smoke(tmp_path), run_dir=tmp_path / "b", resume=True, **quiet())
    # The policy exported by a run is evaluated by the same program as the run's own.
    from navjax.evaluate import eval_key, evaluate

    cfg = smoke(tmp_path)
    evaluate(
        navjax.load_policy(tmp_path / "b"), "train", eval_key(3), 10, **config.env_overrides(cfg)
    )
    assert (TRACES["train.chunk"], TRACES["run_episodes"]) == before[:2]
    assert LOWERINGS == before[2], LOWERINGS - before[2]


def test_evaluations_share_one_program_compiled_ahead_once(tmp_path):
    from navjax.evaluation import rollouts
    from navjax.xla import LOWERINGS, watch_lowerings

    watch_lowerings()
    # Episode counts no other test uses: programs of their own.
    cfg = smoke(tmp_path, "train.heldout_every=1", "train.heldout_episodes=7", chunks=2)
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, eval_episodes=11))
    before = LOWERINGS["jit(run)"]
    result = training.train(cfg, **quiet())
    assert [r["heldout_Rs"] is not None for r in result.records[0]] == [True, True]
    # The held-out and the final evaluation fly 7 episodes a call, in one program
    # lowered once, by the thread that compiled it ahead (a plain call would have
    # lowered it a second time).
    assert LOWERINGS["jit(run)"] - before == 1
    ahead = {
        shape[0]: program.future
        for (_, (_, leaves)), program in rollouts._AHEAD.items()
        for shape, dtype, _ in leaves
        if jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key)
    }
    assert 11 not in ahead and ahead[7].done() and ahead[7].exception() is None
    # The final evaluation flew the 11 episodes of eval_key(eval_seed), 7 at a time:
    # the same episodes, with the same results, as 11 at once.
    from navjax.evaluate import eval_key
    from navjax.evaluate import evaluate as evaluate_policy

    policy = navjax.load_policy(result.run_dir / "policy")
    overrides = config.env_overrides(cfg)
    whole = evaluate_policy(policy, "train", eval_key(cfg.train.eval_seed), 11, **overrides)
    summary = json.loads((result.run_dir / "summary.json").read_text())
    same = {**whole, "eval_seed": cfg.train.eval_seed}
    assert json.dumps(summary["eval"], sort_keys=True) == json.dumps(same, sort_keys=True)


@pytest.mark.slow
def test_the_init_compiled_faster_is_the_same_state(tmp_path):
    # INIT_COMPILER_OPTIONS: the init, at XLA's optimisation level 1, against the default.
    init = training.programs(smoke(tmp_path)).init
    seeds = jax.numpy.asarray([3, 4])  # two seeds: the vmapped init of several
    lowered = init.lower(seeds)
    # Options given to compile() come after the jit's own and win.
    default = lowered.compile(compiler_options={"xla_backend_optimization_level": 3})
    leaves_equal(lowered.compile()(seeds), default(seeds))


def test_the_tensorboard_sink_does_not_import_torch(tmp_path):
    # tensorboardX imports PyTorch where it is installed; a stand-in that records its
    # import shows whether the sink's import of tensorboardX took it in.
    fake = tmp_path / "torch"
    fake.mkdir()
    marker = tmp_path / "imported"
    (fake / "__init__.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    code = (
        "import sys; from navjax import training; training.sinks._tensorboardx(); "
        "assert 'torch' not in sys.modules; import torch"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    # Blocked while tensorboardX loaded, importable again afterwards.
    assert marker.exists()


@pytest.mark.slow
def test_data_parallel_run_keeps_one_learner_and_resumes(tmp_path):
    """Two devices: environments and replay split, the learner the same on both, and a
    resume continues as an uninterrupted run does."""
    cfg = smoke(tmp_path, "train.devices=2", "name=dp", chunks=3)
    whole = training.train(cfg, **quiet())
    agent = jax.device_get(whole.state.agent)
    for x in jax.tree.leaves(agent):
        assert x.shape[:2] == (1, 2)
        np.testing.assert_array_equal(x[:, 0], x[:, 1])
    envs = jax.device_get(whole.state.obs)
    assert envs.shape[:2] == (1, 2) and not np.array_equal(envs[0, 0], envs[0, 1])
    assert whole.records[0][-1]["env_steps"] == 3 * 400 and whole.records[0][-1]["updates"] > 0
    assert navjax.load_policy(tmp_path / "dp").params is not None
    with pytest.raises(training.Interrupted):
        training.train(
            smoke(tmp_path, "train.devices=2", "name=cut", chunks=3),
            sinks=[Collect(stop_at=2)],
            **quiet(),
        )
    resumed = training.train(cfg, run_dir=tmp_path / "cut", resume=True, **quiet())
    leaves_equal(resumed.state, whole.state)


def test_resume_of_a_complete_run_does_nothing(reference):
    said = []
    result = training.train(
        smoke(reference.run_dir.parent),
        run_dir=reference.run_dir,
        resume=True,
        progress=False,
        say=said.append,
    )
    assert any("is complete" in m for m in said)
    assert result.summaries[0]["chunks"] == CHUNKS


def test_torn_latest_checkpoint_falls_back(reference, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(reference.run_dir, run)
    files = [p for p in (run / "checkpoints" / str(CHUNKS)).rglob("*") if p.is_file()]
    biggest = max(files, key=lambda p: p.stat().st_size)
    with biggest.open("r+b") as f:
        f.truncate(biggest.stat().st_size // 2)
    warned = []
    result = training.train(
        smoke(tmp_path), run_dir=run, resume=True, warn=warned.append, **quiet()
    )
    assert len(warned) == 1 and "\n" not in warned[0]
    assert f"skipped checkpoint {CHUNKS}" in warned[0] and "truncated" in warned[0]
    leaves_equal(result.state, reference.state)
    assert records(run) == records(reference.run_dir)


def test_corrupt_checkpoint_falls_back_and_none_usable_is_one_line(reference, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(reference.run_dir, run)
    for step in checkpoint.steps(run):
        files = [p for p in (run / "checkpoints" / str(step) / "state").rglob("*") if p.is_file()]
        biggest = max(files, key=lambda p: p.stat().st_size)
        data = bytearray(biggest.read_bytes())
        data[len(data) // 2] ^= 0xFF  # same size, one byte changed
        biggest.write_bytes(bytes(data))
    (run / "checkpoints" / str(CHUNKS) / checkpoint.MANIFEST).unlink()  # a torn save
    warned = []
    with pytest.raises(training.BadInput) as err:
        training.train(smoke(tmp_path), run_dir=run, resume=True, warn=warned.append, **quiet())
    msg = str(err.value)
    assert "no usable checkpoint" in msg and "\n" not in msg
    assert f"{CHUNKS} (it has no navjax.json" in msg and "corrupt" in msg
    assert len(warned) == 2


@pytest.mark.parametrize(
    "override,key",
    [
        ("env.state_space=baseline", "env.state_space='proposed' there, 'baseline' here"),
        ("agent.hidden=[16,16]", "agent.hidden=[32, 32] there, [16, 16] here"),
        ("agent.algo=td3", "agent.algo='sac' there, 'td3' here"),
    ],
)
def test_a_checkpoint_of_another_config_is_refused(reference, tmp_path, override, key):
    run = tmp_path / "run"
    shutil.copytree(reference.run_dir, run)
    cfg = smoke(tmp_path, override)
    (run / "config.yaml").write_text(config.to_yaml(cfg))
    before = sorted(p.name for p in run.iterdir())
    assert train_lib.main(["--resume", str(run), "--no-progress"]) == 2
    with pytest.raises(training.BadInput) as err:
        training.train(cfg, run_dir=run, resume=True, **quiet())
    assert key in str(err.value) and "is of another run" in str(err.value)
    assert sorted(p.name for p in run.iterdir()) == before


def test_a_newer_format_is_refused(reference, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(reference.run_dir, run)
    path = run / "checkpoints" / str(CHUNKS) / checkpoint.MANIFEST
    meta = json.loads(path.read_text())
    path.write_text(json.dumps({**meta, "format": checkpoint.FORMAT + 1}))
    with pytest.raises(training.BadInput, match=f"has format {checkpoint.FORMAT + 1}, newer"):
        training.train(smoke(tmp_path), run_dir=run, resume=True, **quiet())


def test_loading_never_unpickles(reference, monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("pickle used")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "Unpickler", refuse)
    monkeypatch.setattr(np, "load", refuse)
    leaves_equal(final_state(reference.run_dir), reference.state)
    navjax.load_policy(reference.run_dir)


def test_a_write_errors_os_reason_is_found_wherever_it_hides():
    ts = ValueError(
        'OUT_OF_RANGE: Error writing "a0/0": Failed writing: "/x/d/7a": Failed to write '
        "582410 bytes to file 14: File too large [os_error_code='27'] [source locations=...]"
    )
    assert storage.describe(ts) == "File too large (errno 27)"
    try:
        try:
            raise OSError(28, "No space left on device")
        except OSError as inner:
            raise RuntimeError("CANCELLED: the write was cancelled") from inner
    except RuntimeError as outer:
        assert storage.describe(outer) == "No space left on device (errno 28)"
    group = ExceptionGroup("writes", [RuntimeError("CANCELLED"), ValueError("os_error_code=27")])
    assert storage.describe(group) == f"{os.strerror(27)} (errno 27)"
    assert storage.describe(RuntimeError("first line\nsecond")) == "first line"


_HIDDEN_CAUSE = """
import resource, signal, sys
import jax.numpy as jnp
from navjax import storage
from navjax.training import checkpoint

class Cancelled:  # orbax reporting a sibling write's cancellation, not the full disk
    def save(self, path, state):
        raise RuntimeError("CANCELLED: the operation was cancelled")

storage.checkpointer = Cancelled
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, resource.RLIM_INFINITY))
try:
    checkpoint.save(sys.argv[1], 1, {"x": jnp.zeros(50_000)}, {})
except checkpoint.CheckpointWriteError as err:
    print(err)
"""


def test_a_write_error_that_hides_its_cause_is_named_by_a_probe(tmp_path):
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", _HIDDEN_CAUSE, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.stdout.strip().endswith(": File too large (errno 27)"), out.stdout + out.stderr
    assert not list(checkpoint.checkpoint_dir(tmp_path).iterdir())  # probe and torn save gone


_ABANDONED = """
import sys
sys.path.insert(0, sys.argv[1])
from orbax_like import write_fragment  # a module under a folder named orbax
from navjax import storage

held = []  # still referenced at exit, as orbax's event loop can hold them
try:
    with storage.contained():
        held.append(write_fragment())
        raise OSError(27, "File too large")
except OSError as err:
    print(err)
"""


def test_a_failed_writes_abandoned_coroutines_say_nothing_at_exit(tmp_path):
    import subprocess
    import sys

    (tmp_path / "orbax").mkdir()
    (tmp_path / "orbax" / "orbax_like.py").write_text("async def write_fragment():\n    pass\n")
    cmd = [sys.executable, "-c", _ABANDONED, str(tmp_path / "orbax")]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "[Errno 27] File too large", out
    assert out.stderr == "", out.stderr
    # Without the failure inside storage.contained, Python's warning is printed: the
    # test sees the case it is meant to see.
    plain = _ABANDONED.replace("with storage.contained():", "if True:")
    out = subprocess.run([*cmd[:2], plain, cmd[3]], capture_output=True, text=True, timeout=60)
    assert "was never awaited" in out.stderr, out


def test_the_lock_refuses_a_second_process_and_a_stale_one_is_taken_over(tmp_path):
    cfg = smoke(tmp_path, chunks=1)
    run = tmp_path / "smoke"
    run.mkdir()
    (run / "config.yaml").write_text(config.to_yaml(cfg))
    with training.RunLock(run):  # another open file: flock conflicts as with a process
        with pytest.raises(training.BadInput, match=f"in use by process {os.getpid()} since "):
            training.train(cfg, run_dir=run, resume=True, **quiet())
    # A lock file left by a process that died (its flock went with it).
    (run / training.LOCK_FILE).write_text(json.dumps({"pid": 999999999, "host": "h"}))
    warned = []
    training.train(cfg, run_dir=run, resume=True, warn=warned.append, **quiet())
    assert warned == [
        f"took over the lock of process 999999999 on {str(run)!r}, which is no longer running"
    ]


@pytest.mark.slow
def test_resume_extends_a_run_and_rewrites_its_metrics(tmp_path):
    cfg = smoke(tmp_path, chunks=2)
    assert train_lib.run(cfg, progress=False) == 0
    run = tmp_path / "smoke"
    # Records past the checkpoint resumed from are dropped, not duplicated.
    with (run / "metrics.jsonl").open("a") as f:
        f.write(json.dumps({"chunk": 3}) + "\n")
    text = (run / "config.yaml").read_text()
    (run / "config.yaml").write_text(text.replace("total_env_steps: 800", "total_env_steps: 1600"))
    assert train_lib.main(["--resume", str(run), "--no-progress"]) == 0
    assert [r["chunk"] for r in records(run)] == [1, 2, 3, 4]


def test_resume_before_the_first_checkpoint_starts_over(tmp_path):
    cfg = smoke(tmp_path, chunks=1)
    run = tmp_path / "smoke"
    run.mkdir()
    (run / "config.yaml").write_text(config.to_yaml(cfg))
    said = []
    training.train(cfg, run_dir=run, resume=True, progress=False, say=said.append)
    assert any("starting from the beginning" in m for m in said)
    assert [r["chunk"] for r in records(run)] == [1]


@pytest.mark.slow
def test_several_seeds_in_one_run(reference, tmp_path):
    result = training.train(smoke(tmp_path), seeds=[0, 1], **quiet())
    run = result.run_dir
    assert json.loads((run / "run.json").read_text()) == {"seeds": [0, 1]}
    # Seed 0 of the two-seed program is the one-seed run up to float rounding (XLA
    # batches the two seeds' matmuls together), which training then grows: on a 2-core
    # AMD EPYC every parameter stayed within 1e-4 at XLA's default kernel emitters, an
    # eighth of one layer's reached 1.5e-4 with the tests' older ones; on an Intel Xeon
    # with AVX-512, 3% of one layer's drifted up to 8.5e-4; at level 1 with the episode
    # pool, one layer's reached 1.7e-3, its mean 1.3e-4 (AMD EPYC). Seeds mixed up would
    # differ by the parameters' own size (about 0.1).
    a, b = training.seed_state(result.state, 0), training.seed_state(reference.state, 0)
    for x, y in zip(jax.tree.leaves(a.agent.actor), jax.tree.leaves(b.agent.actor), strict=True):
        diff = np.abs(np.asarray(x) - np.asarray(y))
        assert diff.max() < 3e-3 and diff.mean() < 1e-3, (diff.max(), diff.mean())
    assert [r["chunk"] for r in records(run / "seed1")] == list(range(1, CHUNKS + 1))
    for k in (0, 1):
        assert config.load(run / f"seed{k}" / "config.yaml").seed == k
        s = json.loads((run / f"seed{k}" / "summary.json").read_text())
        assert s["seed"] == k and s["seeds_in_program"] == 2
    a, b = (jax.tree.leaves(navjax.load_policy(run / f"seed{k}").params)[0] for k in (0, 1))
    assert not np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow
def test_divergence_stops_at_its_chunk_and_keeps_the_last_finite_checkpoint(tmp_path, capsys):
    # No updates in chunk 1 (env steps 8-400), absurd learning rates after.
    args = [
        "--config",
        str(CONFIGS / "smoke.yaml"),
        "--no-progress",
        f"run_dir={tmp_path}",
        "train.checkpoint_every=1",
        "train.learning_starts=401",
        "agent.actor_lr=1e12",
        "agent.critic_lr=1e12",
    ]
    assert train_lib.main(args) == 3
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert err.startswith("error: non-finite ") and " in chunk 2 (by env step " in err
    assert "the last complete checkpoint is chunk 1" in err
    run = tmp_path / "smoke"
    assert checkpoint.steps(run) == [1]
    assert [r["chunk"] for r in records(run)] == [1]
    assert not (run / "policy").exists() and not (run / "summary.json").exists()
    state = final_state(run)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(state) if x.dtype.kind == "f")


def test_save_policy_and_load_policy_refuse_non_finite_actors(reference, tmp_path):
    import orbax.checkpoint as ocp

    from navjax.policy import save_policy

    policy = navjax.load_policy(reference.run_dir)
    bad = jax.tree.map(lambda x: np.asarray(x).copy() * np.nan, policy.params)
    cfg = config.load(reference.run_dir / "config.yaml")
    with pytest.raises(navjax.PolicyError, match="NaN or infinite"):
        save_policy(tmp_path / "p", cfg, bad)
    assert not (tmp_path / "p").exists()
    # Written behind navjax's back, it is refused when loaded.
    save_policy(tmp_path / "q", cfg, policy.params)
    shutil.rmtree(tmp_path / "q" / "actor")
    ocp.Checkpointer(ocp.StandardCheckpointHandler()).save(tmp_path / "q" / "actor", bad)
    with pytest.raises(navjax.PolicyError, match="non-finite actor"):
        navjax.load_policy(tmp_path / "q")


def test_heldout_evaluation_is_logged_and_is_the_policys_own(tmp_path):
    """Every third chunk and at the end, the deterministic policy flies the same
    held-out episodes; the last record's figures are the exported policy's on them."""
    from navjax.evaluate import eval_key, evaluate

    cfg = smoke(tmp_path, "train.heldout_every=3", "train.heldout_episodes=10", chunks=4)
    result = training.train(cfg, **quiet())
    recs = result.records[0]
    assert ["heldout_Rs" in r for r in recs] == [False, False, True, True]
    for r in recs[2:]:
        assert r["heldout_Rs"] + r["heldout_Rc"] + r["heldout_Rl"] == pytest.approx(100)
        assert r["heldout_time_s"] > 0 and r["heldout_at_s"] >= r["time_s"]
    again = evaluate(
        navjax.load_policy(result.run_dir),
        "train",
        eval_key(cfg.train.heldout_seed),
        10,
        **config.env_overrides(cfg),
    )
    assert recs[-1]["heldout_Rs"] == again["Rs"]["value"]
    assert recs[-1]["heldout_Rc"] == again["Rc"]["value"]
    summary = result.summaries[0]
    assert summary["stopped_by"] == "steps" and summary["heldout"]["episodes"] == 10
    assert summary["heldout"]["Rs"] == recs[-1]["heldout_Rs"]
    assert [r["chunk"] for r in records(result.run_dir)] == [1, 2, 3, 4]


@pytest.mark.slow
def test_a_mix_is_evaluated_on_episodes_of_the_mix(tmp_path):
    """train.eval_scenario: mix draws the held-out and final episodes from the training
    mix itself (the structured families' layouts included)."""
    from navjax.evaluate import eval_key, evaluate
    from navjax.spec import resolve

    cfg = smoke(tmp_path, "train.heldout_every=2", "train.heldout_episodes=10", chunks=2)
    mix = [{"scenario": "wall-clutter", "weight": 1.0}, {"scenario": "train", "weight": 1.0,
           "num_cylinders": 8, "num_boxes": 8}]  # fmt: skip
    cfg = dataclasses.replace(
        cfg,
        env=dataclasses.replace(cfg.env, mix=mix, params={}),
        train=dataclasses.replace(cfg.train, eval_scenario="mix"),
    )
    result = training.train(cfg, **quiet())
    summary = result.summaries[0]
    assert summary["eval"]["scenario"] == "mix" and summary["eval"]["episodes"] == 10
    spec = resolve(cfg)
    again = evaluate(
        navjax.load_policy(result.run_dir),
        spec.params.replace(episode=0.0),
        eval_key(cfg.train.heldout_seed),
        10,
    )
    assert result.records[0][-1]["heldout_Rs"] == again["Rs"]["value"]


@pytest.mark.slow
def test_target_success_and_time_budget_stop_the_run(tmp_path, monkeypatch):
    # Stand-in evaluations: the held-out Rs climbs 40 points a chunk, and the confirming
    # one on fresh episodes says 70% the first time and 90% the second. The stop is the
    # runner's: at the first chunk where both reach the target.
    held, confirmations = [], iter([70.0, 90.0])

    def evaluation(cfg, trainer, rs, confirm=False):
        if confirm:
            rate, prefix = next(confirmations), "confirm"
        else:
            held.append(1)
            rate, prefix = min(100.0, 40.0 * len(held)), "heldout"
        values = {"Rs": rate, "Rc": 0.0, "Rl": 100 - rate, "time_s": 0.1}
        out = {f"{prefix}_{k}": v for k, v in values.items()}
        if confirm:  # the full result, which the final evaluation reuses at the stop
            full = {n: {"value": values[n], "ci95": [0.0, 100.0]} for n in ("Rs", "Rc", "Rl")}
            out["_result"] = {**full, "episodes": 20, "stand_in": len(held)}
        return [out]

    monkeypatch.setattr(training.evaluations, "heldout", evaluation)
    cfg = smoke(tmp_path, "name=target", "train.heldout_every=1", "train.target_success=80")
    result = training.train(cfg, **quiet())
    recs = result.records[0]
    assert [r["chunk"] for r in recs] == [1, 2, 3]
    assert "confirm_Rs" not in recs[0] and [r["confirm_Rs"] for r in recs[1:]] == [70.0, 90.0]
    summary = result.summaries[0]
    assert summary["stopped_by"] == "target_success" and summary["chunks"] == 3
    assert summary["heldout"]["seconds_to"]["90"] == recs[2]["heldout_at_s"]
    assert [c["chunk"] for c in summary["heldout"]["confirmations"]] == [2, 3]
    # The final evaluation is the confirmation of chunk 3: the same policy and episodes.
    assert summary["eval"]["stand_in"] == 3 and summary["eval"]["Rs"]["value"] == 90.0
    assert summary["eval_from_confirmation"]
    assert not any("_result" in r for r in recs)
    assert checkpoint.steps(result.run_dir)[-1] == 3 and navjax.load_policy(result.run_dir)
    # A resume of it has nothing left to do.
    again = training.train(cfg, run_dir=result.run_dir, resume=True, **quiet())
    assert len(again.records[0]) == 3 and len(held) == 3
    budget = training.train(smoke(tmp_path, "name=budget", "train.time_budget_s=1e-6"), **quiet())
    assert len(budget.records[0]) == 1 and budget.summaries[0]["stopped_by"] == "time_budget"


@pytest.mark.parametrize(
    "args,match",
    [
        (["agent.batchsize=3"], "agent.batchsize"),
        (["agent.batch_size=x"], "agent.batch_size"),
        (["agent.buffer_size=-1"], "agent.buffer_size=-1 must be >= 1"),
        (["agent.batch_size=9000"], "agent.batch_size=9000 exceeds agent.buffer_size=4096"),
        (["env.num_envs=0"], "env.num_envs=0 must be >= 1"),
        (["env.reward_schedule=nope"], "env.reward_schedule='nope' must be one of"),
        (["--seeds", "0"], "--seeds=0 must be >= 1"),
        (["train.target_success=95"], "train.target_success=95.0 needs train.heldout_every > 0"),
        (
            ["train.heldout_every=2", "train.target_success=150"],
            "train.target_success=150.0 must be a percentage in [0, 100]",
        ),
        (["--config", "missing.yaml"], "does not exist"),
        (["train.devices=3"], "env.num_envs=8 must divide by the 3 devices of train.devices"),
        (["train.devices=-1"], "train.devices=-1 must be >= 0"),
        (
            ["train.devices=64", "env.num_envs=64", "agent.batch_size=64"],
            "train.devices=64 exceeds the",
        ),
    ],
)
def test_bad_configs_exit_cleanly_and_write_nothing(tmp_path, capsys, args, match):
    if "--config" not in args:
        args = ["--config", str(CONFIGS / "smoke.yaml"), f"run_dir={tmp_path}", *args]
    assert train_lib.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and match in err and "\n" not in err
    assert list(tmp_path.iterdir()) == []


def test_resume_errors(tmp_path, capsys):
    assert train_lib.main(["--resume", str(tmp_path / "nothing")]) == 2
    assert "no config.yaml" in capsys.readouterr().err
    assert train_lib.main(["--resume", str(tmp_path), "seed=3"]) == 2
    assert train_lib.main(["--resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("error: ") == 2 and "Traceback" not in err


@pytest.mark.slow
def test_init_from_starts_from_another_runs_learner_on_the_mjx_quadrotor(reference, tmp_path):
    """A run that starts from the reference's learner, on the rigid-body backend; with
    no updates its learner and its reward schedule's episode counter are the reference's
    (fresh environments and buffer), and a resume before its first checkpoint starts
    from that learner again."""
    cfg = smoke(
        tmp_path,
        "env.dynamics=mjx",
        "train.updates_per_iter=0",
        "train.eval_episodes=0",
        chunks=1,
    )
    said = []
    result = training.train(cfg, init_from=reference.run_dir, progress=False, say=said.append)
    source = final_state(reference.run_dir)
    leaves_equal(result.state.agent, source.agent)
    e0 = float(np.asarray(source.episode)[0])
    assert float(np.asarray(result.state.episode)[0]) >= e0 > 0
    assert result.records[0][-1]["env_steps"] == 400  # its own steps, counted from 0
    assert result.state.env_state.body.shape[-1] == 13
    run = json.loads((result.run_dir / "run.json").read_text())
    assert run == {"seeds": [0], "init_from": str(reference.run_dir.absolute())}
    assert any(m.startswith(f"learner from {reference.run_dir}") for m in said)
    policy = navjax.load_policy(result.run_dir)
    leaves_equal(policy.params, navjax.load_policy(reference.run_dir).params)
    # Interrupted before its first checkpoint: the resume starts from that learner again.
    again = tmp_path / "again"
    again.mkdir()
    for name in ("config.yaml", "run.json"):
        shutil.copy(result.run_dir / name, again / name)
    said.clear()
    resumed = training.train(cfg, run_dir=again, resume=True, progress=False, say=said.append)
    leaves_equal(resumed.state.agent, source.agent)
    assert any(m.startswith("learner from") for m in said)


def test_init_from_a_learner_that_does_not_fit_writes_nothing(reference, tmp_path, capsys):
    src = str(reference.run_dir)
    base = ["--config", str(CONFIGS / "smoke.yaml"), f"run_dir={tmp_path}"]
    assert train_lib.main(["--init-from", src, *base, "agent.hidden=[16,16]"]) == 2
    err = capsys.readouterr().err.strip()
    assert "its learner does not fit this config" in err and "\n" not in err
    assert train_lib.main(["--init-from", src + "/policy", *base]) == 2
    assert "holds no checkpoints" in capsys.readouterr().err
    assert train_lib.main(["--init-from", str(tmp_path / "nothing")]) == 2
    assert "no config.yaml in it" in capsys.readouterr().err
    assert train_lib.main(["--init-from", src, "--resume", src]) == 2
    assert "--resume takes the run's own config" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
