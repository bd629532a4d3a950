"""XLA settings applied by navjax's entry points before JAX starts.

- ``--xla_force_host_platform_device_count=<cores>``: one JAX device per core, so
  that programs can shard environments across cores (`jax.pmap`). On a 2-core machine
  this runs the environment about 1.5x faster than one device whose every kernel is
  split across both cores. Single-device programs are unaffected.
- ``--xla_cpu_prefer_vector_width=512``: XLA's CPU compiler prefers 256-bit vectors
  by default; on CPUs with AVX-512 the wider vectors speed up the LiDAR loop.
- JAX's persistent compilation cache in ``~/.cache/navjax/xla/<cpu>`` (or
  ``$NAVJAX_CACHE_DIR/<cpu>``; ``<cpu>`` names the processor and its instruction set,
  so that a cache shared between machines never hands one CPU another's code), at most
  2 GB, least recently used first out: a program compiled once, by any process, loads
  in a fraction of its compile time afterwards (the smoke run's training chunk: 8 s
  to compile, 2 s to load).

Flags are appended to ``XLA_FLAGS`` only where the user has not set them, and only
before JAX's backend starts; ``NAVJAX_XLA_DEFAULTS=0`` leaves ``XLA_FLAGS`` alone.
The cache is left alone where ``JAX_COMPILATION_CACHE_DIR`` is set already, and off
with ``NAVJAX_COMPILATION_CACHE=0``.
"""

from __future__ import annotations

import collections
import functools
import os
import sys

import numpy as np

# How often each counted function has been traced (compiled) in this process: tests
# hold navjax to its promises of one compile per program with it.
TRACES: collections.Counter = collections.Counter()


def counted(name: str):
    """Decorate a function that is jitted so that each trace of it counts in TRACES."""

    def wrap(fn):
        @functools.wraps(fn)
        def inner(*args, **kwargs):
            TRACES[name] += 1
            return fn(*args, **kwargs)

        return inner

    return wrap


# How often each jitted function has been lowered to an XLA program in this process,
# by module name (``jit_chunk``): a retrace counts, and so does a new placement of the
# same arguments, which TRACES does not see.
LOWERINGS: collections.Counter = collections.Counter()
_LOWERING_EVENT = "/jax/core/compile/jaxpr_to_mlir_module_duration"
_watching = False


def _count_lowering(event: str, duration: float, **kwargs) -> None:
    if event == _LOWERING_EVENT:
        LOWERINGS[kwargs.get("fun_name")] += 1


def watch_lowerings() -> None:
    """Start counting lowerings in LOWERINGS (once per process)."""
    global _watching
    if not _watching:
        from jax import monitoring

        monitoring.register_event_duration_secs_listener(_count_lowering)
        _watching = True


# Random draws of several dimensions ---------------------------------------------------
# JAX's (partitionable) threefry indexes every dimension of a draw's shape, and XLA's CPU
# compiler takes several times longer on a (4, 150, 2) draw than on a flat one of 1,200
# values, which are the same numbers. Every multi-dimensional draw of the training and
# evaluation programs goes through these.


def uniform(key, shape, dtype=None, minval=0.0, maxval=1.0):
    """``jax.random.uniform(key, shape, dtype, minval, maxval)``, drawn flat."""
    import jax
    import jax.numpy as jnp

    shape = tuple(shape)
    dtype = dtype or jnp.float32
    if len(shape) <= 1:
        return jax.random.uniform(key, shape, dtype, minval, maxval)
    flat = (int(np.prod(shape)),)
    lo = jnp.broadcast_to(jnp.asarray(minval, dtype), shape).reshape(flat)
    hi = jnp.broadcast_to(jnp.asarray(maxval, dtype), shape).reshape(flat)
    return jax.random.uniform(key, flat, dtype, lo, hi).reshape(shape)


def normal(key, shape, dtype=None):
    """``jax.random.normal(key, shape, dtype)``, drawn flat."""
    import jax
    import jax.numpy as jnp

    shape = tuple(shape)
    dtype = dtype or jnp.float32
    if len(shape) <= 1:
        return jax.random.normal(key, shape, dtype)
    return jax.random.normal(key, (int(np.prod(shape)),), dtype).reshape(shape)


def _all_reduce(reduce, tree):
    """``reduce`` (``jax.lax.psum`` or ``pmean`` over an axis) of every leaf of ``tree``,
    as one all-reduce of the leaves raveled and joined, per dtype. XLA's CPU backend
    reduces each operand of a tuple all-reduce on its own, between devices and between
    processes: the default learner's 12 arrays took 11.3 ms over two processes that way,
    1.9 ms joined (`benchmarks/all_reduce.py`, docs/cluster.md). The sums are the same
    numbers, element by element."""
    import jax
    import jax.numpy as jnp

    leaves, treedef = jax.tree.flatten(tree)
    groups: dict = {}
    for i, leaf in enumerate(leaves):
        groups.setdefault(jnp.result_type(leaf), []).append(i)
    out = list(leaves)
    for members in groups.values():
        joined = reduce(jnp.concatenate([jnp.ravel(leaves[i]) for i in members]))
        at = 0
        for i in members:
            size = int(np.prod(jnp.shape(leaves[i])))
            out[i] = joined[at : at + size].reshape(jnp.shape(leaves[i]))
            at += size
    return jax.tree.unflatten(treedef, out)


def pmean(tree, axis_name: str):
    """``jax.lax.pmean(tree, axis_name)`` in one all-reduce per dtype (`_all_reduce`)."""
    import jax

    return _all_reduce(lambda x: jax.lax.pmean(x, axis_name), tree)


def psum(tree, axis_name: str):
    """``jax.lax.psum(tree, axis_name)`` in one all-reduce per dtype (`_all_reduce`)."""
    import jax

    return _all_reduce(lambda x: jax.lax.psum(x, axis_name), tree)


def cpu_flags() -> tuple[str, ...]:
    return (
        f"--xla_force_host_platform_device_count={os.cpu_count() or 1}",
        "--xla_cpu_prefer_vector_width=512",
    )


CACHE_MAX_BYTES = 2 * 1024**3
# Programs that compile faster than this are not worth a cache entry.
CACHE_MIN_COMPILE_SECONDS = 1.0


def cpu_fingerprint() -> str:
    """A short name for this processor and its instruction set (cache folder name)."""
    import hashlib
    import platform
    from pathlib import Path

    text = platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("model name", "flags", "Features")):
                text += line
                if line.startswith(("flags", "Features")):
                    break
    except OSError:
        text += platform.processor()
    return f"{platform.machine()}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def _cache_folder():
    """This processor's folder of the compilation cache (whether or not it is on)."""
    from pathlib import Path

    root = os.environ.get("NAVJAX_CACHE_DIR") or str(Path.home() / ".cache" / "navjax" / "xla")
    return Path(root) / cpu_fingerprint()


def configure_cache() -> str | None:
    """Turn on JAX's persistent compilation cache (see the module docstring).

    Returns the cache folder, or None where it stays off (disabled, set by the user
    already, or the folder cannot be made). Read and write failures of the cache (a
    full disk, an entry torn by a killed process) only cost a compilation, so JAX's
    warnings about them are silenced. (JAX does not rewrite an entry it could not
    read: after a full disk, ``rm -r ~/.cache/navjax/xla`` gives such programs their
    cache back.)
    """
    import warnings

    # Also where the cache was set up by the user (or a parent process): an entry that
    # cannot be read or written costs a compilation, and the run is no worse for it.
    warnings.filterwarnings("ignore", message="Error (reading|writing) persistent compilation")
    if os.environ.get("NAVJAX_COMPILATION_CACHE", "1") == "0":
        return None
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return None
    folder = _cache_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    settings = {
        "jax_compilation_cache_dir": str(folder),
        "jax_persistent_cache_min_compile_time_secs": CACHE_MIN_COMPILE_SECONDS,
        "jax_persistent_cache_min_entry_size_bytes": 0,
    }
    try:
        import filelock  # noqa: F401  (JAX needs it to bound the cache)

        settings["jax_compilation_cache_max_size"] = CACHE_MAX_BYTES
    except ImportError:
        pass
    for name, value in settings.items():
        env = name.upper()
        value = type(value)(os.environ.setdefault(env, str(value)))  # child processes too
        if "jax" in sys.modules:  # JAX reads the environment at import: update it live
            import jax

            jax.config.update(name, value)
    return str(folder)


def backend_started() -> bool:
    """Whether JAX's backend has started in this process (its XLA flags are then read);
    True where that cannot be told."""
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):
        return True


def configure_cpu() -> bool:
    """Append navjax's CPU flags to XLA_FLAGS and turn on the compilation cache.
    Returns whether any flag was added."""
    configure_cache()
    if os.environ.get("NAVJAX_XLA_DEFAULTS", "1") == "0":
        return False
    if backend_started():
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    extra = [f for f in cpu_flags() if f.split("=")[0] not in flags]
    if extra:
        os.environ["XLA_FLAGS"] = " ".join([flags, *extra]).strip()
    return bool(extra)


@functools.cache
def _square():
    """One jitted x @ x for the process: a second measurement compiles nothing new."""
    import jax

    return jax.jit(lambda x: x @ x)


# This process's latest matmul measurement of each size: (time.monotonic(), GFLOP/s).
_MEASURED: dict[tuple[int, int], tuple[float, float]] = {}


def _shared_measurement(n: int, repeats: int):
    """Where the processes of this machine keep their latest matmul measurement of a
    size (in the compilation cache's folder), and what it must have been measured on;
    None where the cache is off."""
    import socket

    import jax

    if os.environ.get("NAVJAX_COMPILATION_CACHE", "1") == "0":
        return None
    on = {
        "host": socket.gethostname(),
        "devices": [d.device_kind for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
    return _cache_folder() / f"matmul-{n}-{repeats}.json", on


def _read_shared(n: int, repeats: int, max_age_s: float) -> float | None:
    """Another process's measurement of this size on this machine (`_shared_measurement`)
    at most ``max_age_s`` seconds old, or None."""
    import json
    import time

    where = _shared_measurement(n, repeats)
    if where is None:
        return None
    try:
        kept = json.loads(where[0].read_text())
        age = time.time() - float(kept["at"])
        if kept["on"] == where[1] and 0 <= age <= max_age_s:
            return float(kept["gflops"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return None


def _write_shared(n: int, repeats: int, gflops: float) -> None:
    import json
    import tempfile
    import time
    from pathlib import Path

    where = _shared_measurement(n, repeats)
    if where is None:
        return
    path, on = where
    text = json.dumps({"at": time.time(), "gflops": gflops, "on": on})
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError:  # a full disk: the measurement stays this process's own
        Path(tmp).unlink(missing_ok=True)


def matmul_gflops(n: int = 2048, repeats: int = 5, max_age_s: float = 0.0) -> float:
    """Measured float32 matmul speed of the default device, GFLOP/s: the best of
    ``repeats`` timed (n x n) @ (n x n) products, compilation excluded.

    max_age_s: return a measurement of the same size at most that many seconds old
    instead of measuring again (0: always measure): this process's own, or one that
    another process of this machine made on the same devices with the same XLA options
    (kept in the compilation cache's folder; not where the cache is off)."""
    import time

    import jax
    import jax.numpy as jnp

    last = _MEASURED.get((n, repeats))
    if max_age_s > 0 and last is not None and time.monotonic() - last[0] <= max_age_s:
        return last[1]
    if max_age_s > 0 and (shared := _read_shared(n, repeats, max_age_s)) is not None:
        return shared
    a = jax.random.normal(jax.random.key(0), (n, n), jnp.float32)
    f = _square()
    f(a).block_until_ready()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(a).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    gflops = 2 * n**3 / best / 1e9
    _MEASURED[(n, repeats)] = (time.monotonic(), gflops)
    _write_shared(n, repeats, gflops)
    return gflops


def machine(gflops: bool = True, max_age_s: float = 0.0) -> dict:
    """What the figures of a benchmark were measured on, with the measured f32 matmul
    GFLOP/s (so that figures from different machines can be compared); ``max_age_s``
    as for `matmul_gflops`."""
    import platform
    from pathlib import Path

    import jax

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "python": sys.version.split()[0],
        **({"matmul_gflops": round(matmul_gflops(max_age_s=max_age_s), 1)} if gflops else {}),
    }
