"""Files and orbax: writes that land whole or not at all, and one line for why a read
or write failed.

Orbax and tensorstore report failures from worker threads, with tracebacks, and hide
the operating system's reason deep in exception chains; `contained` keeps their
failures to the exception raised, `describe` turns it into one line, and `probe_write`
finds the cause when a concurrent write hides it. The run folder, checkpoints and
policy files are all written through here.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import gc
import inspect
import json
import logging
import os
import re
import sys
import threading
from pathlib import Path
from typing import Any

TMP_PREFIX = ".tmp-"


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON atomically: a temporary file in the same folder, then a rename."""
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(json.dumps(obj, indent=1, allow_nan=False))
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


class _OrbaxFutures(logging.Filter):
    """Drops asyncio's "exception was never retrieved" reports of orbax's abandoned
    write futures, which it logs (with a traceback) whenever they are collected."""

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        return not ("never retrieved" in text and ("OCDBT" in text or "orbax" in text))


logging.getLogger("asyncio").addFilter(_OrbaxFutures())


def _close_abandoned() -> None:
    """Close orbax's coroutines that a failed write created and never started.

    Some are still referenced when the write fails and are collected only in the
    interpreter's teardown, where Python prints that they were "never awaited" (past
    any warnings filter). Closed here, at exit, they go without a word."""
    gc.collect()
    for obj in gc.get_objects():
        if (
            inspect.iscoroutine(obj)
            and inspect.getcoroutinestate(obj) == inspect.CORO_CREATED
            and f"{os.sep}orbax{os.sep}" in obj.cr_code.co_filename
        ):
            obj.close()


@functools.cache
def _close_at_exit() -> None:
    atexit.register(_close_abandoned)


@contextlib.contextmanager
def contained():
    """Run orbax with its failures kept to the exception it raises.

    On a failed read or write orbax logs the error with a traceback from its worker
    threads, abandoned coroutines print "Exception ignored in ..." and abandoned futures
    log "exception was never retrieved" when collected. The caller turns the exception
    into one line; everything else is dropped here.
    """
    absl = logging.getLogger("absl")
    level = absl.level
    unraisable, excepthook = sys.unraisablehook, threading.excepthook
    absl.setLevel(logging.CRITICAL + 1)
    sys.unraisablehook = lambda *_: None
    threading.excepthook = lambda *_: None
    try:
        yield
    except BaseException:
        gc.collect()  # abandoned coroutines are collected (and silenced) here
        _close_at_exit()
        raise
    finally:
        absl.setLevel(level)
        sys.unraisablehook, threading.excepthook = unraisable, excepthook


def checkpointer(pytree: bool = False):
    """An orbax checkpointer (of the standard handler, or with ``pytree`` the PyTree
    handler, which restores parts). With several processes (`jax.distributed`) it
    reads and writes for this process alone: each keeps its own files, and none waits
    at orbax's barriers for the others."""
    import jax
    import orbax.checkpoint as ocp

    kind = ocp.PyTreeCheckpointHandler if pytree else ocp.StandardCheckpointHandler
    if jax.process_count() == 1:
        return ocp.Checkpointer(kind())
    alone = ocp.options.MultiprocessingOptions(
        primary_host=None,
        active_processes={jax.process_index()},
        barrier_sync_key_prefix=f"navjax-process{jax.process_index()}",
    )
    return ocp.Checkpointer(kind(multiprocessing_options=alone), multiprocessing_options=alone)


# tensorstore's "...: Failed to write 51059 bytes to file 16: File too large
# [os_error_code='27']" (or os_error_code=27): the operating system's error number.
_OS_ERROR = re.compile(r"os_error_code='?(\d+)")


def _chain(err: BaseException) -> list[BaseException]:
    """``err``, its causes and contexts, and the members of exception groups."""
    seen, todo = [], [err]
    while todo:
        e = todo.pop(0)
        if e is None or any(e is s for s in seen):
            continue
        seen.append(e)
        todo += [e.__cause__, e.__context__, *getattr(e, "exceptions", ())]
    return seen


def os_reason(err: BaseException) -> str | None:
    """The operating system's reason behind ``err`` ("File too large (errno 27)"), found
    anywhere in its chain, or None."""
    for e in _chain(err):
        if isinstance(e, OSError) and e.errno:
            return f"{e.strerror or os.strerror(e.errno)} (errno {e.errno})"
        m = _OS_ERROR.search(str(e))
        if m:
            code = int(m.group(1))
            return f"{os.strerror(code)} (errno {code})"
    return None


def describe(err: BaseException) -> str:
    """A one-line reason for an exception from a file system, orbax or tensorstore."""
    found = os_reason(err)
    if found:
        return found
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    text = str(err)
    first = (text.strip().splitlines() or [type(err).__name__])[0]
    first = first.split(" See full TensorStore details")[0]
    return first[:200]


# A probe as large as the state, up to this: enough for a file-size limit or a disk
# that is nearly full, without writing the whole replay buffer a second time.
PROBE_MAX_BYTES = 64 * 1024**2


def probe_write(folder: Path, nbytes: int) -> str | None:
    """Write ``nbytes`` to a scratch file in ``folder``; the OS reason it fails, or None.

    orbax writes arrays concurrently, and the error it raises can be a sibling write's
    cancellation rather than the one that met the full disk; a plain write of the same
    size names the cause."""
    probe = folder / f"{TMP_PREFIX}probe-{os.getpid()}"
    block = b"\0" * min(nbytes, 1 << 20)
    try:
        with probe.open("wb") as f:
            left = nbytes
            while left > 0:
                left -= f.write(block[: min(left, len(block))])
            f.flush()
            os.fsync(f.fileno())
        return None
    except OSError as e:
        return describe(e)
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()
