"""Time to a good policy: wall-clock from the command's start to held-out Rs 90% / 95%.

For each config and seed, runs ``python -m navjax.train`` as a process of its own (so
that imports and compilation count; the compilation cache is turned off unless
``--warm-cache``) with the held-out evaluation on, and reads its records. The seconds
to a level are the process's start-up (its wall-clock less the runner's own clock) plus
the runner's clock when the held-out evaluation that first reached the level ended.
Prints a table (median and range over seeds), writes the runs to a JSON file with the
machine (and its measured f32 matmul GFLOP/s), and a figure of held-out Rs against
seconds with the band between the lowest and highest seed.

    python benchmarks/time_to_success.py                      # configs/fast.yaml, 3 seeds
    python benchmarks/time_to_success.py --configs configs/ours.yaml configs/td3.yaml \\
        --seeds 0 1 2 --target 95 --heldout-every 4 --set env.num_envs=64
    python benchmarks/time_to_success.py --variant "base:" \\
        --variant "envs128: env.num_envs=128 train.updates_per_iter=1"

A ``--variant "LABEL: OVERRIDES"`` is the first ``--configs`` file with those overrides
(after ``--set``'s), shown as LABEL; variants replace the list of configs.
``--merge LABEL=FILE ...`` trains nothing and joins earlier records into one table and
figure (e.g. the same command run in two checkouts in turn, seed by seed). The held-out
evaluation runs every ``--heldout-every`` chunks, or as the config says (the fast
recipe's: every 4; the paper's models' configs have it off, so they need the option).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from navjax import cluster

ROOT = Path(__file__).resolve().parents[1]
LEVELS = (90, 95)


def start_up(summary: dict, launched: float, wall: float) -> float:
    """Seconds from the command's launch (Unix time ``launched``) to the runner's clock
    starting: from ``started_at`` in its summary.json. A navjax without it (an older
    checkout) gives the command's seconds outside the runner's clock instead, which
    also hold the process's end (the matmul measurement after the run, the exit)."""
    if "started_at" in summary:
        return summary["started_at"] - launched
    return wall - summary["total_seconds"]


def run_one(config: str, seed: int, work: Path, args, label=None, extra=()) -> dict:
    label = label or Path(config).stem
    name = f"{label}-seed{seed}"
    cmd = [
        sys.executable,
        "-m",
        "navjax.train",
        "--config",
        config,
        "--no-progress",
        f"seed={seed}",
        f"name={name}",
        f"run_dir={work}",
        *([f"train.heldout_every={args.heldout_every}"] if args.heldout_every else []),
        f"train.heldout_episodes={args.heldout_episodes}",
        *([f"train.target_success={args.target}"] if args.target else []),
        *args.set,
        *extra,
    ]
    env = dict(os.environ)
    if not args.warm_cache:
        # Compile from scratch: no navjax cache, and none inherited from this process.
        env["NAVJAX_COMPILATION_CACHE"] = "0"
        for var in list(env):
            if var.startswith(("JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE")):
                del env[var]
    t0, launched = time.perf_counter(), time.time()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise SystemExit(f"error: {name} exited {proc.returncode}: {last}")
    run = work / name
    try:
        summary = json.loads((run / "summary.json").read_text())
        records = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    except (OSError, ValueError) as err:
        raise SystemExit(f"error: {name}: cannot read its run folder {str(run)!r}: {err}") from None
    startup = start_up(summary, launched, wall)
    curve = [
        (startup + r["heldout_at_s"], r["env_steps"], r["heldout_Rs"])
        for r in records
        if "heldout_Rs" in r
    ]
    to = {
        str(level): next(((s, n) for s, n, rs in curve if rs >= level), (None, None))
        for level in LEVELS
    }
    return {
        "config": config,
        "label": label,
        "seed": seed,
        "overrides": [*args.set, *extra],
        "wall_s": wall,
        "startup_s": startup,
        "after_runner_s": wall - startup - summary["total_seconds"],
        "first_chunk_s": summary["first_chunk_seconds"],
        "seconds_to": {k: v[0] for k, v in to.items()},
        "env_steps_to": {k: v[1] for k, v in to.items()},
        "stopped_by": summary["stopped_by"],
        "final_Rs": summary.get("eval", {}).get("Rs"),
        "heldout_curve": curve,
        "heldout_evaluation_s": summary.get("heldout", {}).get("evaluation_seconds"),
    }


def _seconds(value) -> str:
    return "-" if value is None else f"{value:.0f} s"


def _label(row: dict) -> str:
    return row.get("label") or Path(row["config"]).stem


def parse_variant(text: str) -> tuple[str, list[str]]:
    """``"LABEL: k=v k=v"`` -> (LABEL, [k=v, k=v]); raises ValueError when malformed."""
    label, sep, rest = text.partition(":")
    label = label.strip()
    if not sep or not label or "/" in label or " " in label:
        raise ValueError(f"--variant {text!r} is not of the form 'LABEL: key=value ...'")
    overrides = rest.split()
    bad = [o for o in overrides if "=" not in o]
    if bad:
        raise ValueError(f"--variant {label}: {bad[0]!r} is not of the form key=value")
    return label, overrides


def table(rows: list[dict]) -> str:
    lines = [
        "| config | seeds | to held-out 90% (s) | to held-out 95% (s) | final Rs (%) | wall (s) |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]

    def spread(values):
        got = [v for v in values if v is not None]
        if not got:
            return "not reached"
        missing = f", {len(values) - len(got)} not reached" if len(got) < len(values) else ""
        return f"{statistics.median(got):.0f} [{min(got):.0f}, {max(got):.0f}]{missing}"

    for label in dict.fromkeys(_label(r) for r in rows):
        sel = [r for r in rows if _label(r) == label]
        finals = [r["final_Rs"]["value"] for r in sel if r["final_Rs"]]
        lines.append(
            f"| {label} | {len(sel)} | "
            + " | ".join(spread([r["seconds_to"][str(lv)] for r in sel]) for lv in LEVELS)
            + f" | {spread(finals)} | {spread([r['wall_s'] for r in sel])} |"
        )
    return "\n".join(lines)


def latest_known(curve, grid, after_end: bool = False):
    """The latest held-out Rs known at each moment of ``grid`` of a curve of (seconds,
    env steps, Rs): NaN before its first evaluation and, unless ``after_end``, after
    its last (else the last figure holds)."""
    import numpy as np

    t = np.array([c[0] for c in curve])
    rs = np.array([c[2] for c in curve])
    idx = np.searchsorted(t, grid, side="right") - 1
    y = np.where(idx >= 0, rs[np.clip(idx, 0, None)], np.nan)
    return y if after_end else np.where(grid <= t[-1], y, np.nan)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 4))
    for label in dict.fromkeys(_label(r) for r in rows):
        sel = [r for r in rows if _label(r) == label and r["heldout_curve"]]
        if not sel:
            continue
        top = max(r["heldout_curve"][-1][0] for r in sel)
        grid = np.linspace(0, top, 300)
        ys = np.array([latest_known(r["heldout_curve"], grid) for r in sel])
        known = np.isfinite(ys).any(0)
        mean = np.full(grid.shape, np.nan)
        lo, hi = mean.copy(), mean.copy()
        mean[known] = np.nanmean(ys[:, known], 0)
        lo[known], hi[known] = np.nanmin(ys[:, known], 0), np.nanmax(ys[:, known], 0)
        (line,) = ax.plot(grid, mean, label=f"{label} ({len(sel)} seeds)")
        ax.fill_between(grid, lo, hi, alpha=0.2, color=line.get_color())
    for level in LEVELS:
        ax.axhline(level, color="0.6", lw=0.6, ls="--")
    ax.set(xlabel="seconds from the command's start", ylabel="held-out Rs (%)", ylim=(0, 100))
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def merge(specs: list[str], out: Path, fig: Path, argv=None) -> int:
    """One table, record and figure of the runs of earlier records, relabelled: e.g. the
    same command run in two checkouts, seed by seed in turn."""
    import glob

    rows, sources = [], []
    for spec in specs:
        label, sep, pattern = spec.partition("=")
        files = sorted(glob.glob(pattern)) if sep and label else []
        if not files:
            raise SystemExit(f"error: --merge {spec!r}: expected LABEL=FILE matching a file")
        for name in files:
            try:
                record = json.loads(Path(name).read_text())
            except (OSError, ValueError) as err:
                raise SystemExit(f"error: --merge: cannot read {name!r}: {err}") from None
            rows += [{**r, "label": label} for r in record["rows"]]
            sources.append(
                {
                    "label": label,
                    "file": name,
                    "command": record["command"],
                    "machine": record["machine"],
                }
            )
    md = table(rows)
    print(md)
    given = sys.argv[1:] if argv is None else argv
    command = " ".join(["python benchmarks/time_to_success.py", *given])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps({"command": command, "sources": sources, "rows": rows, "table": md}, indent=2)
    )
    figure(rows, fig)
    print(f"wrote {out} and {fig}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", nargs="+", default=[str(ROOT / "configs" / "fast.yaml")])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument(
        "--heldout-every", type=int, help="chunks between evaluations (default: the config's)"
    )
    ap.add_argument("--heldout-episodes", type=int, default=200)
    ap.add_argument("--target", type=float, default=95.0, help="stop at this Rs (0: never)")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides for every run")
    ap.add_argument(
        "--variant",
        action="append",
        default=[],
        help="'LABEL: key=value ...': the first config with these overrides (repeatable)",
    )
    ap.add_argument("--warm-cache", action="store_true", help="load cached compiled programs")
    ap.add_argument(
        "--merge",
        nargs="+",
        metavar="LABEL=FILE",
        help="train nothing: join the runs of earlier JSON records (shell patterns allowed), "
        "each file's runs shown as LABEL, into one table, record and figure",
    )
    ap.add_argument("--work", help="run folders here (default: a temporary folder)")
    cluster.add_options(ap, "each run (a process of its own)")
    ap.add_argument("--out", default=str(ROOT / "results" / "speed" / "time_to_success.json"))
    ap.add_argument("--figure", default=str(ROOT / "results" / "figures" / "time_to_success.png"))
    args = ap.parse_args(argv)
    if len(args.seeds) < 1 or (args.heldout_every is not None and args.heldout_every < 1):
        ap.error("need at least one seed and --heldout-every >= 1")
    for config in args.configs:
        if not Path(config).is_file():
            ap.error(f"--configs: {config!r} does not exist")
    try:
        variants = [parse_variant(v) for v in args.variant]
    except ValueError as err:
        ap.error(str(err))
    if len({label for label, _ in variants}) < len(variants):
        ap.error("--variant labels must differ")
    runs = [(args.configs[0], label, extra) for label, extra in variants] or [
        (config, None, ()) for config in args.configs
    ]

    if args.merge:
        return merge(args.merge, Path(args.out), Path(args.figure), argv)

    from navjax.xla import configure_cpu, machine

    configure_cpu()
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores, {info['matmul_gflops']} GFLOP/s")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    given = sys.argv[1:] if argv is None else argv
    command = " ".join(["python benchmarks/time_to_success.py", *given])

    def write(rows, md=None):
        # After every run, so that a long comparison cut short keeps what it measured.
        record = {"machine": info, "command": command, "rows": rows, "table": md or table(rows)}
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(record, indent=2))
        tmp.replace(out)

    # Alternate configs seed by seed, so that a drift of the machine hits all alike.
    jobs = [(config, seed, label, extra) for seed in args.seeds for config, label, extra in runs]
    landed: dict[int, dict] = {}

    def done(i: int, row: dict) -> None:
        landed[i] = row
        write([landed[k] for k in sorted(landed)])
        reached = ", ".join(f"{lv}% at {_seconds(row['seconds_to'][str(lv)])}" for lv in LEVELS)
        print(
            f"{_label(row)} seed {row['seed']}: {reached}; stopped by "
            f"{row['stopped_by']} after {row['wall_s']:.0f} s",
            flush=True,
        )

    with tempfile.TemporaryDirectory(prefix="navjax-tts-") as tmp:
        work = Path(args.work or tmp).resolve()
        tasks = [
            cluster.Task(
                run_one,
                (config, seed, work, args, label, extra),
                name=f"{label or Path(config).stem} seed {seed}",
                num_cpus=args.task_cpus,
            )
            for config, seed, label, extra in jobs
        ]
        try:
            rows = cluster.run(tasks, ray=args.ray, on_result=done)
        except (cluster.TaskError, cluster.ClusterError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 1
        finally:
            cluster.shutdown()
    md = table(rows)
    print(md)
    write(rows, md)
    figure(rows, Path(args.figure))
    print(f"wrote {out} and {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
