"""Programs compiled ahead of their first call, in threads of their own.

XLA compiles with Python's GIL released: while one program compiles in a thread, the
main thread can trace the next program, import a module or run a chunk, and on a
machine with two cores two programs compile at once. `compile_ahead` starts the
lowering and compilation of a jitted function for given arguments (arrays or
`jax.ShapeDtypeStruct`s) and returns an `Ahead`, which is called like the function and
waits for the compiled program on its first call. Keeping the `Ahead` is the caller's
business (the runner keeps it with the run's other programs).

Where a compilation fails, or the arguments of a call do not fit the program compiled
ahead (another placement, another shape), the call goes to the jitted function itself,
which compiles for them and reports what is wrong.
"""

from __future__ import annotations

import concurrent.futures
import threading
import time
from typing import Any

import jax
import jax.numpy as jnp

# Two workers: the init and the chunk of a run compile side by side on a 2-core CPU.
WORKERS = 2

_pool: concurrent.futures.ThreadPoolExecutor | None = None
_lock = threading.Lock()


def _executor() -> concurrent.futures.ThreadPoolExecutor:
    global _pool
    with _lock:
        if _pool is None:
            # Worker threads are joined at exit: a process that ended while one was inside
            # XLA's compiler would abort ("terminate called ...") instead of exiting.
            _pool = concurrent.futures.ThreadPoolExecutor(WORKERS, "navjax-compile")
        return _pool


def signature(*args) -> tuple:
    """What a compiled program is specific to: the tree of the arguments and each
    leaf's shape, dtype and placement (None for an uncommitted array)."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    return tree, tuple(_leaf_signature(x) for x in leaves)


def _leaf_signature(x) -> tuple:
    if isinstance(x, jax.ShapeDtypeStruct):
        return (x.shape, x.dtype, x.sharding)
    committed = getattr(x, "committed", False)
    return (jnp.shape(x), jnp.result_type(x), x.sharding if committed else None)


class Ahead:
    """A jitted function and its program for one argument signature, compiling in a
    thread; calls with that signature run the compiled program.

    ``times``: `time.perf_counter` when the work was asked for, began, had lowered the
    function (traced it and emitted its StableHLO) and had compiled it (`benchmarks/
    startup.py` reads them)."""

    def __init__(self, jitted, args: tuple):
        self.jitted = jitted
        self.signature = signature(*args)
        self.times = {"asked": time.perf_counter()}
        self.future = _executor().submit(self._compile, args)

    def _compile(self, args):
        self.times["began"] = time.perf_counter()
        lowered = self.jitted.lower(*args)
        self.times["lowered"] = time.perf_counter()
        compiled = lowered.compile()
        self.times["compiled"] = time.perf_counter()
        return compiled

    def done(self) -> bool:
        return self.future.done()

    def wait(self):
        """The compiled program (None where its compilation failed)."""
        try:
            return self.future.result()
        except Exception:
            return None

    def __call__(self, *args):
        compiled = self.wait()
        if compiled is None or signature(*args) != self.signature:
            return self.jitted(*args)
        return compiled(*args)


def compile_ahead(jitted, *args: Any) -> Ahead:
    """Start compiling ``jitted`` for ``args`` in a worker thread (at most `WORKERS` at
    once, in the order asked)."""
    return Ahead(jitted, args)


def wait(futures) -> None:
    """Wait for ``futures`` to end, whatever their outcome: a process must not exit
    while a thread of its is inside XLA's compiler ("terminate called ...", SIGABRT)."""
    concurrent.futures.wait(list(futures))


def abstract(tree, sharding=None):
    """``tree`` as `jax.ShapeDtypeStruct`s placed on ``sharding`` (for `compile_ahead`)."""
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), tree)
