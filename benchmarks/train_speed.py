"""Speed of the fused training program: env-steps/s and gradient updates/s.

Each setting is the fast recipe (``configs/fast.yaml``) with a few overrides. The benchmark
compiles one chunk, runs it once to warm up (with updates from the first step), then
times ``--chunks`` chunks and prints the rates; figures also go to a JSON file.

    python benchmarks/train_speed.py
    python benchmarks/train_speed.py --chunks 5 --settings "env.num_envs=64"
    python benchmarks/train_speed.py --settings "" --programs runner plain --rounds 3
    python benchmarks/train_speed.py --settings "" "train.devices=2" --rounds 3  # 1 vs 2 devices
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from navjax.xla import configure_cpu

configure_cpu()

import jax  # noqa: E402

from navjax import config, training  # noqa: E402
from navjax.train import make_train  # noqa: E402
from navjax.xla import machine  # noqa: E402

SETTINGS = (
    "",  # the shipped default: 32 envs, 2 x 64, batch 256, 2 updates per iteration, 5-step
    "train.devices=2",  # the same, data parallel over the two devices of the CPU
    # ours.yaml's learner (the settings that made results/): 2 x 128, one-step returns
    "agent.hidden=[128,128] agent.n_step=1",
    "agent.hidden=[128,128] agent.n_step=1 train.devices=2",
    "agent.hidden=[256,256]",
    "agent.batch_size=512",
    "train.updates_per_iter=1",
    "env.num_envs=128",
    "env.num_envs=128 train.updates_per_iter=8",
    "agent.crossq=true",  # CrossQ's critics
    "agent.critic_bins=51",  # distributional critics
    "agent.algo=td3",
    "agent.algo=ddpg",
    "env.num_envs=1 agent.hidden=[256,256] agent.batch_size=512 train.updates_per_iter=1",
)


def programs(cfg, kind: str):
    """(init state, a chunk with its episode pool drawn first) of a config: ``runner``
    is what the runner trains with (vmapped over one seed), ``plain`` the chunk on its
    own."""
    if kind == "runner":
        programs = training.programs(cfg)
        # Placed as the runner places it: one device, or split over the devices.
        home = training.compiled.home(programs.trainer)
        return jax.device_put(programs.init(jax.numpy.asarray([0])), home), programs.next_chunk
    trainer = make_train(cfg)
    chunk, pool = jax.jit(trainer.chunk, donate_argnums=0), jax.jit(trainer.pool)
    return jax.jit(trainer.init)(jax.random.key(0)), lambda rs: chunk(rs, pool(rs.key))


def measure(overrides: list[str], chunks: int, iters: int, kind: str = "runner") -> dict:
    cfg = config.load(
        None,
        [
            "train.learning_starts=0",
            f"train.iters_per_chunk={iters}",
            "agent.buffer_size=200000",
            *overrides,
        ],
    )
    rs, chunk = programs(cfg, kind)
    t0 = time.perf_counter()
    rs, m = chunk(rs)
    jax.block_until_ready(m)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    updates = 0
    for _ in range(chunks):
        rs, m = chunk(rs)
        updates += int(jax.numpy.sum(m["updates"]))
    jax.block_until_ready(m)
    dt = time.perf_counter() - t0
    steps = chunks * iters * cfg.env.num_envs
    return {
        "program": kind,
        "overrides": " ".join(overrides) or "(default)",
        "env_steps_per_s": steps / dt,
        "updates_per_s": updates / dt,
        "first_chunk_s": first,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--settings",
        nargs="+",
        default=list(SETTINGS),
        help="each a space-separated list of key=value overrides",
    )
    ap.add_argument("--chunks", type=int, default=3)
    ap.add_argument("--iters", type=int, default=500, help="iterations per chunk")
    ap.add_argument(
        "--programs",
        nargs="+",
        default=["runner"],
        choices=["runner", "plain"],
        help="runner: the vmapped program the runner trains with; plain: the bare chunk",
    )
    ap.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="measure every setting and program this often, in turn",
    )
    ap.add_argument("--out", default="results/train_speed.json")
    args = ap.parse_args(argv)
    info = machine()
    print(
        f"# {info['cpu']}, {info['cores']} cores, f32 matmul {info['matmul_gflops']:.0f} "
        f"GFLOP/s, jax {info['jax']} ({info['backend']})"
    )
    print(f"{'env-steps/s':>12} {'updates/s':>10} {'compile s':>10}  program  setting")
    rows = []
    # Each round measures every setting and program in turn, so that a machine whose
    # speed drifts during the benchmark moves all of them alike.
    for _ in range(args.rounds):
        for setting in args.settings:
            for kind in args.programs:
                row = measure(setting.split(), args.chunks, args.iters, kind)
                rows.append(row)
                print(
                    f"{row['env_steps_per_s']:>12,.0f} {row['updates_per_s']:>10,.0f} "
                    f"{row['first_chunk_s']:>10.1f}  {kind:<7}  {row['overrides']}",
                    flush=True,
                )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "machine": info,
                "rows": rows,
                "command": " ".join(
                    ["python", "benchmarks/train_speed.py", *(argv or sys.argv[1:])]
                ),
            },
            indent=2,
        )
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
