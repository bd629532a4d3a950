"""Training over several processes (hosts, or several GPUs each with its own process).

Every process runs the same data-parallel program (`navjax.training.Trainer` with
``train.devices=0``: all devices of all processes); JAX's distributed runtime connects
them and the gradient averages cross processes. Each process steps the environments
and holds the replay of its own devices. Process 0 prints the progress and exports the
policy; there is no run folder, checkpoint or resume in this mode (use
`navjax.training.train` on one host for those).

    # on each of N hosts (or N processes of one host), with its own --process-id:
    python -m navjax.distributed --coordinator HOST0:5511 --num-processes N \\
        --process-id I --out policies/run [key=value ...]

On CPUs the processes exchange gradients through gloo.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import numpy as np

from navjax import config as config_lib
from navjax.policy import save_policy
from navjax.training.distributed import check_coordinator, initialize, local_value, train

__all__ = ["check_coordinator", "initialize", "local_value", "main", "train"]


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
        _write(args, cfg, actor, summaries)
    jax.distributed.shutdown()
    return 0


def _write(args, cfg, actor, summaries) -> None:
    """Process 0's outputs: the actor and the summaries as arrays, and the policy."""
    if args.arrays:
        flat = {jax.tree_util.keystr(p): v for p, v in jax.tree_util.tree_leaves_with_path(actor)}
        for key in summaries[0]:
            if key != "first_nonfinite":
                flat[f"summary/{key}"] = np.stack([s[key] for s in summaries])
        np.savez(args.arrays, **flat)
    if args.out:
        save_policy(Path(args.out), cfg, actor)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
