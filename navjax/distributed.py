"""Training over several processes (hosts, or several GPUs each with its own process).

Every process runs the same data-parallel program (`navjax.train.Trainer` with
``train.devices=0``: all devices of all processes); JAX's distributed runtime connects
them and the gradient averages cross processes. Each process steps the environments
and holds the replay of its own devices. Process 0 prints the progress and exports the
policy; there is no run folder, checkpoint or resume in this mode (use
`navjax.runner` on one host for those).

    # on each of N hosts (or N processes of one host), with its own --process-id:
    python -m navjax.distributed --coordinator HOST0:5511 --num-processes N \\
        --process-id I --out policies/run [key=value ...]

On CPUs the processes exchange gradients through gloo.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from navjax import config as config_lib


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
    from navjax.train import Trainer

    trainer = Trainer(cfg)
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


def main(argv: list[str] | None = None) -> int:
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
    ap.add_argument("--chunks", type=int, help="chunks to train (default: the config's)")
    ap.add_argument("--out", help="process 0 exports the policy here")
    ap.add_argument("--arrays", help="process 0 writes the actor and summaries here (.npz)")
    ap.add_argument("overrides", nargs="*", help="key=value overrides")
    args = ap.parse_args(argv)
    if not 0 <= args.process_id < args.num_processes:
        print(
            f"error: --process-id {args.process_id} must be in [0, {args.num_processes})",
            file=sys.stderr,
        )
        return 2
    problem = check_coordinator(args.coordinator, args.process_id, args.timeout)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    # Before the config: checking it builds arrays, which starts JAX's backend.
    try:
        initialize(args.coordinator, args.num_processes, args.process_id, args.timeout)
    except Exception as err:  # unreachable coordinator, a port in use, a timeout
        first = (str(err).strip().splitlines() or [type(err).__name__])[0][:300]
        print(f"error: cannot join the processes at {args.coordinator}: {first}", file=sys.stderr)
        return 2
    try:
        cfg = config_lib.load(args.config, ["train.devices=0", *args.overrides])
        config_lib.resolve_devices(cfg)
    except config_lib.ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    actor, summaries = train(cfg, args.chunks)
    if jax.process_index() == 0:
        if args.arrays:
            flat = {
                jax.tree_util.keystr(p): v for p, v in jax.tree_util.tree_leaves_with_path(actor)
            }
            for key in summaries[0]:
                if key != "first_nonfinite":
                    flat[f"summary/{key}"] = np.stack([s[key] for s in summaries])
            np.savez(args.arrays, **flat)
        if args.out:
            from navjax.policy import save_policy

            save_policy(Path(args.out), cfg, actor)
            print(f"wrote {args.out}")
    jax.distributed.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
