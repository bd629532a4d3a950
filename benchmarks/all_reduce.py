"""The gradients' all-reduce between processes: a tuple of leaves against one joined
array per dtype (`navjax.xla.pmean`).

Starts ``--processes`` processes of one CPU device each on this machine (JAX's
distributed runtime, gloo collectives), builds the learner of ``--config``, and in each
process times ``--iters`` averages of its actor's and critics' parameter trees (the
shapes of their gradients) inside one compiled loop, once with ``jax.lax.pmean`` of the
tree and once with ``navjax.xla.pmean``, ``--rounds`` times in turn. Prints the
milliseconds per average and writes ``--out`` with the machine and its f32 matmul
GFLOP/s.

    python benchmarks/all_reduce.py
    python benchmarks/all_reduce.py --config configs/smoke.yaml --iters 100
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WAYS = ("jax.lax.pmean", "navjax.xla.pmean")


def trees(config_path: str):
    """The learner's actor and critic parameters, as one tree."""
    import jax

    from navjax import config
    from navjax.agents import make_agent
    from navjax.spec import resolve

    cfg = config.load(config_path)
    agent = make_agent(cfg.agent, axis_name="d")
    state = agent.init(jax.random.key(0), resolve(cfg).params.observation_size, 2)
    return {"actor": state.actor, "critic": state.critic}


def child(args) -> None:
    import jax
    import numpy as np
    from jax.experimental import multihost_utils
    from jax.sharding import Mesh
    from jax.sharding import PartitionSpec as P

    from navjax import xla

    jax.distributed.initialize(f"localhost:{args.port}", args.processes, args.child)
    mesh = Mesh(jax.devices(), ("d",))
    params = trees(args.config)
    leaves = len(jax.tree.leaves(params))

    def spread(x):
        local = np.asarray(x)[None]
        return multihost_utils.host_local_array_to_global_array(local, mesh, P("d"))

    tree = jax.tree.map(spread, params)

    def program(average):
        def loop(t):
            t = jax.tree.map(lambda x: x[0], t)
            t = jax.lax.fori_loop(0, args.iters, lambda _, s: average(s, "d"), t)
            return jax.tree.map(lambda x: x[None], t)

        run = jax.shard_map(loop, mesh=mesh, in_specs=P("d"), out_specs=P("d"), check_vma=False)
        return jax.jit(run)

    programs = {WAYS[0]: program(jax.lax.pmean), WAYS[1]: program(xla.pmean)}
    for p in programs.values():
        jax.block_until_ready(p(tree))
    ms = {w: [] for w in WAYS}
    for _ in range(args.rounds):
        for way, p in programs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(p(tree))
            ms[way].append((time.perf_counter() - t0) / args.iters * 1e3)
    if args.child == 0:
        print(json.dumps({"leaves": leaves, "ms": ms}), flush=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "fast.yaml"))
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--iters", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "results" / "speed" / "all-reduce.json"))
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        child(args)
        return 0
    if args.processes < 2 or args.iters < 1 or args.rounds < 1:
        ap.error("--processes must be at least 2, --iters and --rounds at least 1")
    env = {k: v for k, v in os.environ.items() if k != "JAX_NUM_CPU_DEVICES"}
    flags = [f for f in env.get("XLA_FLAGS", "").split() if "device_count" not in f]
    env.update(XLA_FLAGS=" ".join([*flags, "--xla_force_host_platform_device_count=1"]))
    env.update(JAX_PLATFORMS="cpu", NAVJAX_XLA_DEFAULTS="0")
    port, me = free_port(), [sys.executable, __file__, "--config", args.config]
    me += ["--processes", str(args.processes), "--iters", str(args.iters)]
    me += ["--rounds", str(args.rounds), "--port", str(port)]
    procs = [
        subprocess.Popen([*me, "--child", str(i)], env=env, stdout=subprocess.PIPE, text=True)
        for i in range(args.processes)
    ]
    outs = [p.communicate(timeout=900)[0] for p in procs]
    if any(p.returncode for p in procs):
        print("error: a process of the benchmark failed (its output is above)", file=sys.stderr)
        return 1
    found = json.loads(outs[0].strip().splitlines()[-1])
    from navjax.xla import machine

    config = Path(args.config).resolve()
    shown = str(config.relative_to(ROOT)) if config.is_relative_to(ROOT) else str(config)
    record = {"config": shown, "processes": args.processes, "iters": args.iters}
    record.update(found, machine=machine())
    head = f"all-reduce of {found['leaves']} leaves, {args.processes} processes"
    print(f"| {head} | ms per average, median | each round |")
    print("| --- | ---: | --- |")
    for way in WAYS:
        runs = found["ms"][way]
        each = ", ".join(f"{x:.2f}" for x in runs)
        print(f"| `{way}` | {sorted(runs)[len(runs) // 2]:.2f} | {each} |")
    m = record["machine"]
    print(f"\n{m.get('cpu', '?')}, f32 matmul {m.get('matmul_gflops', 0):.0f} GFLOP/s")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
