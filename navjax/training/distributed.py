"""Several processes as one run: joining JAX's distributed runtime (`initialize`, after
`check_coordinator` has found process 0 listening), and `train`, the run loop over all
devices of all processes, whose gradient averages cross processes. Each process steps
its own environments and holds its own devices' replay; process 0 writes the run
folder. The command is `navjax.distributed`.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from navjax import config as config_lib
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


def check_coordinator(coordinator: str, process_id: int, timeout: float) -> str | None:
    """Why the distributed runtime could not start, or None. JAX's runtime aborts the
    process (with a C++ stack trace) when it cannot reach the coordinator, so this is
    asked first: process 0 must be able to listen on the port, the others to connect
    to it within ``timeout`` seconds."""
    import socket

    host, _, port = coordinator.rpartition(":")
    if not host or not port.isdigit():
        return f"--coordinator {coordinator!r} is not of the form HOST:PORT"
    if process_id == 0:
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(("", int(port)))
            except OSError as err:
                return f"process 0 cannot listen on port {port}: {err.strerror}"
        return None
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=2):
                return None
        except OSError as err:
            if time.monotonic() > deadline:
                return f"no coordinator answers at {coordinator} ({err.strerror or err})"
            time.sleep(0.5)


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
