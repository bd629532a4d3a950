"""Start-up of a training run: imports, compilation, and the command's first chunk.

Every figure comes from processes of their own, so that nothing a measurement loads or
compiles helps the next:

1. imports: ``python -X importtime -c "import navjax.train"``, the time each heavy
   dependency takes within it, and alone in a fresh process; and the best wall-clock of
   ``--repeats`` plain ``python -c "import navjax.train"`` runs, less the interpreter's
   own start, once with the process ending as Python ends it and once ended at once
   (``os._exit``): the interpreter's shutdown after JAX is paid at a command's end.
2. programs: each program a run compiles (the init, the chunk, the evaluation) traced,
   lowered and compiled one after the other, with the size of its StableHLO and the
   numbers of kernels and of loops XLA made of it; once with an empty compilation cache
   and once more with the cache the first process filled (where the compile time
   becomes a load).
3. the command: ``python -m navjax.train --config C`` for ``--chunks`` chunks (no stop
   at a target), empty and warm cache, ``--repeats`` times: the seconds before the
   runner starts (imports, config; to summary.json's ``started_at``), the first chunk
   (compilation included), the median of the last half of the chunks (each less the
   evaluations after it), and the seconds after the runner's clock (the machine's
   matmul measurement, the exit).

    python benchmarks/startup.py                           # configs/fast.yaml
    python benchmarks/startup.py --config configs/ours.yaml --repeats 5 --chunks 6
    python benchmarks/startup.py --skip command            # imports and programs only

To compare with another checkout, copy this file into it and run it there (with that
checkout's environment): it measures the navjax of the folder it lies in.

Prints tables and writes a JSON record with the machine and its measured f32 matmul
GFLOP/s (``--out``, default ``results/speed/startup.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = (
    "ml_dtypes",
    "jax",
    "flax",
    "optax",
    "chex",
    "flashbax",
    "omegaconf",
    "orbax.checkpoint",
    "tensorboardX",
    "tqdm",
    "scipy",
    "matplotlib",
    "mujoco",
    "torch",
)
PARTS = ("imports", "programs", "command")


def _env(cache: str | None) -> dict:
    """The environment of a measured process: navjax's compilation cache in ``cache``
    (a fresh folder is an empty cache), or none at all."""
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE", "NAVJAX_CACHE"))
    }
    if cache is None:
        env["NAVJAX_COMPILATION_CACHE"] = "0"
    else:
        env.pop("NAVJAX_COMPILATION_CACHE", None)
        env["NAVJAX_CACHE_DIR"] = cache
    return env


def _run(cmd: list[str], env: dict | None = None) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise SystemExit(f"error: {' '.join(cmd[:4])} ... exited {proc.returncode}: {last}")
    return proc


# 1. Imports -----------------------------------------------------------------------------


def importtime(statement: str) -> dict[str, float]:
    """Cumulative seconds of each module imported by ``statement`` in a fresh process
    (``python -X importtime``), by module name."""
    proc = _run([sys.executable, "-X", "importtime", "-c", statement], _env(None))
    out = {}
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \|( *)(\S+)", line)
        if m:
            out.setdefault(m.group(3), int(m.group(1)) / 1e6)
    return out


def measure_imports(repeats: int) -> dict:
    def wall(statement: str) -> float:
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            _run([sys.executable, "-c", statement], _env(None))
            best = min(best, time.perf_counter() - t0)
        return best

    inside = importtime("import navjax.train")
    rows = []
    for name in HEAVY:
        # On top of JAX (which most of them import): what the module itself adds.
        first = "" if name in ("ml_dtypes", "jax", "torch") else "import jax; "
        try:
            alone = importtime(f"{first}import {name}").get(name)
        except SystemExit:  # not installed
            alone = None
        rows.append({"module": name, "in_navjax_train_s": inside.get(name), "alone_s": alone})
    # The TensorBoard sink's own import of tensorboardX (navjax keeps PyTorch out of it).
    try:
        sink = importtime(
            "try:\n from navjax.training.sinks import _tensorboardx\n"
            "except ImportError:\n from navjax.runner import _tensorboardx\n"
            "_tensorboardx()"
        ).get("tensorboardX")
    except SystemExit:  # a navjax whose runner has no such function
        sink = None
    interpreter = wall("pass")
    # The same, each process ended at once (os._exit): the imports without the
    # interpreter's shutdown after them, which a command pays at its end, not its start.
    quick = wall("import os; os._exit(0)")
    return {
        "tensorboardx_in_sink_s": sink,
        "navjax_train_s": wall("import navjax.train") - interpreter,
        "navjax_train_no_exit_s": wall("import navjax.train, os; os._exit(0)") - quick,
        "navjax_s": wall("import navjax") - interpreter,
        "importtime_navjax_train_s": inside.get("navjax.train"),
        "interpreter_s": interpreter,
        "modules": rows,
    }


# 2. Programs ----------------------------------------------------------------------------


def run_programs(cfg) -> list[tuple]:
    """(name, jitted function, its arguments' maker) of each program a run of ``cfg``
    compiles, as
    the runner compiles them (one seed). Works on navjax before its evaluations shared
    one program too (then there are two), so that a checkout can be compared with an
    older one."""
    import jax
    import jax.numpy as jnp

    import navjax
    from navjax import config as config_lib
    from navjax.policy import Policy

    try:  # this layout, or an older checkout's (navjax.runner, navjax.evaluate)
        from navjax import training as runner
        from navjax.evaluation import rollouts as evaluate

        home_of = runner.compiled.home
    except ImportError:
        from navjax import evaluate, runner

        home_of = runner._home
    found = runner.programs(cfg)
    trainer, init, chunk = found[:3]
    # An older checkout, or train.reset_pool=0, draws the resets' episodes in the chunk.
    pool = found[3] if len(found) > 3 and getattr(trainer, "pool_size", 0) else None
    seeds = jnp.asarray([cfg.seed])
    home = home_of(trainer)

    def placed(shapes):
        return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=home), shapes)

    def state():  # after the init's own trace, which it reuses
        return placed(jax.eval_shape(init, seeds))

    def fresh():  # the chunk's episode pool
        return placed(jax.eval_shape(pool, state().key))

    def policy():
        actor = jax.eval_shape(
            lambda a: trainer.agent.actor_params(trainer.replica(jax.tree.map(lambda x: x[0], a))),
            state().agent,
        )
        return evaluate._program_arg(Policy(actor, trainer.agent, cfg.env.state_space, cfg.name))

    t = cfg.train
    if hasattr(runner, "eval_width"):
        widths = [runner.eval_width(cfg)] if t.eval_episodes or t.heldout_every else []
    else:
        widths = [t.heldout_episodes] * bool(t.heldout_every) + [min(t.eval_episodes, 1000)]
        widths = [w for w in dict.fromkeys(widths) if w > 0]
    try:  # what the run's evaluations fly: a scenario, or the training mix's params
        from navjax.spec import resolve
        from navjax.training.evaluations import _target

        scenario, overrides = _target(resolve(cfg))
    except ImportError:  # an older checkout: a scenario name only
        scenario, overrides = t.eval_scenario, config_lib.env_overrides(cfg)
    if isinstance(scenario, str):
        env, params = navjax.make_env(scenario, **overrides)
    else:
        env, params = navjax.NavEnv(), scenario
    run = evaluate._batch_runner(env, int(params.max_steps), False, False)
    jobs = [("init", init, lambda: (seeds,))]
    if pool is None:
        jobs.append(("chunk", chunk, lambda: (state(),)))
    else:
        jobs += [
            ("pool", pool, lambda: (state().key,)),
            ("chunk", chunk, lambda: (state(), fresh())),
        ]
    for w in widths:
        keys = jax.random.split(jax.random.key(0), w)
        jobs.append((f"evaluation ({w} episodes)", run, lambda k=keys: (policy(), k, params)))
    if hasattr(trainer, "_iteration") and hasattr(trainer, "venv"):
        jobs += chunk_parts(trainer, state, fresh if pool is not None else None)
    return jobs


def chunk_parts(trainer, state, fresh=None) -> list[tuple]:
    """The chunk's pieces, each a program of its own (one seed): where the chunk's
    compilation goes. The parts overlap (an iteration holds a step and the updates)."""
    import jax

    from navjax.env.state import as_env_state, vmap_axes

    def one(make=state):  # one seed's state (or pool), placed nowhere in particular
        return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), make())

    key = jax.ShapeDtypeStruct((), jax.random.key(0).dtype)
    params, venv = trainer.params, trainer.venv

    def action():
        return jax.ShapeDtypeStruct((venv.num_envs, 2), "float32")

    def step_only(k, s, a):
        keys = jax.random.split(k, venv.num_envs)
        axes = vmap_axes(s.obstacles, s.body is not None)
        return jax.vmap(venv.env.step, in_axes=(0, axes, 0, None))(keys, as_env_state(s), a, params)

    def update(agent, buffer, k):
        return trainer.agent.update(agent, trainer.buffer.sample(buffer, k).experience, k)

    parts = [
        (
            "chunk part: env step, no resets",
            jax.jit(step_only),
            lambda: (key, one().env_state, action()),
        ),
        (
            "chunk part: env step with resets",
            jax.jit(lambda k, s, a: venv.step(k, s, a, params)),
            lambda: (key, one().env_state, action()),
        ),
        (
            "chunk part: one fresh episode",
            jax.jit(lambda k: venv._reset(k, 1, params)),
            lambda: (key,),
        ),
        ("chunk part: one update", jax.jit(update), lambda: (one().agent, one().buffer, key)),
        (
            "chunk part: the updates of an iteration",
            jax.jit(trainer._updates),
            lambda: (one().agent, one().buffer, key),
        ),
    ]
    if fresh is None:
        return parts + [
            (
                "chunk part: one iteration",
                jax.jit(lambda s: trainer._iteration(s, None)),
                lambda: (one(),),
            )
        ]
    return parts + [
        (
            "chunk part: env step with resets from the pool",
            jax.jit(lambda p, k, s, a: venv.step_from(p, k, s, a, params)),
            lambda: (one(fresh), key, one().env_state, action()),
        ),
        (
            "chunk part: one iteration",
            jax.jit(lambda s, p: trainer._iteration(s, p)),
            lambda: (one(), one(fresh)),
        ),
    ]


def programs_here(config: str) -> list[dict]:
    """Trace, lower and compile each program of a run of ``config`` in this process, one
    after the other."""
    from navjax.xla import configure_cpu

    configure_cpu()
    from navjax import config as config_lib

    rows = []
    for name, jitted, make_args in run_programs(config_lib.load(config)):
        args = make_args()
        t0 = time.perf_counter()
        traced = jitted.trace(*args)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        compiled = lowered.compile()
        t3 = time.perf_counter()
        text = lowered.as_text()
        rows.append(
            {
                "program": name,
                "trace_s": t1 - t0,
                "lower_s": t2 - t1,
                "compile_s": t3 - t2,
                "stablehlo_kb": len(text.encode()) / 1024,
                "stablehlo_ops": sum(1 for line in text.splitlines() if " = " in line),
                "kernels": (compiled.as_text() or "").count(" fusion("),
                "loops": (compiled.as_text() or "").count(" while("),
            }
        )
    return rows


def measure_programs(config: str) -> dict:
    me = [sys.executable, str(Path(__file__).resolve()), "--programs-here", "--config", config]
    out = {}
    with tempfile.TemporaryDirectory(prefix="navjax-startup-cache-") as cache:
        for label in ("empty", "warm"):
            proc = _run(me, _env(cache))
            out[label] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


# 3. The command -------------------------------------------------------------------------


def command_once(config: str, steps: int, work: Path, cache: str, name: str) -> dict:
    """One run of the command, and its start-up figures."""
    cmd = [
        sys.executable,
        "-m",
        "navjax.train",
        "--config",
        config,
        "--no-progress",
        f"name={name}",
        f"run_dir={work}",
        f"train.total_env_steps={steps}",
        "train.target_success=0",
    ]
    t0, launched = time.perf_counter(), time.time()
    _run(cmd, _env(cache))
    wall = time.perf_counter() - t0
    run = work / name
    summary = json.loads((run / "summary.json").read_text())
    # To summary.json's started_at (as time_to_success.start_up; this file stays whole to
    # run in older checkouts, whose summaries lack it: all the seconds outside the clock).
    if "started_at" in summary:
        before = summary["started_at"] - launched
    else:
        before = wall - summary["total_seconds"]
    records = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    # A chunk's own seconds: its clock less the evaluations that followed it.
    ends = [r["time_s"] for r in records]
    evals = [r.get("heldout_time_s", 0.0) + r.get("confirm_time_s", 0.0) for r in records]
    own = [e - s - ev for s, e, ev in zip([0.0, *ends[:-1]], ends, [0.0, *evals[:-1]], strict=True)]
    # The last half of the chunks: by then the evaluation program, which compiles while
    # the first chunks run, is compiled.
    later = statistics.median(own[len(own) // 2 :])
    return {
        "wall_s": wall,
        "before_runner_s": before,
        "after_runner_s": wall - before - summary["total_seconds"],
        "first_chunk_s": own[0],
        "later_chunks_s": own[1:],
        "later_chunk_median_s": later,
        "first_less_later_s": own[0] - later,
    }


def measure_command(config: str, chunks: int, repeats: int) -> dict:
    """``repeats`` times: the command with an empty compilation cache, then again with the
    cache it filled."""
    from navjax import config as config_lib

    cfg = config_lib.load(config)
    steps = chunks * cfg.env.num_envs * cfg.train.iters_per_chunk
    runs: dict[str, list] = {"empty": [], "warm": []}
    for i in range(repeats):
        with tempfile.TemporaryDirectory(prefix="navjax-startup-") as work:
            cache = str(Path(work) / "cache")
            for label, got in runs.items():
                got.append(command_once(config, steps, Path(work), cache, f"{label}-{i}"))
    fields = ("wall_s", "before_runner_s", "after_runner_s", "first_chunk_s")
    fields += ("later_chunk_median_s",)
    out = {}
    for label, got in runs.items():
        out[label] = {
            f: {
                "median": statistics.median(r[f] for r in got),
                "min": min(r[f] for r in got),
                "max": max(r[f] for r in got),
            }
            for f in (*fields, "first_less_later_s")
        }
        out[label]["runs"] = got
    return out


# Tables -------------------------------------------------------------------------------


def _s(value) -> str:
    return "-" if value is None else f"{value:.2f}"


def tables(record: dict) -> str:
    lines = []
    imp = record.get("imports")
    if imp:
        lines += [
            f"imports: `import navjax.train` {imp['navjax_train_s']:.2f} s, `import navjax` "
            f"{imp['navjax_s']:.2f} s (best of {record['repeats']}, interpreter start "
            f"{imp['interpreter_s']:.2f} s taken off; each process ending as Python does)",
            f"`import navjax.train` with its process ended at once (`os._exit`): "
            f"{_s(imp.get('navjax_train_no_exit_s'))} s",
            "",
            "| module | in `import navjax.train` (s) | alone (s) |",
            "| --- | ---: | ---: |",
        ]
        for row in imp["modules"]:
            if row["alone_s"] is not None:
                lines.append(
                    f"| {row['module']} | {_s(row['in_navjax_train_s'])} | {_s(row['alone_s'])} |"
                )
        if imp.get("tensorboardx_in_sink_s") is not None:
            lines.append(
                f"| tensorboardX, as the TensorBoard sink imports it | - | "
                f"{imp['tensorboardx_in_sink_s']:.2f} |"
            )
        lines.append("")
    progs = record.get("programs")
    if progs:
        lines += [
            "| program | cache | trace (s) | lower (s) | compile (s) | StableHLO (KB) | ops | "
            "kernels | loops |",
            "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for label, rows in progs.items():
            for r in rows:
                lines.append(
                    f"| {r['program']} | {label} | {r['trace_s']:.2f} | {r['lower_s']:.2f} | "
                    f"{r['compile_s']:.2f} | {r['stablehlo_kb']:.0f} | {r['stablehlo_ops']} | "
                    f"{r['kernels']} | {r.get('loops', '-')} |"
                )
        lines.append("")
    cmd = record.get("command")
    if cmd:
        lines += [
            f"| `python -m navjax.train --config {record['config']}` | cache | before the "
            "runner (s) | first chunk (s) | later chunk, median (s) | first less later (s) | "
            "after the runner (s) | wall (s) |",
            "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]

        def spread(v):
            return f"{v['median']:.2f} [{v['min']:.2f}, {v['max']:.2f}]"

        for label, r in cmd.items():
            after = spread(r["after_runner_s"]) if "after_runner_s" in r else "-"
            lines.append(
                f"| {record['chunks']} chunks | {label} | {spread(r['before_runner_s'])} | "
                f"{spread(r['first_chunk_s'])} | {spread(r['later_chunk_median_s'])} | "
                f"{spread(r['first_less_later_s'])} | {after} | {spread(r['wall_s'])} |"
            )
        lines.append(f"\n(median [min, max] of {record['repeats']} runs of the command)")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="configs/fast.yaml")
    ap.add_argument(
        "--repeats", type=int, default=3, help="runs of each import timing and of the command"
    )
    ap.add_argument("--chunks", type=int, default=8, help="chunks the command trains")
    ap.add_argument("--skip", nargs="*", default=[], choices=PARTS, help="parts to leave out")
    ap.add_argument("--out", default="results/speed/startup.json")
    ap.add_argument("--programs-here", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.programs_here:
        print(json.dumps(programs_here(args.config)))
        return 0
    if not Path(args.config).is_file():
        print(f"error: --config {args.config!r}: no such file", file=sys.stderr)
        return 2
    if args.repeats < 1 or args.chunks < 2:
        print("error: --repeats must be >= 1 and --chunks >= 2", file=sys.stderr)
        return 2
    record: dict = {
        "config": args.config,
        "repeats": args.repeats,
        "chunks": args.chunks,
        "argv": sys.argv[1:],
    }
    if "imports" not in args.skip:
        record["imports"] = measure_imports(args.repeats)
    if "programs" not in args.skip:
        record["programs"] = measure_programs(args.config)
    if "command" not in args.skip:
        record["command"] = measure_command(args.config, args.chunks, args.repeats)
    from navjax.xla import configure_cpu

    configure_cpu()
    from navjax.xla import machine

    record["machine"] = machine()
    print(tables(record))
    print(
        f"\n{record['machine']['cpu']}, {record['machine']['cores']} cores, f32 matmul "
        f"{record['machine']['matmul_gflops']} GFLOP/s"
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
