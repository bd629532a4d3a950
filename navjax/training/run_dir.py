"""The run folder: its files written atomically, its name, what it records of the run
(``config.yaml``, ``run.json``: the seeds and where the learner started), and the lock
that keeps a second process out.

    <run>/config.yaml   the config, resolved
    <run>/run.json      {"seeds": [...], "init_from": ...}
    <run>/.lock         the holder of the lock (pid, host, start)
    <run>[/seed<s>]/    metrics.jsonl, tb/, policy/, summary.json (one folder per seed
                        when several train together)
    <run>/checkpoints/  `navjax.training.checkpoint`
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from navjax import config as config_lib
from navjax import storage
from navjax.training.errors import BadInput, WriteFailed

RUN_FILE = "run.json"


LOCK_FILE = ".lock"


def write_text(path: Path, text: str) -> None:
    """Write a file atomically (a temporary file, then a rename); WriteFailed on error."""
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text)
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise WriteFailed(f"cannot write {str(path)!r}: {storage.describe(err)}") from None


def write_json(path: Path, obj: Any) -> None:
    write_text(path, json.dumps(obj, indent=2) + "\n")


def new_run_dir(root: str | Path, name: str) -> Path:
    """Create ``root/name``, or ``name-1``, ``name-2``, ... if taken (atomic mkdir)."""
    root = Path(root)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise WriteFailed(f"cannot create {str(root)!r}: {storage.describe(err)}") from None
    for k in range(100_000):
        path = root / (name if k == 0 else f"{name}-{k}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
        except OSError as err:
            raise WriteFailed(f"cannot create {str(path)!r}: {storage.describe(err)}") from None
    raise WriteFailed(f"no free run folder name for {name!r} in {str(root)!r}")


def read_seeds(run_dir: Path, cfg: config_lib.Config) -> list[int]:
    """The seeds a run folder trains (``run.json``; the config's seed if absent)."""
    path = run_dir / RUN_FILE
    if not path.is_file():
        return [cfg.seed]
    try:
        seeds = json.loads(path.read_text())["seeds"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise BadInput(f"{str(path)!r} cannot be read ({storage.describe(err)})") from None
    if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) for s in seeds)):
        raise BadInput(f"{str(path)!r}: 'seeds' must be a non-empty list of integers")
    return seeds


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
                f"cannot create the lock {str(self.path)!r}: {storage.describe(err)}"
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
                f"cannot write the lock {str(self.path)!r}: {storage.describe(err)}"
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


def seed_dir(run_dir: Path, seeds: Sequence[int], i: int) -> Path:
    return Path(run_dir) if len(seeds) == 1 else Path(run_dir) / f"seed{seeds[i]}"


def read_summaries(run_dir: Path, seeds) -> list[dict]:
    out = []
    for i in range(len(seeds)):
        path = seed_dir(run_dir, seeds, i) / "summary.json"
        try:
            out.append(json.loads(path.read_text()))
        except (OSError, ValueError):
            out.append({})
    return out


def version() -> str:
    import navjax

    return navjax.__version__


def prepare(cfg: config_lib.Config, run_dir: str | Path | None, resume: bool) -> Path:
    """The folder a run trains in: the one to resume, the given one (which must be
    empty or new) or a new ``<cfg.run_dir>/<cfg.name>``."""
    if resume:
        if run_dir is None:
            raise ValueError("resume needs the run_dir to continue")
        run_dir = Path(run_dir)
        if not (run_dir / "config.yaml").is_file():
            raise BadInput(f"{str(run_dir)!r} is not a run folder: no config.yaml in it")
        return run_dir
    if run_dir is None:
        return new_run_dir(cfg.run_dir, cfg.name)
    run_dir = Path(run_dir)
    if run_dir.exists() and any(run_dir.iterdir()):
        raise BadInput(f"{str(run_dir)!r} is not empty: resume it or choose another folder")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise WriteFailed(f"cannot create {str(run_dir)!r}: {storage.describe(err)}") from None
    return run_dir


def write_run_files(run_dir: Path, cfg: config_lib.Config, seeds: list[int], init_from) -> None:
    """A new run's ``config.yaml`` and ``run.json``, and each seed's config when several
    train together."""
    write_text(run_dir / "config.yaml", config_lib.to_yaml(cfg))
    origin = {} if init_from is None else {"init_from": str(Path(init_from).absolute())}
    write_json(run_dir / RUN_FILE, {"seeds": seeds, **origin})
    if len(seeds) > 1:
        for i, s in enumerate(seeds):
            seed_cfg = dataclasses.replace(cfg, seed=s)
            write_text(seed_dir(run_dir, seeds, i) / "config.yaml", config_lib.to_yaml(seed_cfg))
