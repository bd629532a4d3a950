"""Where the chunk's compile goes inside XLA: configs/fast.yaml's chunk (one seed)
compiled in a child process with XLA's own timing log on, read into its phases.

    NAVJAX_COMPILATION_CACHE=0 python results/speed/pool/compile_phases.py [--rounds N]
        [--flags "" "xla_cpu_ftz=true" ...] [--adam tree flat]

The phases, from the log of ``cpu_compiler.cc`` and ``ir_compiler.cc``:
- HLO passes: XLA's graph optimisations, on one thread;
- emission: from the start of code generation to the first kernel handed to LLVM
  (each kernel's IR built, on one thread);
- LLVM: the first kernel's machine code to the last, on XLA's compile threads (their
  summed seconds beside the wall-clock ones);
- the rest of the backend (linking, the executable).

``--adam flat`` compiles the chunk with every Adam of the learner over one flat vector
(``optax.flatten``): fewer kernels for the optimiser's per-array updates.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
from datetime import datetime

STAMP = re.compile(r"^I\d{4} (\d\d):(\d\d):(\d\d\.\d+)\s+(\d+) (\S+?):\d+\] (.*)$")
LLVM = re.compile(r"Compiled LLVM module: (\S+) time: ([\d.]+) (us|ms|s) ")
TIME = re.compile(r"time: ([\d.]+) (us|ms|s) ")
UNIT = {"us": 1e-6, "ms": 1e-3, "s": 1.0}


def child(adam: str) -> None:
    """Compile the chunk; print its kernels and the compile's seconds as one JSON line."""
    import time

    import jax

    if adam == "flat":
        import optax

        from navjax.agents import common, sac

        per_array = common.adam

        def flat(lr, axis_name=None):
            return optax.flatten(per_array(lr, axis_name))

        common.adam = sac.adam = flat

    from navjax import config as config_lib
    from navjax.spec import resolve
    from navjax.training.trainer import Trainer
    from navjax.xla import configure_cpu

    configure_cpu()
    trainer = Trainer(resolve(config_lib.load("configs/fast.yaml")))
    rs = jax.eval_shape(lambda: trainer.init(jax.random.key(0)))
    pool = jax.eval_shape(trainer.pool, rs.key)
    lowered = jax.jit(trainer.chunk).trace(rs, pool).lower()
    print("CHUNK-BEGINS", flush=True, file=sys.stderr)
    wall, cpu = time.perf_counter(), time.process_time()
    text = lowered.compile().as_text() or ""
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    print(json.dumps({"compile_s": wall, "compile_cpu_s": cpu, "kernels": text.count(" fusion(")}))


def seconds(h, m, s) -> float:
    return int(h) * 3600 + int(m) * 60 + float(s)


def phases(log: str) -> dict:
    """The chunk's phases from the timing log (only the lines after CHUNK-BEGINS)."""
    lines = log.split("CHUNK-BEGINS", 1)[1].splitlines()
    llvm_at, llvm_sum, threads = [], 0.0, set()
    hlo_s = begins = finished = None
    for line in lines:
        m = STAMP.match(line)
        if not m:
            continue
        t, thread, text = seconds(*m.group(1, 2, 3)), m.group(4), m.group(6)
        if "Running HLO passes on [jit_chunk]" in text:
            g = TIME.search(text)
            hlo_s = float(g.group(1)) * UNIT[g.group(2)]
        elif text.startswith("Compiling: jit_chunk"):
            begins = t
        elif "Compilation finished" in text and begins is not None:
            finished = t
        elif (g := LLVM.search(text)) and begins is not None and finished is None:
            llvm_at.append(t)
            threads.add(thread)
            llvm_sum += float(g.group(2)) * UNIT[g.group(3)]
    # A kernel's line is written when LLVM is done with it: the first one's own
    # seconds are before its stamp.
    return {
        "hlo_passes_s": hlo_s,
        "emission_s": llvm_at[0] - begins,
        "llvm_wall_s": llvm_at[-1] - llvm_at[0],
        "llvm_summed_s": llvm_sum,
        "llvm_modules": len(llvm_at),
        "llvm_threads": len(threads),
        "rest_s": finished - llvm_at[-1],
        "backend_s": finished - begins,
    }


def xla_flags(flags: str) -> str:
    """The environment's XLA_FLAGS and a variant's options, given without dashes."""
    return " ".join([os.environ.get("XLA_FLAGS", ""), *(f"--{f}" for f in flags.split())])


def measure(flags: str, adam: str) -> dict:
    env = {
        **os.environ,
        "NAVJAX_COMPILATION_CACHE": "0",
        "TF_CPP_MIN_LOG_LEVEL": "0",
        "TF_CPP_VMODULE": "cpu_compiler=1,ir_compiler=1",
        "XLA_FLAGS": xla_flags(flags),
    }
    cmd = [sys.executable, __file__, "--child", adam]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if p.returncode:
        sys.exit(f"error: the child failed: {p.stderr.strip().splitlines()[-1]}")
    return {**json.loads(p.stdout.strip().splitlines()[-1]), **phases(p.stderr)}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument(
        "--flags",
        nargs="*",
        default=[""],
        help="each variant's XLA options, without their dashes: 'xla_cpu_ftz=true' ('' for none)",
    )
    ap.add_argument("--adam", nargs="*", default=["tree"], choices=["tree", "flat"])
    ap.add_argument("--out", default=None)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child(args.child)
    from navjax.xla import machine

    variants = [(f, a) for f in args.flags for a in args.adam]
    runs = {v: [] for v in variants}
    for r in range(args.rounds):  # rounds interleave the variants
        for flags, adam in variants:
            row = measure(flags, adam)
            runs[(flags, adam)].append(row)
            print(f"round {r + 1} flags={flags!r} adam={adam}: " + json.dumps(row), flush=True)
    keys = list(next(iter(runs.values()))[0])
    table = []
    for (flags, adam), rows in runs.items():
        med = {k: statistics.median(row[k] for row in rows) for k in keys}
        table.append({"flags": flags, "adam": adam, "median": med, "runs": rows})
        print(f"\nflags={flags!r} adam={adam} (median of {len(rows)}):")
        for k in keys:
            print(f"  {k:15s} {med[k]:8.2f}")
    record = {
        "argv": sys.argv[1:],
        "when": datetime.now().isoformat(timespec="seconds"),
        "variants": table,
        "machine": machine(),
    }
    if args.out:
        with open(args.out, "w") as f:
            json.dump(record, f, indent=1)
    print(f"\nmatmul {record['machine'].get('matmul_gflops')} GFLOP/s")


if __name__ == "__main__":
    main()
