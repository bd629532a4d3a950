"""Programs kept traced and lowered between processes.

JAX's persistent compilation cache (`navjax.xla.configure_cache`) keeps what XLA
compiled, but finds it by the program's StableHLO: every process still traces the
program and lowers it, which for a run's init and chunk takes longer than loading
both from the cache. `lower` keeps the lowered program itself, as a `jax.export`
artifact in ``programs/`` beside that cache, under a key of everything that decides it:
navjax's own files, the versions of the libraries it traces through, the program's
config identity and name, its arguments' shapes, dtypes and placements, and the
settings of JAX and XLA. A process that finds the key loads the program instead of
tracing it; one that does not traces it (through `jax.export`) and keeps it.

The program compiled is the same either way: the exported StableHLO, called from a
jitted function of the original arguments, whether just exported or loaded, so a run
and its resume in another process run the same program. The store is off where the
compilation cache is, for programs over several devices or processes, and with
``NAVJAX_PROGRAM_STORE=0``. An entry that cannot be read (torn, or of another JAX)
costs a trace, never a run; one that cannot be written is skipped.

An entry holds the exported program and its outputs' tree (pickled). Trust it as the
compilation cache beside it, whose entries are machine code: only the user's own
processes should write either folder.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pickle
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax

from navjax.ahead import signature
from navjax.xla import TRACES

# The libraries a program's trace runs through: another version of any is another key.
TRACED_THROUGH = ("jax", "jaxlib", "flax", "optax", "chex", "numpy", "ml_dtypes", "mujoco")
# Entries kept; the least recently used beyond these are removed.
MAX_ENTRIES = 64
_SUFFIX = ".jaxprog"
PACKAGE = Path(__file__).resolve().parent


def folder() -> Path | None:
    """Where programs are kept (``programs/`` in the compilation cache's folder), or
    None where the store is off."""
    if os.environ.get("NAVJAX_PROGRAM_STORE", "1") == "0":
        return None
    cache = jax.config.jax_compilation_cache_dir
    return Path(cache) / "programs" if cache else None


@functools.cache
def code_digest() -> str:
    """A digest of navjax's own files and of the versions of what its programs trace
    through: a change of either is a change of every key."""
    from importlib import metadata

    h = hashlib.sha256(sys.version.encode())
    for name in TRACED_THROUGH:
        try:
            h.update(f"{name}={metadata.version(name)};".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{name}=-;".encode())
    for path in sorted(PACKAGE.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            h.update(str(path.relative_to(PACKAGE)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def _files_in(value: Any, h) -> None:
    """Hash the contents of every file the identity names (a scene file's obstacles
    are part of the program, not only its name)."""
    if isinstance(value, dict):
        for k in sorted(value):
            _files_in(value[k], h)
    elif isinstance(value, list | tuple):
        for v in value:
            _files_in(v, h)
    elif isinstance(value, str) and len(value) < 4096:
        try:
            if os.path.isfile(value):
                h.update(Path(value).read_bytes())
        except OSError:
            h.update(b"unreadable")


def _leaf(x) -> str:
    sharding = getattr(x, "sharding", None)
    if sharding is not None and not getattr(x, "committed", True):
        sharding = None  # an uncommitted array: where it lies does not decide the program
    weak = getattr(x, "weak_type", False)
    return f"{jax.numpy.shape(x)}:{jax.numpy.result_type(x)}:{weak}:{sharding!r}"


def eligible(args: Sequence[Any]) -> bool:
    """Whether programs of these arguments can be kept: one process, one device."""
    if jax.process_count() > 1:
        return False
    for x in jax.tree.leaves(args):
        sharding = getattr(x, "sharding", None)
        if sharding is not None and len(sharding.device_set) > 1:
            return False
    return True


def key(name: str, identity: Any, args: Sequence[Any], options: dict) -> str:
    """The key of the program ``name`` of a config ``identity`` for ``args``."""
    leaves, tree = jax.tree.flatten(tuple(args))
    settings = {
        k: v
        for k, v in jax.config.values.items()
        if isinstance(v, bool | int | float | str | type(None))
    }
    prefixes = ("JAX_", "XLA_", "NAVJAX_")
    environment = {k: v for k, v in os.environ.items() if k.startswith(prefixes)}
    text = json.dumps(
        {
            "code": code_digest(),
            "name": name,
            "identity": identity,
            "tree": str(tree),
            "leaves": [_leaf(x) for x in leaves],
            "options": options,
            "jax": settings,
            "environment": environment,
            "devices": str(jax.devices()[0].device_kind),
        },
        sort_keys=True,
        default=str,
    )
    h = hashlib.sha256(text.encode())
    _files_in(identity, h)
    return f"{name}-{h.hexdigest()[:40]}"


def _read(path: Path):
    """(exported, output tree) of an entry, or None where it cannot be used."""
    try:
        blob, out_tree = pickle.loads(path.read_bytes())
        exported = jax.export.deserialize(bytearray(blob))
        os.utime(path)  # recently used
        return exported, out_tree
    except Exception:  # missing, torn, or written by another JAX: trace instead
        return None


def _write(path: Path, exported, out_tree) -> None:
    tmp = path.with_name(f".tmp-{path.name}-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(pickle.dumps((bytes(exported.serialize()), out_tree)))
        os.replace(tmp, path)
        _trim(path.parent)
    except Exception:  # a full disk, a folder not ours, a tree that will not pickle
        tmp.unlink(missing_ok=True)


def _trim(where: Path) -> None:
    entries = sorted(where.glob(f"*{_SUFFIX}"), key=lambda p: p.stat().st_mtime)
    for old in entries[:-MAX_ENTRIES]:
        old.unlink(missing_ok=True)


def _export(fn: Callable, args: Sequence[Any]):
    """``fn`` traced and lowered for ``args`` as a `jax.export` artifact of a function
    of the arguments' leaves (so that no tree type needs registering), and the tree of
    its outputs."""
    leaves, in_tree = jax.tree.flatten(tuple(args))
    out = {}

    def flat(*xs):
        outs, out["tree"] = jax.tree.flatten(fn(*jax.tree.unflatten(in_tree, xs)))
        return outs

    specs = [jax.ShapeDtypeStruct(jax.numpy.shape(x), jax.numpy.result_type(x)) for x in leaves]
    return jax.export.export(jax.jit(flat))(*specs), out["tree"]


class Program:
    """A jitted function whose programs go through the store: ``lower`` and calls load
    a kept program or trace and keep it; ``eval_shape`` reads a kept program's outputs
    without tracing. ``trace``, and calls inside another transformation, trace ``fn``."""

    def __init__(
        self,
        fn: Callable,
        name: str,
        identity: Any,
        donate_argnums: tuple[int, ...] = (),
        compiler_options: dict | None = None,
    ):
        self.fn, self.name, self.identity = fn, name, identity
        self.donate_argnums, self.compiler_options = donate_argnums, compiler_options
        self.jitted = jax.jit(fn, donate_argnums=donate_argnums, compiler_options=compiler_options)
        self._entries: dict = {}
        self._compiled: dict = {}
        self._lock = threading.Lock()

    def _path(self, args) -> Path | None:
        where = folder()
        if where is None or not eligible(args):
            return None
        options = {"donate": list(self.donate_argnums), "compiler": self.compiler_options or {}}
        return where / f"{key(self.name, self.identity, args, options)}{_SUFFIX}"

    def _entry(self, args, make: bool):
        """(exported, output tree) for ``args``: kept in this process, read from the
        store, or (with ``make``) traced and kept; None where the store is off."""
        sig = signature(*args)
        with self._lock:
            if sig in self._entries:
                return self._entries[sig]
            path = self._path(args)
            if path is None:
                return None
            entry = _read(path)
            if entry is not None:
                TRACES[self.name] += 1  # made once in this process, as a trace would
            elif make:
                try:
                    entry = _export(self.fn, args)
                except Exception:  # what jax.export cannot keep (a host callback, ...):
                    entry = None  # the plain jit, which raises the program's own errors
                else:
                    _write(path, *entry)
            else:
                return None
            self._entries[sig] = entry
            return entry

    def lower(self, *args):
        entry = self._entry(args, make=True)
        if entry is None:
            return self.jitted.lower(*args)
        exported, out_tree = entry

        def call(*xs):
            return jax.tree.unflatten(out_tree, exported.call(*jax.tree.leaves(xs)))

        jitted = jax.jit(
            call, donate_argnums=self.donate_argnums, compiler_options=self.compiler_options
        )
        return jitted.lower(*args)

    def trace(self, *args):
        return self.jitted.trace(*args)

    def eval_shape(self, *args):
        """The outputs' shapes and dtypes, from the kept program (made here where there
        is none: `lower` then reuses it instead of tracing again)."""
        entry = self._entry(args, make=True)
        if entry is None:
            return jax.eval_shape(self.jitted, *args)
        exported, out_tree = entry
        shapes = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in exported.out_avals]
        return jax.tree.unflatten(out_tree, shapes)

    def __call__(self, *args):
        if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(args)):
            # Inside another trace (``jax.eval_shape``, a vmap): traced there; a nested
            # jit may not carry compiler options.
            return (self.fn if self.compiler_options else self.jitted)(*args)
        sig = signature(*args)
        compiled = self._compiled.get(sig)
        if compiled is None:
            compiled = self._compiled[sig] = self.lower(*args).compile()
        return compiled(*args)
