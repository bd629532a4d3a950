"""One run over several processes (JAX's distributed runtime): who writes what, how the
processes agree, and each process's share of the training state on the host.

Every process runs the same loop (`navjax.training.train`) on the same config. The
training state is one global array per leaf, split over the devices of all processes
along its device axis (axis 1, after the seeds). Process 0 owns the run folder: it
makes it, holds its lock, writes the config, the records (sinks), the policies and
the summaries. Every process checkpoints its own share (its environments, its replay,
its copy of the learner) in its own folder, ``<run>`` for process 0 and
``<run>/process<i>`` for the others, at the same chunks; a resume restores the newest
chunk that every process has. With one process, nothing here changes anything.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import numpy as np

from navjax import config as config_lib
from navjax import storage
from navjax.training import run_dir as run_dir_lib
from navjax.training.errors import BadInput, RunError, WriteFailed

PROCESS_DIR = "process{}"


def count() -> int:
    return jax.process_count()


def index() -> int:
    return jax.process_index()


def several() -> bool:
    return jax.process_count() > 1


def lead() -> bool:
    """Whether this process writes the run folder (process 0)."""
    return jax.process_index() == 0


def own_dir(run_dir: Path) -> Path:
    """Where this process keeps its checkpoints and its lock."""
    return Path(run_dir) if lead() else Path(run_dir) / PROCESS_DIR.format(index())


def broadcast_text(text: str | None, size: int = 4096) -> str:
    """Process 0's ``text`` in every process (the others pass None)."""
    from jax.experimental import multihost_utils

    data = np.zeros(size, np.uint8)
    if lead():
        raw = (text or "").encode()
        if len(raw) >= size:
            raise ValueError(f"{len(raw)} bytes do not fit a broadcast of {size}")
        data[: len(raw)] = np.frombuffer(raw, np.uint8)
    got = np.asarray(multihost_utils.broadcast_one_to_all(data))
    return bytes(got[got != 0]).decode()


def agree(flag: bool) -> bool:
    """Process 0's ``flag`` in every process: one decision for all (a stop rule on
    seconds, which each process measures on its own clock). ``flag`` with one process."""
    if not several():
        return bool(flag)
    from jax.experimental import multihost_utils

    return bool(np.asarray(multihost_utils.broadcast_one_to_all(np.int32(flag))))


def gather(values: np.ndarray) -> np.ndarray:
    """Every process's ``values`` (same shape), stacked in process order."""
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(np.asarray(values)))


def common_step(found: list[int], keep: int = 8) -> int | None:
    """The newest of ``found`` (this process's checkpoint chunks) that every process
    has, or None."""
    mine = np.full(keep, -1, np.int64)
    newest = sorted(found)[-keep:]
    mine[: len(newest)] = newest
    every = gather(mine)
    shared = set(every[0].tolist())
    for row in every[1:]:
        shared &= set(row.tolist())
    shared.discard(-1)
    return max(shared) if shared else None


def _by_device_axis(x: jax.Array) -> list:
    return sorted(x.addressable_shards, key=lambda s: s.index[1].start or 0)


def local_share(tree: Any) -> Any:
    """This process's part of a global training state, as numpy: each leaf's
    addressable shards joined along the device axis."""
    return jax.tree.map(
        lambda x: np.concatenate([np.asarray(s.data) for s in _by_device_axis(x)], axis=1),
        tree,
    )


def local_template(shapes: Any, sharding: jax.sharding.Sharding) -> Any:
    """The shapes of `local_share` for a global state of ``shapes`` placed on ``sharding``."""
    n = len(sharding.addressable_devices)

    def leaf(x):
        shard = sharding.shard_shape(x.shape)
        return jax.ShapeDtypeStruct((shard[0], shard[1] * n, *shard[2:]), x.dtype)

    return jax.tree.map(leaf, shapes)


def from_local_share(local: Any, shapes: Any, sharding: jax.sharding.Sharding) -> Any:
    """The global state whose shares every process passes (`local_share`'s inverse)."""
    return jax.tree.map(
        lambda x, s: jax.make_array_from_process_local_data(sharding, np.asarray(x), s.shape),
        local,
        shapes,
    )


def on_host(tree: Any) -> Any:
    """A part of the state that every device holds alike (the learner, a chunk's
    summary) on the host: the whole of it with one process, this process's first copy
    with several (the only one it can read)."""
    if not several():
        return jax.device_get(tree)
    return jax.tree.map(lambda x: np.asarray(x.addressable_shards[0].data), tree)


def first_line(err: BaseException, limit: int = 200) -> str:
    """The first line of an error's message (its type's name where it has none)."""
    return (str(err).strip().splitlines() or [type(err).__name__])[0][:limit]


class PeerLost(RunError):
    """Another process of the run stopped answering (it died, or its host did)."""

    exit_code = 5


def peer_lost(err: BaseException) -> bool:
    """Whether ``err`` says another process stopped answering (a collective that lost
    its peer: JAX raises it as a runtime error or, from a dispatch, a ValueError)."""
    if not isinstance(err, jax.errors.JaxRuntimeError | ValueError):
        return False
    text = str(err)
    return isinstance(err, jax.errors.JaxRuntimeError) or any(
        k in text for k in ("Gloo", "Connection closed", "heartbeat", "UNAVAILABLE")
    )


def lost(err: Exception, chunk: int, run_dir: Path, saved_at: int | None) -> PeerLost:
    first = first_line(err)
    where = (
        "no checkpoint was written yet"
        if saved_at is None
        else f"the last complete checkpoint is chunk {saved_at}; continue with --resume "
        f"{run_dir} on every process"
    )
    return PeerLost(
        f"process {index()}: lost the other processes in chunk {chunk} ({first}); {where}"
    )


def open_run_dir(cfg: config_lib.Config, run_dir, resume: bool) -> tuple[Path, Any]:
    """The run folder, made (or checked, for a resume) by process 0 and named to all,
    and this process's lock on its own folder. A failure in any process stops all."""
    problem, path, lock = None, None, None
    if lead():
        try:
            path = run_dir_lib.prepare(cfg, run_dir, resume)
            lock = run_dir_lib.RunLock(path).acquire()
        except RunError as err:
            problem = err
    text = broadcast_text(f"!{problem}" if problem else str(path))
    if text.startswith("!"):
        if problem:
            raise problem
        raise BadInput(f"process {index()}: process 0 could not open the run: {text[1:]}")
    path = Path(text)
    if not lead():
        try:
            own_dir(path).mkdir(parents=True, exist_ok=True)
            lock = run_dir_lib.RunLock(own_dir(path)).acquire()
        except OSError as err:
            problem = WriteFailed(f"cannot create {str(own_dir(path))!r}: {storage.describe(err)}")
        except RunError as err:
            problem = err
    failed = gather(np.int32(problem is not None))
    if failed.any():
        if lock is not None:
            lock.release()
        if problem:
            raise problem
        who = ", ".join(str(i) for i in np.flatnonzero(failed))
        raise BadInput(f"process {index()}: process {who} could not open the run")
    return path, lock
