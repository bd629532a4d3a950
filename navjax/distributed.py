"""``python -m navjax.distributed``: one run over several processes (hosts, or several
GPUs each with its own process).

Every process runs the same data-parallel program (``train.devices=0``: all devices of
all processes); JAX's distributed runtime connects them and the gradient averages
cross processes. Each process steps the environments and holds the replay of its own
devices. The run folder is that of ``python -m navjax.train``: process 0 makes it,
holds its lock, prints the progress and writes the records, held-out evaluations,
policies and summaries; every process checkpoints its own share in it (``<run>`` for
process 0, ``<run>/process<i>`` for the others) and restores it on ``--resume``. The
folder must be one that every process sees (a shared file system; on one host, any).

    # on each of N hosts (or N processes of one host), with its own --process-id:
    python -m navjax.distributed --coordinator HOST0:5511 --num-processes N \\
        --process-id I [--config C] [key=value ...]
    # after a failure, every process again with:
    python -m navjax.distributed ... --process-id I --resume runs/fast

On CPUs the processes exchange gradients through gloo. A process that dies stops the
others, each with one line. The command runs its process as a child and watches it:
JAX's runtime ends a process whose coordinator (process 0) is gone with a C++ report
of its own, which the command replaces by its line.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from navjax.coordinator import check_coordinator  # sockets alone: no JAX in this process

if TYPE_CHECKING:
    from navjax.training.distributed import initialize, local_value, train

__all__ = ["check_coordinator", "initialize", "local_value", "main", "train"]

# Set in the child that does the work (the command itself is its watcher).
WORKER = "NAVJAX_DISTRIBUTED_WORKER"
# A line of the C++ runtime's log (glog): level, date, time, thread, file:line.
_RUNTIME_LOG = re.compile(rb"^([IWEF])\d{4} \d\d:\d\d:\d\d\.\d+\s+\d+ \S+:\d+\]")
# Lines of the work's own that end a runtime log message: navjax's, and a traceback.
_OWN = (b"error: ", b"warning: ", b"Traceback ")


def __getattr__(name: str):  # the library's names, imported only when asked for
    if name in ("initialize", "local_value", "train"):
        from navjax.training import distributed

        return getattr(distributed, name)
    raise AttributeError(name)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m navjax.distributed", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--coordinator", required=True, help="host:port of process 0")
    ap.add_argument("--num-processes", type=int, required=True)
    ap.add_argument("--process-id", type=int, required=True)
    ap.add_argument(
        "--timeout", type=int, default=300, help="seconds to wait for the other processes"
    )
    ap.add_argument("--config", help="YAML config (default: configs/fast.yaml's values)")
    ap.add_argument("--run-dir", help="the run folder (default: a new <run_dir>/<name>)")
    ap.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    ap.add_argument("--chunks", type=int, help="chunks to train (default: the config's)")
    ap.add_argument("--out", help="process 0 also copies the policy here")
    ap.add_argument("--arrays", help="process 0 writes the actor and the records here (.npz)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("overrides", nargs="*", help="key=value overrides")
    return ap


def _config(args, config_lib):
    if args.resume:
        if args.config or args.overrides or args.chunks or args.run_dir:
            raise config_lib.ConfigError("--resume takes the run's own config: no overrides")
        saved = Path(args.resume) / "config.yaml"
        if not saved.is_file():
            raise config_lib.ConfigError(f"--resume {args.resume!r}: no config.yaml in it")
        return config_lib.load(saved)
    extra = ["train.devices=0"]
    if args.chunks is not None:
        if args.chunks < 1:
            raise config_lib.ConfigError(f"--chunks {args.chunks} must be >= 1")
        base = config_lib.load(args.config, args.overrides)
        steps = args.chunks * base.env.num_envs * base.train.iters_per_chunk
        extra.append(f"train.total_env_steps={steps}")
    cfg = config_lib.load(args.config, [*args.overrides, *extra])
    config_lib.resolve_devices(cfg)
    return cfg


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_intermixed_args(argv)
    if os.environ.get(WORKER) == "1":
        return _work(args)
    # Checked here, before the child that does the work starts: it would import JAX.
    problem = _problem(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    return _watch(argv, args)


def _problem(args) -> str | None:
    """What is wrong with the process's place among the others, or None."""
    if not 0 <= args.process_id < args.num_processes:
        return f"--process-id {args.process_id} must be in [0, {args.num_processes})"
    return check_coordinator(args.coordinator, args.process_id, args.timeout)


class _Relay:
    """What of the child's stderr reaches the user: its lines, less JAX's runtime log
    (a message's later lines too) and everything after a runtime error; the child's own
    ``error: ...`` line is held and printed once, at the end, so that a runtime report
    seen after it adds nothing."""

    def __init__(self, out):
        self.out, self.runtime_failed, self.held = out, False, None
        self.in_log = False  # in a runtime log message, whose later lines have no prefix

    def line(self, line: bytes) -> None:
        level = _RUNTIME_LOG.match(line)
        self.runtime_failed |= bool(level and level.group(1) in b"EF")
        own = line.startswith(_OWN) or line.endswith(b"\r")  # a line or a progress bar's
        self.in_log = bool(level) or (self.in_log and not own)
        if line.startswith(b"error: "):
            self.held = line.rstrip(b"\r\n") + b"\n"
        elif not (self.runtime_failed or self.in_log):
            self.out.write(line)
            self.out.flush()


def _watch(argv: list[str], args) -> int:
    """Run this process's work in a child and pass on what it prints; where JAX's
    runtime ends it with its own report, print one line instead."""
    cmd = [sys.executable, "-m", "navjax.distributed", *argv]
    child = subprocess.Popen(
        cmd, env={**os.environ, WORKER: "1"}, stderr=subprocess.PIPE, preexec_fn=_die_with_parent
    )
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the child; it checkpoints
    signal.signal(signal.SIGTERM, lambda *_: child.send_signal(signal.SIGTERM))
    relay, pending = _Relay(sys.stderr.buffer), b""
    while chunk := os.read(child.stderr.fileno(), 65536):
        pending += chunk
        *lines, pending = re.split(rb"(?<=[\r\n])", pending)
        for line in lines:
            relay.line(line)
    if pending:
        relay.line(pending)
    return _ending(child.wait(), relay, args)


def _ending(code: int, relay: _Relay, args) -> int:
    """The command's exit status for the child's ``code``; its one line of error, if
    any, goes to the relay's output."""
    run = args.resume or args.run_dir or "the run folder"
    again = f"continue with --resume {run} on every process"
    line, status = None, code
    if relay.held is not None:  # the child said what went wrong: that line alone
        line = relay.held.decode(errors="replace").rstrip("\n")
        if code < 0:
            status = 5 if relay.runtime_failed else 128 - code
    elif code != 0 and relay.runtime_failed:
        line = (
            f"error: process {args.process_id}: lost the other processes (JAX's runtime "
            f"stopped this one: its coordinator or a peer is gone); {again}"
        )
        status = 5
    elif code < 0:
        name = signal.Signals(-code).name
        line, status = f"error: process {args.process_id}: ended by {name}; {again}", 128 - code
    if line is not None:
        relay.out.write(line.encode() + b"\n")
        relay.out.flush()
    return status


def _die_with_parent() -> None:
    """In the child, before it starts: end it when the command ends (Linux), so that
    killing the command stops its work too."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _work(args) -> int:
    import jax

    from navjax import config as config_lib
    from navjax.training import RunError, processes
    from navjax.training.distributed import initialize, train

    # Before the config: checking it builds arrays, which starts JAX's backend.
    try:
        initialize(args.coordinator, args.num_processes, args.process_id, args.timeout)
    except Exception as err:  # unreachable coordinator, a port in use, a timeout
        first = processes.first_line(err, 300)
        print(f"error: cannot join the processes at {args.coordinator}: {first}", file=sys.stderr)
        return 2
    try:
        cfg = _config(args, config_lib)
        result = train(
            cfg,
            run_dir=args.resume or args.run_dir,
            resume=bool(args.resume),
            progress=not args.no_progress,
        )
        if jax.process_index() == 0:
            _write(args, cfg, result)
    except (RunError, config_lib.ConfigError) as err:
        _leave(str(err), getattr(err, "exit_code", 2))
    except Exception as err:
        if not processes.peer_lost(err):
            raise
        first = processes.first_line(err)
        _leave(f"process {args.process_id}: lost the other processes ({first})", 5)
    jax.distributed.shutdown()
    return 0


def _leave(message: str, code: int) -> None:
    """One line, and out at once: the others may wait on this process in a collective,
    and the runtime's shutdown would wait for them (then abort with its own report)."""
    print(f"error: {message}", file=sys.stderr, flush=True)
    sys.stdout.flush()
    os._exit(code)


def _write(args, cfg, result) -> None:
    """Process 0's extra outputs: the actor and the records as arrays, a policy copy."""
    import jax
    import numpy as np

    from navjax.training import compiled
    from navjax.training.evaluations import seed_actors

    policy = result.run_dir / "policy"
    if args.arrays:
        trainer = compiled.programs(cfg)[0]  # the run's own, compiled already
        actor = seed_actors(trainer, result.state)[0]
        flat = {jax.tree_util.keystr(p): v for p, v in jax.tree_util.tree_leaves_with_path(actor)}
        for key, value in result.records[0][0].items():
            if isinstance(value, int | float) and not isinstance(value, bool):
                column = [r.get(key) for r in result.records[0]]
                flat[f"summary/{key}"] = np.array([np.nan if v is None else v for v in column])
        np.savez(args.arrays, **flat)
    if args.out:
        shutil.copytree(policy, args.out, dirs_exist_ok=True)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    from navjax import shutdown

    shutdown.exit(main())
