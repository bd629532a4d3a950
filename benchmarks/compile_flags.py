"""XLA CPU options against compile time: does any make a run's programs compile sooner
without a slower chunk, and with the same trained bits?

Each option set runs in a process of its own with an empty compilation cache (the
cache is off), the sets taking turns round by round so that a slow spell of the
machine falls on all of them. A process appends the set to ``XLA_FLAGS`` (navjax adds
its own CPU flags after it, as for any user's flags), then compiles the run's init and
training chunk, trains ``--chunks`` chunks and hashes the state they end with. Printed
and written: each set's init and chunk compile seconds, the chunk's kernels, the median
seconds of a later chunk, and whether its state is bit for bit the one of navjax's own
flags (the first set, ``""``).

    python benchmarks/compile_flags.py                          # configs/fast.yaml
    python benchmarks/compile_flags.py --rounds 5 --flags "" xla_backend_optimization_level=1
    python benchmarks/compile_flags.py --config configs/fast-mjx.yaml
    python benchmarks/compile_flags.py --base xla_backend_optimization_level=1 \
        --flags xla_llvm_disable_expensive_passes=true    # sets on top of a base

Two kinds of option besides XLA's: ``jax_<name>=<value>`` sets JAX's own option (as
the environment variable ``JAX_<NAME>``), e.g. ``jax_default_prng_impl=rbg``; and
``threefry=unrolled`` lowers JAX's threefry random bits on the CPU as on other
platforms, unrolled, instead of as a loop of five rounds (JAX's CPU default; the same
bits). navjax itself uses neither; they answer whether the random draws' loops are
what its programs' compilation pays for.

    python benchmarks/compile_flags.py --flags jax_default_prng_impl=rbg threefry=unrolled

An option this XLA does not know is reported in one line. Writes ``--out`` (default
``results/speed/compile-flags.json``) with the machine and its f32 matmul GFLOP/s.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FLAGS = (
    "",
    "xla_backend_optimization_level=1",
    "xla_backend_optimization_level=0",
    "xla_llvm_disable_expensive_passes=true",
    "xla_backend_optimization_level=1 xla_llvm_disable_expensive_passes=true",
    "xla_cpu_use_fusion_emitters=false",
    "xla_cpu_prefer_vector_width=256",
)


def normalise(flags: str) -> str:
    """An option set as ``XLA_FLAGS`` spells it: each option with its leading ``--``
    (written without, so that the shell's arguments are not read as this script's)."""
    return " ".join(x if x.startswith("-") else f"--{x}" for x in flags.split())


def measure_here(config: str, chunks: int) -> dict:
    """In this process: compile the init and the chunk of ``config``, train ``chunks``
    chunks; the seconds, the kernels and a hash of the final state."""
    os.environ["NAVJAX_COMPILATION_CACHE"] = "0"
    from navjax.xla import configure_cpu

    configure_cpu()
    import jax
    import jax.numpy as jnp
    import numpy as np

    for name in filter(None, os.environ.get(JAX_OPTIONS_VARIABLE, "").split(",")):
        if name not in jax.config.values:
            sys.exit(f"Unknown option --{name}: JAX has no option of that name")
    variant = os.environ.get(THREEFRY_VARIABLE)
    if variant == "unrolled":
        unroll_threefry()
    elif variant is not None:
        sys.exit(f"Unknown option --threefry={variant} (known: --threefry=unrolled)")

    from navjax import config as config_lib
    from navjax import training
    from navjax.training import compiled

    cfg = config_lib.load(config)
    trainer, init, chunk, pool = training.programs(cfg)
    seeds = jnp.asarray([cfg.seed])
    t0 = time.perf_counter()
    init_program = init.trace(seeds).lower().compile()
    t1 = time.perf_counter()
    rs = jax.device_put(init_program(seeds), compiled.home(trainer))
    shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), rs)
    tp = time.perf_counter()
    pool_program = pool.trace(shapes.key).lower().compile()
    fresh = pool_program(rs.key)
    fresh_shapes = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), fresh
    )
    t2 = time.perf_counter()
    lowered = chunk.trace(shapes, fresh_shapes).lower()
    t3 = time.perf_counter()
    program = lowered.compile()
    t4 = time.perf_counter()
    seconds = []
    for _ in range(chunks):
        t = time.perf_counter()
        rs, _summary = program(rs, pool_program(rs.key))
        jax.block_until_ready(rs)
        seconds.append(time.perf_counter() - t)
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(rs):
        digest.update(np.asarray(leaf).tobytes())
    return {
        "init_compile_s": t1 - t0,
        "pool_compile_s": t2 - tp,
        "chunk_trace_lower_s": t3 - t2,
        "chunk_compile_s": t4 - t3,
        "kernels": (program.as_text() or "").count(" fusion("),
        "loops": (program.as_text() or "").count(" while("),
        "chunk_s": seconds,
        "state_sha256": digest.hexdigest()[:16],
    }


THREEFRY_VARIABLE = "NAVJAX_BENCH_THREEFRY"
JAX_OPTIONS_VARIABLE = "NAVJAX_BENCH_JAX_OPTIONS"  # the set's JAX options, to check


def unroll_threefry() -> None:
    """Lower threefry on the CPU unrolled, as JAX does on other platforms (JAX's private
    lowering rules: a benchmark's experiment, not something navjax does)."""
    from jax._src.interpreters import mlir
    from jax._src.random import threefry2x32 as threefry

    rule = threefry._threefry2x32_lowering_rule
    mlir.register_lowering(threefry.threefry2x32_p, rule, platform="cpu")


def environment(flags: str) -> dict[str, str]:
    """The variables a process measuring ``flags`` (normalised) runs with: XLA's options
    in ``XLA_FLAGS``, ``--jax_<name>=<value>`` as ``JAX_<NAME>``, ``--threefry=unrolled``
    for `unroll_threefry`."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    xla, jax_options = [], []
    for option in flags.split():
        name, _, value = option.removeprefix("--").partition("=")
        if name.startswith("jax_"):
            env[name.upper()] = value
            jax_options.append(name)
        elif name == "threefry":
            env[THREEFRY_VARIABLE] = value
        else:
            xla.append(option)
    if xla:
        env["XLA_FLAGS"] = " ".join(xla)
    env[JAX_OPTIONS_VARIABLE] = ",".join(jax_options)
    return env


def measure(config: str, chunks: int, flags: str) -> dict:
    """``measure_here`` in a fresh process with ``flags`` before navjax's own; a dict with
    ``error`` (one line) where the process failed."""
    env = environment(flags)
    me = [sys.executable, str(Path(__file__).resolve()), "--here", "--config", config]
    proc = subprocess.run(
        [*me, "--chunks", str(chunks)], cwd=ROOT, env=env, capture_output=True, text=True
    )
    if proc.returncode != 0:
        lines = [x for x in proc.stderr.strip().splitlines() if x.strip()] or ["(no output)"]
        known = [x for x in lines if "Unknown flag" in x]
        line = known[0].split("] ", 1)[-1] if known else lines[-1]
        return {"error": f"exited {proc.returncode}: {line}"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def summarise(runs: list[dict], reference: str | None) -> dict:
    """Median [min, max] over the rounds of each figure; a later chunk is every chunk but
    the first (which makes no updates for its first ``learning_starts`` steps)."""
    errors = [r["error"] for r in runs if "error" in r]
    if errors:
        return {"error": errors[0]}

    def spread(values):
        return [statistics.median(values), min(values), max(values)]

    later = [statistics.median(r["chunk_s"][1:] or r["chunk_s"]) for r in runs]
    hashes = {r["state_sha256"] for r in runs}
    return {
        "init_compile_s": spread([r["init_compile_s"] for r in runs]),
        "chunk_compile_s": spread([r["chunk_compile_s"] for r in runs]),
        "chunk_trace_lower_s": spread([r["chunk_trace_lower_s"] for r in runs]),
        "later_chunk_s": spread(later),
        "kernels": runs[0]["kernels"],
        "loops": runs[0].get("loops"),
        "deterministic": len(hashes) == 1,
        "same_bits": reference is not None and hashes == {reference},
        "state_sha256": sorted(hashes),
    }


def table(record: dict) -> str:
    def cell(v):
        return f"{v[0]:.2f} [{v[1]:.2f}, {v[2]:.2f}]"

    base = record.get("base")
    first = f"options before navjax's, after `{base}`" if base else "options before navjax's"
    own = "the base alone's" if base else "navjax's own"
    rows = [
        f"| {first} | init compile (s) | chunk compile (s) | later chunk (s) "
        f"| kernels | loops | same state as {own} |",
        "|---|---|---|---|---|---|---|",
    ]
    for flags, s in record["sets"].items():
        name = f"`{flags}`" if flags else ("(the base alone)" if base else "(none: navjax's own)")
        if "error" in s:
            rows.append(f"| {name} | {s['error']} | | | | | |")
            continue
        same = "yes" if s["same_bits"] else "no"
        rows.append(
            f"| {name} | {cell(s['init_compile_s'])} | {cell(s['chunk_compile_s'])} | "
            f"{cell(s['later_chunk_s'])} | {s['kernels']} | {s.get('loops')} | {same} |"
        )
    m = record["machine"]
    rows.append("")
    rows.append(
        f"`{shlex.join(['python', 'benchmarks/compile_flags.py', *record['argv']])}`"
        + f" · {m['cpu']}, {m['cores']} cores, f32 matmul {m.get('matmul_gflops')} GFLOP/s"
        + f" · median [min, max] over {record['rounds']} rounds, empty cache"
    )
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="configs/fast.yaml")
    ap.add_argument("--flags", nargs="+", default=list(DEFAULT_FLAGS),
                    help='XLA option sets, each one argument, options without their '
                         '"--" ("a=1 b=2"); "" is navjax\'s own')  # fmt: skip
    ap.add_argument("--base", default="",
                    help="options put before every set's, navjax's own included "
                         "(which then means the base alone)")  # fmt: skip
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--chunks", type=int, default=4, help="chunks each process trains")
    ap.add_argument("--out", default="results/speed/compile-flags.json")
    ap.add_argument("--here", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.here:
        print(json.dumps(measure_here(args.config, args.chunks)))
        return 0
    if not Path(args.config).is_file():
        print(f"error: --config {args.config!r}: no such file", file=sys.stderr)
        return 2
    if args.rounds < 1 or args.chunks < 2:
        print("error: --rounds must be >= 1 and --chunks >= 2", file=sys.stderr)
        return 2
    # navjax's own first: the reference of the state's bits.
    sets = list(dict.fromkeys(["", *map(normalise, args.flags)]))
    base = normalise(args.base)
    runs: dict[str, list[dict]] = {s: [] for s in sets}
    for r in range(args.rounds):
        for flags in sets:
            if runs[flags] and "error" in runs[flags][-1]:
                continue  # refused once, refused again
            runs[flags].append(measure(args.config, args.chunks, f"{base} {flags}".strip()))
            print(f"round {r + 1}/{args.rounds}: {flags or '(navjax own)'} done", flush=True)
    reference = runs[""][0].get("state_sha256")
    from navjax.xla import configure_cpu, machine

    configure_cpu()
    record = {
        "config": args.config,
        "rounds": args.rounds,
        "chunks": args.chunks,
        "base": base,
        "argv": sys.argv[1:] if argv is None else list(argv),
        "sets": {s: summarise(runs[s], reference) for s in sets},
        "runs": runs,
        "machine": machine(),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2))
    print(table(record))
    return 0


if __name__ == "__main__":
    sys.exit(main())
