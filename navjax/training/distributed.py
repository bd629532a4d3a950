"""Several processes as one run: joining JAX's distributed runtime (`initialize`, after
`check_coordinator` has found process 0 listening), and `train`, the run loop over all
devices of all processes, whose gradient averages cross processes. Each process steps
its own environments and holds its own devices' replay; process 0 writes the run
folder. The command is `navjax.distributed`.

Processes of one host share their compiled programs (`share_programs`): process 0
compiles each program of all processes and hands it to the others, and JAX's
persistent compilation cache keeps it for the next run of the same processes; each
process keeps there the programs of its own devices alone.
"""

from __future__ import annotations

import dataclasses
import os

import jax
import numpy as np

from navjax import config as config_lib
from navjax.coordinator import check_coordinator as check_coordinator  # re-exported
from navjax.training import loop
from navjax.training.loop import RunResult


def initialize(coordinator: str, num_processes: int, process_id: int, timeout: int = 300) -> None:
    """Join the distributed runtime (before any other JAX call of the process), waiting
    at most ``timeout`` seconds for the others. CPU devices exchange through gloo;
    accelerators use their own collectives."""
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=coordinator,
        num_processes=num_processes,
        process_id=process_id,
        initialization_timeout=timeout,
    )
    share_programs(process_id, num_processes, timeout)


def share_programs(process_id: int, num_processes: int, timeout: int = 300) -> bool:
    """Let the processes share their compiled programs, where all of them run on one
    host's CPUs with one compilation cache folder and the same XLA options; returns
    whether they do.

    JAX hands a program compiled by process 0 to the others (its
    ``jax_share_binary_between_hosts``) where every process finds it under the same
    cache key, but on CPUs its key holds a description of the processor's devices that
    differs from process to process: each process would compile every program itself
    and find none of process 0's cache entries. Here the key describes the program's
    devices by their ids and processes instead, the same in every process. Only within
    one host: another host's processor may not run this one's code, and another cache
    folder may hold a program this one lacks (process 0 would load it while the others
    wait for it to be handed over). Called by `initialize`, by every process."""
    import socket

    from jax._src import cache_key, distributed

    from navjax import xla

    xla.configure_cache()
    folder = jax.config.jax_compilation_cache_dir
    client = distributed.global_state.client
    if client is None or not hasattr(cache_key, "_hash_accelerator_config"):
        return False
    flags = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split() if "device_count" not in f)
    backend = jax.default_backend()
    here = f"{socket.gethostname()}|{backend}|{xla.cpu_fingerprint()}|{folder}|{flags}"
    client.key_value_set(f"navjax/host/{process_id}", here)
    wait_ms = timeout * 1000
    hosts = {
        client.blocking_key_value_get(f"navjax/host/{i}", wait_ms) for i in range(num_processes)
    }
    if not folder or hosts != {here} or backend != "cpu":
        return False
    cache_key._hash_accelerator_config = _hash_devices
    jax.config.update("jax_share_binary_between_hosts", True)
    if process_id != 0:
        _write_own_programs()
    return True


def _write_own_programs() -> None:
    """Let this process (not process 0) keep the programs of its own devices alone in
    the persistent cache. JAX writes the cache from process 0 only, so each other
    process compiled its own programs (its init, its held-out evaluation) again in every
    run. Their keys name this process's devices (`_hash_devices`), so no two processes
    write one entry; a program over several processes' devices is still process 0's to
    compile and write."""
    import inspect

    from jax._src import compilation_cache, compiler

    original = compiler._cache_write
    known = ["cache_key", "compile_time_secs", "module_name", "backend", "executable"]
    if getattr(original, "navjax_own", False) or not hasattr(
        compilation_cache, "put_executable_and_time"
    ):
        return
    if list(inspect.signature(original).parameters)[:5] != known:  # another JAX: as it is
        return

    def write(cache_key, compile_time_secs, module_name, backend, executable, host_callbacks):
        slow = compile_time_secs >= jax.config.jax_persistent_cache_min_compile_time_secs
        if slow and not host_callbacks:
            try:
                compilation_cache.put_executable_and_time(
                    cache_key, module_name, executable, backend, int(compile_time_secs)
                )
            except Exception:  # a cache that cannot be written costs a compile, no more
                pass

    write.navjax_own = True
    compiler._cache_write = write


def _hash_devices(hash_obj, devices: np.ndarray) -> None:
    """A program's devices in its cache key, alike in every process of one host."""
    for d in devices.flat:
        hash_obj.update(f"{d.platform}:{d.device_kind}:{d.id}:{d.process_index};".encode())


def local_value(x: jax.Array) -> np.ndarray:
    """The host copy of a value every device holds alike (replicated or a learner)."""
    return np.asarray(x.addressable_shards[0].data)


def train(cfg: config_lib.Config, **kwargs) -> RunResult:
    """Train ``cfg`` over all devices of all processes: `navjax.training.train` with
    ``train.devices=0``, called by every process alike (the same config and arguments;
    a folder visible to every process as ``run_dir``). Process 0 writes the run
    folder; each process checkpoints its own share (`navjax.training.processes`)."""
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, devices=0))
    return loop.train(cfg, **kwargs)
