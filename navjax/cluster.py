"""Many independent programs at once: a list of calls run one after the other in this
process, or as Ray tasks on a cluster (a local one, or one at an address).

    from navjax.cluster import Task, run
    tasks = [Task(train_model, (m,), name=m, num_cpus=2) for m in ("ours", "sac")]
    results = run(tasks)                  # here, in order
    results = run(tasks, ray="local")     # a Ray started for this call, on this machine
    results = run(tasks, ray="auto")      # the cluster that `ray start` set up
    results = run(tasks, ray="ray://head:10001")

A task is a call with the CPUs it needs. On Ray it runs in a worker process, which sets
navjax's XLA flags (`navjax.xla.configure_cpu`) before anything else, so that it runs
the same compiled programs as a local call, with the same floats. A worker that dies
(killed, out of memory, its node lost) is retried ``retries`` times on another; a task
that raises is not retried, and `run` raises `TaskError` naming the task, with the
task's own exception as ``cause``. Functions of a script (a benchmark, a notebook) are
sent by value, so the workers need navjax installed, not the script; paths in a task's
arguments must mean the same on every node (absolute, on a shared file system).

Ray is imported only here, and only when a call asks for it (the ``ray`` extra).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

LOCAL = "local"
_HOLDS = [0]  # open `held` blocks: while any is open, `shutdown` leaves Ray running


@dataclass(frozen=True)
class Task:
    """One call: ``fn(*args, **kwargs)``, named ``name`` in messages, asking Ray for
    ``num_cpus`` CPUs and ``retries`` new tries if its worker dies."""

    fn: Callable
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    name: str = ""
    num_cpus: float = 1.0
    retries: int = 3

    @property
    def label(self) -> str:
        return self.name or getattr(self.fn, "__name__", "task")


class TaskError(Exception):
    """A task failed: it raised ``cause``, or its worker died ``retries + 1`` times
    (``cause`` is then Ray's error). ``str()`` is one line."""

    def __init__(self, task: Task, cause: BaseException, worker_died: bool = False):
        self.task, self.cause, self.worker_died = task, cause, worker_died
        if worker_died:
            what = f"its worker died {task.retries + 1} times; last: {_first_line(cause)}"
        else:
            what = _first_line(cause) or type(cause).__name__
        super().__init__(f"{task.label}: {what}")


class ClusterError(RuntimeError):
    """Ray cannot be used: not installed, or no cluster at the address. One line."""


class RayMissing(ClusterError):
    """``ray`` was asked for and is not installed."""


def add_options(ap, task: str, task_cpus: float | None = None) -> None:
    """``--ray [ADDRESS]`` and ``--task-cpus`` on a script's parser (argparse): ``task``
    says what one Ray task is; ``task_cpus`` is the default CPUs it asks for (None:
    this machine's)."""
    ap.add_argument(
        "--ray",
        nargs="?",
        const=LOCAL,
        metavar="ADDRESS",
        help=f"{task} as a Ray task: on a Ray started here without ADDRESS, else on the "
        "cluster at ADDRESS ('auto': the one `ray start` set up on this node)",
    )
    ap.add_argument(
        "--task-cpus",
        type=float,
        default=float(task_cpus or os.cpu_count() or 1),
        help="CPUs each task asks of Ray (default %(default)s)",
    )


def _first_line(err: BaseException) -> str:
    lines = str(err).strip().splitlines()
    return lines[0][:300] if lines else ""


def run(
    tasks: Sequence[Task],
    ray: str | None = None,
    num_cpus: int | None = None,
    on_result: Callable[[int, Any], None] | None = None,
) -> list:
    """Run ``tasks``; return their results in the order of ``tasks``.

    ``ray``: None runs them here, one after the other; ``"local"`` starts a Ray on this
    machine (with ``num_cpus`` CPUs, default all) for this call; anything else is a
    Ray address (``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``). ``on_result(i,
    value)`` is called as each task ends (on Ray, in the order they end), so that a
    caller can write what it has before the rest is done. Raises `TaskError` on the
    first task that fails (the others are cancelled), `ClusterError` when Ray is not
    installed or not at the address.
    """
    if ray is None:
        results = []
        for i, task in enumerate(tasks):
            try:
                value = task.fn(*task.args, **task.kwargs)
            except Exception as err:
                raise TaskError(task, err) from err
            results.append(value)
            if on_result:
                on_result(i, value)
        return results
    return _run_ray(list(tasks), ray, num_cpus, on_result)


class Exited(Exception):
    """A task called ``sys.exit`` (a script's way to fail): on Ray that must not read as
    a dead worker, which would be retried."""


def _call(fn: Callable, args: tuple, kwargs: dict, xla_flags: str | None):
    """A task's body in a Ray worker: the XLA settings first (``xla_flags``, the
    driver's own, on the driver's machine; else navjax's for the worker's CPU), then
    the call."""
    from navjax.xla import backend_started, configure_cpu

    if xla_flags is not None and not backend_started():
        os.environ["XLA_FLAGS"] = xla_flags
        os.environ["NAVJAX_XLA_DEFAULTS"] = "0"
    configure_cpu()
    try:
        return fn(*args, **kwargs)
    except SystemExit as err:
        text = str(err.code) if err.code is not None else "exited"
        raise Exited(text.removeprefix("error: ")) from None


def _import_ray():
    try:
        import ray
    except ImportError:
        raise RayMissing("Ray is not installed: pip install 'navjax[ray]'") from None
    return ray


def _by_value(ray, obj, depth: int = 2) -> None:
    """Send the modules of ``obj`` (a function, or an argument: an instance, a list of
    them) by value where a worker could not import them by name: a script run from its
    folder (benchmarks/), a test module, a module loaded from a path."""
    if isinstance(obj, list | tuple | set) and depth:
        for item in obj:
            _by_value(ray, item, depth - 1)
        return
    if isinstance(obj, dict) and depth:
        for item in obj.values():
            _by_value(ray, item, depth - 1)
        return
    holder = obj if callable(obj) and hasattr(obj, "__module__") else type(obj)
    name = getattr(holder, "__module__", None) or ""
    module = sys.modules.get(name)
    if module is None or name in ("__main__", "builtins") or name.split(".")[0] == "navjax":
        return
    path = getattr(module, "__file__", None) or ""
    if not path or "site-packages" in path or "dist-packages" in path:
        return
    if path.startswith(sys.base_prefix) or path.startswith(sys.prefix):
        return  # the standard library
    ray.cloudpickle.register_pickle_by_value(module)


def connect(ray_address: str, num_cpus: int | None = None):
    """Start or join Ray (once per process); returns the ``ray`` module."""
    ray = _import_ray()
    if not ray.is_initialized():
        kwargs: dict = dict(logging_level=logging.WARNING, log_to_driver=True)
        if ray_address == LOCAL:
            kwargs.update(num_cpus=num_cpus, include_dashboard=False)
            # A local Ray for this call only, whatever RAY_ADDRESS says.
            os.environ.pop("RAY_ADDRESS", None)
        else:
            kwargs.update(address=ray_address)
        with warnings.catch_warnings():
            # Ray starts its processes by fork and exec: nothing of JAX's threads runs
            # in the child, so Python's warning about forking them does not apply.
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
            try:
                ray.init(**kwargs)
            except (ValueError, ConnectionError, RuntimeError, TimeoutError) as err:
                where = "start Ray here" if ray_address == LOCAL else f"join Ray at {ray_address}"
                raise ClusterError(f"cannot {where}: {_first_line(err)}") from None
    return ray


def _run_ray(tasks: list[Task], address: str, num_cpus, on_result) -> list:
    ray = connect(address, num_cpus)
    from ray import exceptions as rex

    died = (rex.WorkerCrashedError, rex.NodeDiedError, rex.LocalRayletDiedError)
    remote = ray.remote(_call)
    # On this machine, the workers compile as the driver does, whatever set its flags.
    flags = os.environ.get("XLA_FLAGS", "") if address == LOCAL else None
    refs = []
    for task in tasks:
        _by_value(ray, [task.fn, task.args, task.kwargs], depth=3)
        opts = dict(num_cpus=task.num_cpus, max_retries=task.retries, retry_exceptions=False)
        call = remote.options(name=task.label, **opts)
        refs.append(call.remote(task.fn, task.args, task.kwargs, flags))
    index = {ref: i for i, ref in enumerate(refs)}
    results: list = [None] * len(tasks)
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            i = index[ready[0]]
            try:
                results[i] = ray.get(ready[0])
            except rex.RayTaskError as err:
                raise TaskError(tasks[i], err.cause or err) from None
            except died as err:
                raise TaskError(tasks[i], err, worker_died=True) from None
            except rex.RayError as err:  # Ray could not run it (its arguments, its setup)
                raise TaskError(tasks[i], err) from None
            if on_result:
                on_result(i, results[i])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
    return results


def shutdown() -> None:
    """End this process's connection to Ray (and a local Ray it started), unless a
    `held` block keeps it."""
    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized() and not _HOLDS[0]:
        ray.shutdown()


@contextlib.contextmanager
def held(ray_address: str = LOCAL, num_cpus: int | None = None):
    """Start or join Ray and keep it for the block: the commands' own `shutdown` at
    their end leaves it running, so that several commands share one Ray (a notebook, a
    test session). Yields ``ray_address``; Ray ends with the outermost block."""
    connect(ray_address, num_cpus)
    _HOLDS[0] += 1
    try:
        yield ray_address
    finally:
        _HOLDS[0] -= 1
        shutdown()
