"""Several processes as one run: joining JAX's distributed runtime (`initialize`, after
`check_coordinator` has found process 0 listening), and `train`, the data-parallel
program over all devices of all processes, whose gradient averages cross processes.
Each process steps its own environments and holds its own devices' replay; there is no
run folder here. The command is `navjax.distributed`.
"""

from __future__ import annotations

import time
from typing import Any

import jax
import numpy as np

from navjax import config as config_lib
from navjax.spec import resolve
from navjax.training.trainer import Trainer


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


def train(cfg: config_lib.Config, chunks: int | None = None, say=print) -> tuple[Any, list]:
    """Train ``cfg`` over all devices of all processes for ``chunks`` chunks (default:
    the config's total_env_steps); returns the learner's actor parameters (numpy) and
    the per-chunk summaries (numpy), the same in every process."""
    trainer = Trainer(resolve(cfg))
    total = trainer.num_chunks if chunks is None else chunks
    shard = trainer.sharding(batch_axes=0)
    init = jax.jit(trainer.init, out_shardings=shard)
    chunk = jax.jit(trainer.chunk, donate_argnums=0)
    t0 = time.perf_counter()
    rs = init(jax.random.key(cfg.seed))
    summaries = []
    for k in range(1, total + 1):
        rs, summary = chunk(rs)
        summary = jax.tree.map(local_value, summary)
        summaries.append(summary)
        if jax.process_index() == 0:
            rate = 100.0 * summary["successes"] / max(1, summary["episodes"])
            say(
                f"chunk {k}/{total}: {int(summary['env_steps']):,} env steps, "
                f"success {rate:.0f}% of {int(summary['episodes'])} episodes, "
                f"{time.perf_counter() - t0:.0f} s"
            )
    # Each device's copy of the learner is the same; take this process's first one.
    agent = trainer.replica(jax.tree.map(local_value, rs.agent))
    return trainer.agent.actor_params(agent), summaries
