"""The host-side run loop: one runner for every training run.

`train` owns a run folder from its first file to its summary: it locks the folder,
writes the config, runs the compiled training program chunk by chunk, passes each
chunk's records to the sinks (metrics JSONL, TensorBoard, the progress bar, or any
the caller adds, in the manner of Brax's ``progress_fn``), checkpoints the whole state,
stops on the first non-finite loss or parameter, exports the policies, evaluates them
on fresh episodes from `navjax.evaluate.eval_key` and writes the summaries.

A run trains one or several seeds in one program (``jax.vmap`` of the training
chunk): a single run is the one-seed case of that program, not a second code path.

    runs/<name>/                one seed             several seeds
      config.yaml, run.json     the config, the seeds
      .lock                     the process that holds the folder
      checkpoints/<chunk>/      the state of every seed (see navjax.checkpoint)
      metrics.jsonl, tb/        per chunk            seed<k>/metrics.jsonl, seed<k>/tb/
      policy/                   the actor            seed<k>/policy/
      summary.json              final evaluation     seed<k>/summary.json

Every failure whose cause lies outside the code ends as a `RunError` whose message is
one line: a folder in use by another process, a checkpoint of another config, no usable
checkpoint, a full disk or an unwritable folder, a run that diverged. What was written
before stays as it was: a resume continues from the last complete checkpoint, bit for
bit.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import json
import math
import os
import socket
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from navjax import ahead as ahead_lib
from navjax import checkpoint
from navjax import config as config_lib
from navjax.train import COUNTS, Trainer, make_train
from navjax.xla import counted, watch_lowerings

watch_lowerings()

RUN_FILE = "run.json"
LOCK_FILE = ".lock"
KEEP_CHECKPOINTS = 2


# Errors ------------------------------------------------------------------------------


class RunError(RuntimeError):
    """A run that cannot start or go on; the message is one line, ``exit_code`` the
    command's exit status."""

    exit_code = 1


class BadInput(RunError):
    """A folder in use, a checkpoint of another run, no usable checkpoint."""

    exit_code = 2


class Diverged(RunError):
    """A loss, the temperature or a parameter became NaN or infinite."""

    exit_code = 3


class WriteFailed(RunError):
    """The run folder could not be written (full disk, unwritable folder, ...)."""

    exit_code = 4


class Interrupted(RunError):
    """Ctrl-C (SIGINT): the run was checkpointed where possible."""

    exit_code = 130


# The run folder ----------------------------------------------------------------------


def _write_text(path: Path, text: str) -> None:
    """Write a file atomically (a temporary file, then a rename); WriteFailed on error."""
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text)
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise WriteFailed(f"cannot write {str(path)!r}: {checkpoint.describe(err)}") from None


def _write_json(path: Path, obj: Any) -> None:
    _write_text(path, json.dumps(obj, indent=2) + "\n")


def new_run_dir(root: str | Path, name: str) -> Path:
    """Create ``root/name``, or ``name-1``, ``name-2``, ... if taken (atomic mkdir)."""
    root = Path(root)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise WriteFailed(f"cannot create {str(root)!r}: {checkpoint.describe(err)}") from None
    for k in range(100_000):
        path = root / (name if k == 0 else f"{name}-{k}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
        except OSError as err:
            raise WriteFailed(f"cannot create {str(path)!r}: {checkpoint.describe(err)}") from None
    raise WriteFailed(f"no free run folder name for {name!r} in {str(root)!r}")


def read_seeds(run_dir: Path, cfg: config_lib.Config) -> list[int]:
    """The seeds a run folder trains (``run.json``; the config's seed if absent)."""
    path = run_dir / RUN_FILE
    if not path.is_file():
        return [cfg.seed]
    try:
        seeds = json.loads(path.read_text())["seeds"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise BadInput(f"{str(path)!r} cannot be read ({checkpoint.describe(err)})") from None
    if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) for s in seeds)):
        raise BadInput(f"{str(path)!r}: 'seeds' must be a non-empty list of integers")
    return seeds


def read_init_from(run_dir: Path) -> str | None:
    """The run folder a run's learner started from (``run.json``), or None."""
    try:
        value = json.loads((run_dir / RUN_FILE).read_text()).get("init_from")
    except (OSError, ValueError, AttributeError):
        return None
    return value if isinstance(value, str) else None


def learner_from(source: str | Path, rs: Any, n_seeds: int, say, warn) -> dict:
    """The learner (networks, optimiser states, temperature) and the episode counter E
    of the newest usable checkpoint of run folder ``source``, as ``{"agent", "episode"}``
    fields of a training state like ``rs`` (which may be abstract): a run that goes on
    from another's learner, with fresh environments and an empty replay buffer, and the
    reward schedule where the other left it. A source that trained one seed starts every
    seed; one of several seeds starts as many."""
    src = Path(source)
    where = f"--init-from {str(src)!r}"
    if not src.is_dir():
        raise BadInput(f"{where}: no such run folder")
    if not checkpoint.steps(src):
        raise BadInput(
            f"{where}: it holds no checkpoints (a run folder that training wrote has them; "
            "a policy folder holds only the actor)"
        )
    part = {
        "agent": jax.eval_shape(lambda a: a, rs.agent),
        "episode": jax.eval_shape(lambda e: e, rs.episode),
    }
    try:
        restored = checkpoint.restore_part(src, part, on_skip=warn)
    except checkpoint.CheckpointMismatch as err:
        raise BadInput(f"{where}: its learner does not fit this config: {err}") from None
    except checkpoint.CheckpointError as err:
        raise BadInput(f"{where}: {err}") from None
    agent, episode = restored.state["agent"], restored.state["episode"]
    have = int(episode.shape[0])
    if have not in (1, n_seeds):
        raise BadInput(
            f"{where}: it trained {have} seeds together, this run {n_seeds}: "
            f"train 1 or {have} seeds"
        )
    if have != n_seeds:
        agent, episode = jax.tree.map(
            lambda x: jnp.broadcast_to(x, (n_seeds, *x.shape[1:])), (agent, episode)
        )
    say(
        f"learner from {src} (checkpoint {restored.step}; reward schedule at episode "
        f"{float(np.asarray(episode).max()):,.0f})"
    )
    return {"agent": agent, "episode": episode}


class RunLock:
    """An exclusive lock on a run folder, held by one process at a time.

    ``flock`` on ``<run>/.lock``: the kernel releases it when its process ends, however it
    ends, so a lock left by a killed process is free for the next one, which reports
    that it took it over. The file records the holder (pid, host, start time) for the
    message another process gets.
    """

    def __init__(self, run_dir: str | Path):
        self.path = Path(run_dir) / LOCK_FILE
        self._fd: int | None = None
        self.took_over: dict | None = None

    def _holder(self, fd: int) -> dict | None:
        try:
            data = os.pread(fd, 4096, 0)
            return json.loads(data) if data.strip() else None
        except (OSError, ValueError):
            return None

    def acquire(self) -> RunLock:
        import fcntl

        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise WriteFailed(
                f"cannot create the lock {str(self.path)!r}: {checkpoint.describe(err)}"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = self._holder(fd) or {}
            os.close(fd)
            who = f"process {holder.get('pid', '?')}"
            if holder.get("host") and holder["host"] != socket.gethostname():
                who += f" on {holder['host']}"
            since = f" since {holder['started']}" if holder.get("started") else ""
            raise BadInput(
                f"run folder {str(self.path.parent)!r} is in use by {who}{since}; wait for "
                "it to end or stop it"
            ) from None
        self.took_over = self._holder(fd)
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(info).encode(), 0)
        except OSError as err:
            os.close(fd)
            raise WriteFailed(
                f"cannot write the lock {str(self.path)!r}: {checkpoint.describe(err)}"
            ) from None
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)  # an empty lock file: released in good order
        except OSError:
            pass
        os.close(self._fd)  # closing the descriptor drops the flock
        self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


# What sinks see ----------------------------------------------------------------------


@dataclasses.dataclass
class RunInfo:
    """The run as sinks see it. ``records[i]`` are seed i's chunk records so far (those
    of the checkpoint a resume continues from, then one more per chunk)."""

    run_dir: Path
    cfg: config_lib.Config
    seeds: list[int]
    num_chunks: int
    steps_per_chunk: int
    start_chunk: int
    records: list[list[dict]]

    def seed_dir(self, i: int) -> Path:
        """Where seed i's metrics, policy and summary go."""
        return seed_dir(self.run_dir, self.seeds, i)


def seed_dir(run_dir: Path, seeds: Sequence[int], i: int) -> Path:
    return Path(run_dir) if len(seeds) == 1 else Path(run_dir) / f"seed{seeds[i]}"


class Sink:
    """Receives a run's records. Override what you need; the runner calls ``open`` once
    before the first chunk of this process, ``chunk`` after every chunk with one record
    per seed, and ``close`` at the end, also after a failure. An OSError from a sink
    stops the run as a write failure."""

    def open(self, run: RunInfo) -> None:
        pass

    def chunk(self, run: RunInfo, records: list[dict]) -> None:
        pass

    def close(self, run: RunInfo) -> None:
        pass


class JsonlSink(Sink):
    """``metrics.jsonl``: one JSON record per chunk and seed. On a resume the file is
    first rewritten (atomically) to hold exactly the records of the checkpoint."""

    def __init__(self):
        self._files: list = []

    def open(self, run: RunInfo) -> None:
        for i, recs in enumerate(run.records):
            path = run.seed_dir(i) / "metrics.jsonl"
            _write_text(path, "".join(json.dumps(r) + "\n" for r in recs))
            self._files.append(path.open("a"))

    def chunk(self, run: RunInfo, records: list[dict]) -> None:
        for f, r in zip(self._files, records, strict=True):
            f.write(json.dumps(r) + "\n")
            f.flush()

    def close(self, run: RunInfo) -> None:
        for f in self._files:
            try:
                f.close()
            except OSError:
                pass
        self._files = []


class TensorBoardSink(Sink):
    """TensorBoard scalars in ``tb/``, against env steps, written synchronously (no
    writer thread, so a full disk is an error here, not a traceback in a thread). A
    resume writes a fresh event file with the checkpoint's records and removes the old
    ones, so that nothing past the checkpoint is shown twice."""

    def __init__(self):
        self._writers: list = []

    @staticmethod
    def _write(writer, record: dict) -> None:
        tb = _tensorboardx()

        for name, value in record.items():
            if isinstance(value, (int, float)) and name != "chunk":
                writer.write_event(
                    tb.Event(
                        wall_time=time.time(),
                        step=int(record["env_steps"]),
                        summary=tb.scalar(name, float(value)),
                    )
                )

    def open(self, run: RunInfo) -> None:
        EventsWriter = _tensorboardx().EventsWriter

        for i, recs in enumerate(run.records):
            folder = run.seed_dir(i) / "tb"
            old = list(folder.glob("events.out.tfevents.*")) if folder.is_dir() else []
            folder.mkdir(parents=True, exist_ok=True)
            writer = EventsWriter(str(folder / "events"), f".{os.getpid()}")
            for r in recs:
                self._write(writer, r)
            writer.flush()
            for path in old:
                path.unlink(missing_ok=True)
            self._writers.append(writer)

    def chunk(self, run: RunInfo, records: list[dict]) -> None:
        for w, r in zip(self._writers, records, strict=True):
            self._write(w, r)
            w.flush()

    def close(self, run: RunInfo) -> None:
        for w in self._writers:
            try:
                w.close()
            except OSError:
                pass
        self._writers = []


@functools.cache
def _tensorboardx():
    """The parts of tensorboardX the TensorBoard sink uses. tensorboardX imports PyTorch
    where it is installed, for functions this sink never calls (2-5 s on a 2-core CPU):
    the import is kept from it unless PyTorch is loaded already."""
    import types

    blocked = "torch" not in sys.modules
    if blocked:
        sys.modules["torch"] = None  # "import torch" raises ImportError meanwhile
    try:
        from tensorboardX.event_file_writer import EventsWriter
        from tensorboardX.proto.event_pb2 import Event
        from tensorboardX.summary import scalar
    finally:
        if blocked:
            del sys.modules["torch"]
    return types.SimpleNamespace(EventsWriter=EventsWriter, Event=Event, scalar=scalar)


class ProgressBar(Sink):
    """A tqdm bar over env steps with the episodes and the recent success of each seed."""

    def __init__(self, desc: str | None = None):
        self.desc = desc
        self._bar = None
        self._heldout = None  # the latest held-out Rs of each seed, as shown

    def open(self, run: RunInfo) -> None:
        from tqdm import tqdm

        self._bar = tqdm(
            total=run.num_chunks * run.steps_per_chunk,
            initial=run.start_chunk * run.steps_per_chunk,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
            desc=self.desc,
        )

    def chunk(self, run: RunInfo, records: list[dict]) -> None:
        rates = [r["recent_success_rate"] for r in records]
        first = records[0]
        if any("heldout_Rs" in r for r in records):
            self._heldout = " ".join(f"{r['heldout_Rs']:.0f}%" for r in records)
        extra = {"heldout": self._heldout} if self._heldout else {}
        self._bar.update(run.steps_per_chunk)
        self._bar.set_postfix(
            episodes=first["episodes"],
            success=" ".join("-" if x is None else f"{100 * x:.0f}%" for x in rates),
            ret=f"{first['episode_return']:.0f}" if first["episode_return"] is not None else "-",
            sps=f"{first['env_steps_per_s']:.0f}",
            **extra,
        )

    def close(self, run: RunInfo) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def default_sinks(progress: bool = True) -> list[Sink]:
    """Metrics JSONL and TensorBoard, and the progress bar unless ``progress`` is off."""
    sinks: list[Sink] = [JsonlSink(), TensorBoardSink()]
    if progress:
        sinks.append(ProgressBar())
    return sinks


# Chunk records -----------------------------------------------------------------------


def summarise_chunk(raw: dict, chunk_index: int, seconds: float, recent) -> dict:
    """One metrics record from a chunk's raw sums (one seed's); ``recent`` collects
    (episodes, successes) of the chunks so far, for the success rate over the last
    >= 200 episodes."""
    m = {k: float(np.asarray(v)) for k, v in raw.items() if k != "first_nonfinite"}
    n = m["episodes"]
    out = {
        "chunk": chunk_index,
        "env_steps": int(m.pop("env_steps")),
        "episodes": int(m.pop("episode")),
        "time_s": seconds,
        "episodes_in_chunk": int(n),
        "success_rate": m["successes"] / n if n else None,
        "collision_rate": m["collisions"] / n if n else None,
        "timeout_rate": m["timeouts"] / n if n else None,
        "episode_return": m["return_sum"] / n if n else None,
        "episode_length": m["length_sum"] / n if n else None,
    }
    recent.append((n, m["successes"]))
    window = [0, 0]
    for e, s in reversed(recent):
        window[0] += e
        window[1] += s
        if window[0] >= 200:
            break
    out["recent_success_rate"] = window[1] / window[0] if window[0] else None
    for k in COUNTS:
        m.pop(k)
    out.update(m)
    return out


def _recent_from(records: list[dict]) -> deque:
    recent: deque = deque(maxlen=64)
    for r in records:
        n = r["episodes_in_chunk"]
        recent.append((n, round((r["success_rate"] or 0.0) * n)))
    return recent


def first_nonfinite(first: dict, iters: int, num_envs: int, end_env_steps: int):
    """(quantity, env step) of the earliest NaN or infinity a chunk's summary reports,
    or None. ``first`` maps a quantity to the chunk iteration where it first appeared
    (-1: never)."""
    found = [(int(i), name) for name, i in first.items() if int(i) >= 0]
    if not found:
        return None
    i, name = min(found)
    return name, end_env_steps - (iters - 1 - i) * num_envs


# Compiled programs -------------------------------------------------------------------

_PROGRAMS: collections.OrderedDict = collections.OrderedDict()
_MAX_PROGRAMS = 8
# Each program's compilations ahead (`navjax.ahead`), by argument signature.
_AHEAD: dict[int, dict] = {}

# The init runs once per run: XLA's optimisation level 1 compiles it in about two
# thirds of the time of the default level 3 and gives the same state bit for bit
# (tests/test_runner.py checks it); the chunk keeps level 3, which it needs to run fast
# and which decides its floats.
INIT_COMPILER_OPTIONS = {"xla_backend_optimization_level": 1}


def programs(cfg: config_lib.Config) -> tuple[Trainer, Callable, Callable]:
    """The trainer and the jitted (vmapped-over-seeds) ``init`` and ``chunk`` of a
    config. Configs with the same `navjax.config.program_identity` share them, so a
    process compiles a program once however many runs it makes of it."""
    key = json.dumps(config_lib.program_identity(cfg), sort_keys=True)
    if key in _PROGRAMS:
        _PROGRAMS.move_to_end(key)
        return _PROGRAMS[key]
    trainer = make_train(cfg)
    init = jax.jit(
        counted("train.init")(over_seeds(lambda s: trainer.init(jax.random.key(s)))),
        compiler_options=INIT_COMPILER_OPTIONS,
    )
    chunk = jax.jit(counted("train.chunk")(over_seeds(trainer.chunk)), donate_argnums=0)
    _PROGRAMS[key] = (trainer, init, chunk)
    while len(_PROGRAMS) > _MAX_PROGRAMS:
        _, (_, *jitted) = _PROGRAMS.popitem(last=False)
        for f in jitted:
            _AHEAD.pop(id(f), None)
    return _PROGRAMS[key]


def over_seeds(fn: Callable) -> Callable:
    """``fn`` over a leading axis of seeds: vmapped, or for a single seed called on its
    slice (the vmap of one seed takes twice as long to trace and compiles a larger
    program; its floats differ in the last bits, as they do with the number of seeds)."""
    batched = jax.vmap(fn)

    def run(x):
        if jax.tree.leaves(x)[0].shape[0] > 1:
            return batched(x)
        return jax.tree.map(lambda y: y[None], fn(jax.tree.map(lambda y: y[0], x)))

    return run


def compiled_ahead(jitted, *args) -> ahead_lib.Ahead:
    """``jitted`` (one of `programs`' functions) compiling for ``args`` in a thread, or
    compiled already: once per process for each argument signature."""
    known = _AHEAD.setdefault(id(jitted), {})
    sig = ahead_lib.signature(*args)
    if sig not in known:
        known[sig] = ahead_lib.compile_ahead(jitted, *args)
    return known[sig]


def _home(trainer: Trainer | None = None) -> jax.sharding.Sharding:
    """Where a run's training state lives: the default device, committed, or split
    over the trainer's devices when it trains data parallel."""
    split = trainer.sharding() if trainer is not None else None
    if split is not None:
        return split
    device = jax.config.jax_default_device or jax.devices()[0]
    if isinstance(device, str):  # a platform name
        device = jax.devices(device)[0]
    return jax.sharding.SingleDeviceSharding(device)


def num_chunks(cfg: config_lib.Config) -> int:
    iters = math.ceil(cfg.train.total_env_steps / cfg.env.num_envs)
    return math.ceil(iters / cfg.train.iters_per_chunk)


def seed_state(state: Any, i: int) -> Any:
    """Seed i's slice of a vmapped training state."""
    return jax.tree.map(lambda x: x[i], state)


# The runner --------------------------------------------------------------------------


@dataclasses.dataclass
class RunResult:
    run_dir: Path
    seeds: list[int]
    state: Any  # the final training state, vmapped over seeds
    records: list[list[dict]]
    summaries: list[dict]


def _say(msg: str) -> None:
    print(msg, flush=True)


def _warn(msg: str) -> None:
    print(f"warning: {msg}", file=sys.stderr, flush=True)


def train(
    cfg: config_lib.Config,
    *,
    seeds: Sequence[int] | None = None,
    run_dir: str | Path | None = None,
    resume: bool = False,
    sinks: Sequence[Sink] | None = None,
    progress: bool = True,
    say: Callable[[str], None] = _say,
    warn: Callable[[str], None] = _warn,
    init_from: str | Path | None = None,
) -> RunResult:
    """Train ``cfg`` in a run folder, or continue the one at ``run_dir`` (``resume``).

    seeds: the seeds trained together in one program (default: the config's seed; on
      a resume, those the folder records).
    run_dir: the folder; by default a new ``<cfg.run_dir>/<cfg.name>`` (``-1``, ``-2``,
      ... if taken). A new run needs a folder that does not exist or is empty.
    sinks: what receives the records (default `default_sinks`).
    say, warn: one-line messages (stdout and stderr by default).
    init_from: a run folder whose learner (and reward-schedule episode counter) the run
      starts from instead of a fresh one (`learner_from`); a resume before the first
      checkpoint starts from it again.

    Raises `RunError` (one line; see its subclasses) and returns a `RunResult`.
    """
    config_lib.validate(cfg)
    try:  # the devices a run spreads over are known only here
        config_lib.resolve_devices(cfg)
    except config_lib.ConfigError as err:
        raise BadInput(str(err)) from None
    if seeds is not None:
        seeds = [int(s) for s in seeds]
        if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
            raise ValueError(f"seeds={seeds} must be distinct non-negative integers")
    start = None
    if init_from is not None and not resume:
        # Before the run folder is made: a source that does not fit leaves nothing behind.
        _, init, _ = programs(cfg)
        n = 1 if seeds is None else len(seeds)
        abstract = jax.eval_shape(init, jnp.asarray(seeds or [cfg.seed]))
        start = learner_from(init_from, abstract, n, say, warn)
    if resume:
        if run_dir is None:
            raise ValueError("resume needs the run_dir to continue")
        run_dir = Path(run_dir)
        if not (run_dir / "config.yaml").is_file():
            raise BadInput(f"{str(run_dir)!r} is not a run folder: no config.yaml in it")
    elif run_dir is None:
        run_dir = new_run_dir(cfg.run_dir, cfg.name)
    else:
        run_dir = Path(run_dir)
        if run_dir.exists() and any(run_dir.iterdir()):
            raise BadInput(f"{str(run_dir)!r} is not empty: resume it or choose another folder")
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise WriteFailed(
                f"cannot create {str(run_dir)!r}: {checkpoint.describe(err)}"
            ) from None

    lock = RunLock(run_dir).acquire()
    try:
        if lock.took_over and lock.took_over.get("pid") not in (None, os.getpid()):
            warn(
                f"took over the lock of process {lock.took_over['pid']} on {str(run_dir)!r}, "
                "which is no longer running"
            )
        return _run(cfg, run_dir, seeds, resume, sinks, progress, say, warn, init_from, start)
    except KeyboardInterrupt:  # outside the chunk loop: starting, exporting, evaluating
        latest = checkpoint.latest_step(run_dir)
        where = "no checkpoint was written yet" if latest is None else _last_good(run_dir, latest)
        raise Interrupted(f"interrupted; {where}") from None
    finally:
        lock.release()


def _run(
    cfg, run_dir: Path, seeds, resume, sinks, progress, say, warn, init_from, start
) -> RunResult:
    if resume:
        seeds = read_seeds(run_dir, cfg)
        init_from = read_init_from(run_dir)
    else:
        seeds = [cfg.seed] if seeds is None else seeds
        _write_text(run_dir / "config.yaml", config_lib.to_yaml(cfg))
        origin = {} if init_from is None else {"init_from": str(Path(init_from).absolute())}
        _write_json(run_dir / RUN_FILE, {"seeds": seeds, **origin})
        if len(seeds) > 1:
            for i, s in enumerate(seeds):
                seed_cfg = dataclasses.replace(cfg, seed=s)
                _write_text(
                    seed_dir(run_dir, seeds, i) / "config.yaml", config_lib.to_yaml(seed_cfg)
                )

    trainer, init, chunk = programs(cfg)
    total = num_chunks(cfg)
    iters, n_envs = cfg.train.iters_per_chunk, cfg.env.num_envs
    per_chunk = n_envs * iters
    seeds_array = jnp.asarray(seeds)
    identity = {"config": config_lib.program_identity(cfg), "seeds": seeds}
    s_label = f"{len(seeds)} seeds" if len(seeds) > 1 else f"seed {seeds[0]}"
    say(
        f"run: {run_dir}  ({cfg.agent.algo}, {cfg.env.state_space} state, "
        f"{cfg.env.reward_schedule} reward, {n_envs} envs, {s_label}, "
        f"{total} chunks of {iters} iterations)"
    )

    t_start = time.perf_counter()
    prior = 0.0
    done = 0
    records: list[list[dict]] = [[] for _ in seeds]
    rs = None
    home = _home(trainer)
    shapes = jax.eval_shape(init, seeds_array)
    stored = resume and bool(checkpoint.steps(run_dir))
    # Compilation starts here, in threads (navjax.ahead): the init of a fresh run and the
    # chunk side by side, while this thread restores a checkpoint or opens the sinks.
    first_state = None if stored else compiled_ahead(init, seeds_array)
    run_chunk = (
        compiled_ahead(chunk, ahead_lib.abstract(shapes, home))
        if not stored or _goes_on(cfg, run_dir, total)
        else chunk
    )
    if stored:
        try:
            restored = checkpoint.restore(run_dir, shapes, identity, on_skip=warn)
        except checkpoint.CheckpointError as err:
            raise BadInput(str(err)) from None
        rs, done = restored.state, restored.step
        records = [list(r) for r in restored.meta["records"]]
        prior = float(restored.meta["elapsed_s"])
        say(f"resuming after chunk {done} of {total}")
    elif resume:
        say(f"no checkpoint in {str(run_dir)!r} yet: starting from the beginning")
    if rs is None:
        rs = first_state(seeds_array)
        if init_from is not None and start is None:  # a resume before its first checkpoint
            start = learner_from(init_from, rs, len(seeds), say, warn)
        if start is not None:
            rs = rs.replace(**start)
    # One placement for a fresh and a restored state (orbax restores committed arrays,
    # a jitted init returns uncommitted ones): else the chunk compiles once for each.
    rs = jax.device_put(rs, home)
    # The evaluation program compiles in a thread once the first chunk runs (started
    # earlier, it would slow the chunk's compilation as much as it saves later); it
    # needs an actor of the right shapes, taken now, before the state is donated to the
    # chunk.
    going = stop_reason(cfg, records, done, total) is None
    actor0 = seed_actors(trainer, rs)[0] if going else None
    ahead: list = []

    def elapsed() -> float:
        return prior + time.perf_counter() - t_start

    def finished() -> bool:
        return stop_reason(cfg, records, done, total) is not None

    saved_at = done if resume and done else None

    def save(k: int) -> None:
        nonlocal saved_at
        if k == saved_at:
            return
        meta = {
            "identity": identity,
            "records": records,
            "elapsed_s": records[0][-1]["time_s"] if records[0] else elapsed(),
            "navjax": _version(),
        }
        try:
            checkpoint.save(run_dir, k, rs, meta, keep=KEEP_CHECKPOINTS)
        except checkpoint.CheckpointWriteError as err:
            raise WriteFailed(f"{err}; {_last_good(run_dir, saved_at)}") from None
        saved_at = k

    summaries_there = all(
        (seed_dir(run_dir, seeds, i) / "summary.json").is_file() for i in range(len(seeds))
    )
    if finished() and summaries_there:
        say(f"run {str(run_dir)!r} is complete (chunk {done} of {total}); nothing to do")
        return RunResult(run_dir, seeds, rs, records, _read_summaries(run_dir, seeds))

    sinks = list(default_sinks(progress) if sinks is None else sinks)
    info = RunInfo(run_dir, cfg, seeds, total, per_chunk, done, records)
    recents = [_recent_from(r) for r in records]
    # Each seed's latest confirming evaluation (chunk, result): the final evaluation
    # when the run stops at that chunk (the same policy on the same episodes).
    confirmed: dict[int, tuple[int, dict]] = {}
    opened: list[Sink] = []
    try:
        for sink in sinks:
            sink.open(info)
            opened.append(sink)
        while not finished():
            t0 = time.perf_counter()
            rs, raw = run_chunk(rs)
            if actor0 is not None:
                ahead, actor0 = compile_ahead(cfg, trainer, actor0), None
            raw = jax.device_get(raw)
            dt = time.perf_counter() - t0
            k = done + 1
            health = raw.pop("first_nonfinite")
            for i, seed in enumerate(seeds):
                bad = first_nonfinite(
                    {n: v[i] for n, v in health.items()}, iters, n_envs, int(raw["env_steps"][i])
                )
                if bad is not None:
                    who = f"seed {seed}: " if len(seeds) > 1 else ""
                    raise Diverged(
                        f"{who}non-finite {bad[0]} in chunk {k} (by env step {bad[1]:,}); "
                        f"stopped without exporting a policy; {_last_good(run_dir, saved_at)}"
                    )
            new = []
            for i in range(len(seeds)):
                m = summarise_chunk({n: v[i] for n, v in raw.items()}, k, elapsed(), recents[i])
                m["env_steps_per_s"] = per_chunk / dt
                m["updates_per_s"] = m["updates"] / dt
                records[i].append(m)
                new.append(m)
            every = cfg.train.heldout_every
            if every and (k % every == 0 or k == total):
                for m, result in zip(new, heldout(cfg, trainer, rs), strict=True):
                    m.update(result, heldout_at_s=elapsed())
                target = cfg.train.target_success
                if target and cfg.train.eval_episodes and k < total:
                    if all(m["heldout_Rs"] >= target for m in new):
                        # Reached on the held-out set: confirm on fresh episodes.
                        confirmations = heldout(cfg, trainer, rs, True)
                        for i, (m, result) in enumerate(zip(new, confirmations, strict=True)):
                            full = result.pop("_result", None)
                            if full is not None:
                                confirmed[i] = (k, full)
                            m.update(result, confirm_at_s=elapsed())
            done = k
            for sink in sinks:
                sink.chunk(info, new)
            if cfg.train.checkpoint_every and k % cfg.train.checkpoint_every == 0:
                save(k)
        save(done)
    except KeyboardInterrupt:
        for sink in opened:
            sink.close(info)
        opened = []
        try:
            save(done)
            where = f"checkpoint at chunk {done}"
        except (RuntimeError, RunError):  # interrupted inside a dispatch: its input is gone
            where = _last_good(run_dir, saved_at)
        raise Interrupted(
            f"interrupted; {where}; continue with: python -m navjax.train --resume {run_dir}"
        ) from None
    except OSError as err:
        name = getattr(err, "filename", None) or str(run_dir)
        raise WriteFailed(
            f"cannot write {str(name)!r}: {checkpoint.describe(err)}; "
            f"{_last_good(run_dir, saved_at)}"
        ) from None
    finally:
        for sink in opened:
            sink.close(info)
        # Also when the run fails: a process that exits while the thread is inside
        # XLA's compiler aborts ("terminate called ..." and SIGABRT) instead of
        # reporting its error and exit status.
        ahead_lib.wait(ahead)

    summaries = _finish(cfg, trainer, run_dir, seeds, rs, records, elapsed, say, confirmed)
    why = {
        "steps": f"all {cfg.train.total_env_steps:,} env steps",
        "max_episodes": f"{cfg.train.max_episodes:,} episodes",
        "target_success": f"held-out Rs reached {cfg.train.target_success:g}%, confirmed",
        "time_budget": f"the time budget of {cfg.train.time_budget_s:g} s",
    }.get(summaries[0]["stopped_by"], summaries[0]["stopped_by"])
    say(f"done in {summaries[0]['total_seconds']:.0f} s ({why}); wrote {run_dir}")
    return RunResult(run_dir, seeds, rs, records, summaries)


def _goes_on(cfg: config_lib.Config, run_dir: Path, total: int) -> bool:
    """Whether a resume of ``run_dir`` will train, by its newest checkpoint's records
    (True where they cannot be read: the restore then decides)."""
    step = checkpoint.latest_step(run_dir)
    try:
        records = checkpoint.read_manifest(run_dir, step)["records"]
        return stop_reason(cfg, [list(r) for r in records], step, total) is None
    except (checkpoint.CheckpointError, KeyError, TypeError):
        return True


def stop_reason(cfg: config_lib.Config, records: list[list[dict]], done: int, total: int):
    """Why a run stops after ``done`` chunks, or None while it goes on: "steps" (all
    chunks done), "max_episodes", "target_success" (every seed's latest held-out Rs
    reached it) or "time_budget"."""
    t = cfg.train
    last = [r[-1] for r in records if r]
    if done >= total:
        return "steps"
    if not last or len(last) < len(records):
        return None
    if t.max_episodes and min(r["episodes"] for r in last) >= t.max_episodes:
        return "max_episodes"
    if t.target_success:
        # The held-out Rs reached the target, and so did the confirming evaluation on
        # fresh episodes (where there is one: train.eval_episodes > 0).
        key = "confirm_Rs" if t.eval_episodes else "heldout_Rs"
        if all(r.get(key, -1.0) >= t.target_success for r in last):
            return "target_success"
    if t.time_budget_s and last[0]["time_s"] >= t.time_budget_s:
        return "time_budget"
    return None


def compile_ahead(cfg: config_lib.Config, trainer: Trainer, actor) -> list:
    """Compile the evaluation program the run will need (held-out, confirmation and
    final evaluations share one: `eval_width`) in a compile thread while it trains, so
    that no evaluation waits for its compilation then. ``actor``: one seed's actor
    parameters (any values; their shapes matter). Returns the futures of the work."""
    from navjax.evaluate import precompile
    from navjax.policy import Policy

    t = cfg.train
    if not (t.eval_episodes or t.heldout_every):
        return []
    policy = Policy(jax.device_put(actor), trainer.agent, cfg.env.state_space, cfg.name)
    try:  # reserved here, so that no evaluation compiles it a second time
        program = precompile(
            policy, t.eval_scenario, eval_width(cfg), **config_lib.env_overrides(cfg)
        )
    except Exception:  # the evaluation itself compiles then, and reports failures
        return []
    return [program.future]


def eval_width(cfg: config_lib.Config) -> int:
    """Episodes flown per call of a run's evaluation program: the held-out evaluation's
    count where it is on, so that the held-out evaluation, the confirmation and the
    final evaluation share one compiled program (the episodes stay those of
    `navjax.evaluate.evaluate`; only how many fly at once differs)."""
    from navjax.evaluate import BATCH

    t = cfg.train
    if t.heldout_every:
        return t.heldout_episodes
    return max(1, min(t.eval_episodes, BATCH))


def seed_actors(trainer: Trainer, rs) -> list:
    """Each seed's actor parameters (numpy) from a vmapped training state, indexed on
    the host: no program per leaf and seed."""
    agents = jax.device_get(rs.agent)
    n = jax.tree.leaves(agents)[0].shape[0]
    return [
        trainer.agent.actor_params(trainer.replica(jax.tree.map(lambda x, i=i: x[i], agents)))
        for i in range(n)
    ]


def heldout(cfg: config_lib.Config, trainer: Trainer, rs, confirm: bool = False) -> list[dict]:
    """Each seed's deterministic policy on the fixed held-out episodes (``heldout_*``:
    Rs, Rc, Rl in %, and the seconds the evaluation took), or with ``confirm`` on the
    final evaluation's episodes (``confirm_*``: ``eval_episodes`` from
    ``eval_key(eval_seed)``). One evaluation program serves every seed and chunk."""
    from navjax.evaluate import eval_key, evaluate
    from navjax.policy import Policy

    t = cfg.train
    prefix, seed, episodes = (
        ("confirm", t.eval_seed, t.eval_episodes)
        if confirm
        else ("heldout", t.heldout_seed, t.heldout_episodes)
    )
    out = []
    for actor in seed_actors(trainer, rs):
        policy = Policy(jax.device_put(actor), trainer.agent, cfg.env.state_space, cfg.name)
        t0 = time.perf_counter()
        result = evaluate(
            policy,
            t.eval_scenario,
            eval_key(seed),
            episodes,
            width=eval_width(cfg),
            **config_lib.env_overrides(cfg),
        )
        out.append(
            {
                f"{prefix}_Rs": result["Rs"]["value"],
                f"{prefix}_Rc": result["Rc"]["value"],
                f"{prefix}_Rl": result["Rl"]["value"],
                f"{prefix}_time_s": time.perf_counter() - t0,
                **({"_result": result} if confirm else {}),
            }
        )
    return out


def _last_good(run_dir: Path, saved_at: int | None) -> str:
    if saved_at is None:
        return "no checkpoint was written yet"
    return (
        f"the last complete checkpoint is chunk {saved_at}; continue with: "
        f"python -m navjax.train --resume {run_dir}"
    )


def _version() -> str:
    import navjax

    return navjax.__version__


def _read_summaries(run_dir: Path, seeds) -> list[dict]:
    out = []
    for i in range(len(seeds)):
        path = seed_dir(run_dir, seeds, i) / "summary.json"
        try:
            out.append(json.loads(path.read_text()))
        except (OSError, ValueError):
            out.append({})
    return out


def _finish(cfg, trainer, run_dir, seeds, rs, records, elapsed, say, confirmed=None):
    """Export every seed's policy, evaluate it (or take the confirming evaluation of the
    chunk the run stopped at, which flew the same episodes), and write its summary."""
    from navjax.evaluate import eval_key, evaluate
    from navjax.policy import Policy, PolicyError, save_policy

    summaries = []
    for i, (seed, actor) in enumerate(zip(seeds, seed_actors(trainer, rs), strict=True)):
        folder = seed_dir(run_dir, seeds, i)
        seed_cfg = dataclasses.replace(cfg, seed=seed)
        try:
            save_policy(folder / "policy", seed_cfg, actor)
        except PolicyError as err:
            raise Diverged(f"seed {seed}: {err}") from None
        except OSError as err:
            raise WriteFailed(
                f"cannot write the policy in {str(folder / 'policy')!r}: "
                f"{checkpoint.describe(err)}; the final checkpoint is complete: continue with: "
                f"python -m navjax.train --resume {run_dir}"
            ) from None
        last = records[i][-1] if records[i] else {}
        summary = {
            "seed": seed,
            "seeds_in_program": len(seeds),
            "chunks": last.get("chunk", 0),
            "env_steps": last.get("env_steps", 0),
            "episodes": last.get("episodes", 0),
            "train_seconds": last.get("time_s", 0.0),
            "first_chunk_seconds": records[i][0]["time_s"] if records[i] else None,
            "stopped_by": stop_reason(cfg, records, last.get("chunk", 0), num_chunks(cfg)),
        }
        marks = [r for r in records[i] if "heldout_Rs" in r]
        if marks:
            summary["heldout"] = {
                "episodes": cfg.train.heldout_episodes,
                "heldout_seed": cfg.train.heldout_seed,
                "Rs": marks[-1]["heldout_Rs"],
                # Seconds of the run (compilation included) at which the held-out Rs
                # first reached each level; None where it never did.
                "seconds_to": {
                    str(level): next(
                        (r["heldout_at_s"] for r in marks if r["heldout_Rs"] >= level), None
                    )
                    for level in (90, 95)
                },
                "evaluation_seconds": sum(r["heldout_time_s"] for r in marks),
                # Confirmations on the final evaluation's episodes (train.target_success).
                "confirmations": [
                    {"chunk": r["chunk"], "Rs": r["confirm_Rs"], "at_s": r["confirm_at_s"]}
                    for r in records[i]
                    if "confirm_Rs" in r
                ],
            }
        if cfg.train.eval_episodes:
            # A Policy, as load_policy gives: evaluations of loaded policies share this program.
            policy = Policy(jax.device_put(actor), trainer.agent, cfg.env.state_space, cfg.name)
            t0 = time.perf_counter()
            chunk_k, result = (confirmed or {}).get(i, (None, None))
            if chunk_k != last.get("chunk"):
                result = evaluate(
                    policy,
                    cfg.train.eval_scenario,
                    eval_key(cfg.train.eval_seed),
                    cfg.train.eval_episodes,
                    width=eval_width(cfg),
                    **config_lib.env_overrides(cfg),
                )
            result["eval_seed"] = cfg.train.eval_seed
            summary["eval_seconds"] = time.perf_counter() - t0
            # The confirming evaluation of the last chunk, taken as it is (no second run).
            summary["eval_from_confirmation"] = chunk_k == last.get("chunk")
            summary["eval"] = result
            who = f"seed {seed}: " if len(seeds) > 1 else ""
            say(
                f"{who}evaluation on {cfg.train.eval_scenario}, {result['episodes']} episodes: "
                + "  ".join(
                    f"{n} {result[n]['value']:.1f}% [{result[n]['ci95'][0]:.1f}, "
                    f"{result[n]['ci95'][1]:.1f}]"
                    for n in ("Rs", "Rc", "Rl")
                )
            )
        summaries.append(summary)
    for i, summary in enumerate(summaries):
        summary["total_seconds"] = elapsed()
        _write_json(seed_dir(run_dir, seeds, i) / "summary.json", summary)
    return summaries
