"""What Ray costs and gives on one machine: the paper's experiment (`reproduce.py`) as
the plain script and through a local Ray, and its sweep on Ray with one worker at a
time against two.

Each reproduction runs as a process of its own with an empty compilation cache of its
own, so that neither profits from the other's compiled programs. The outputs must be
the same bit for bit (every policy's parameters and metrics, the sweep's table); the
script says where they are not.

    python benchmarks/cluster.py                        # the whole experiment, twice
    python benchmarks/cluster.py --models ours sac --seeds 2 --episodes 200 \\
        --set train.total_env_steps=200000

Writes ``results/speed/cluster.json`` (and prints its table) with the machine and its
f32 matmul GFLOP/s.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def reproduce(out: Path, cache: Path, args, extra=()) -> float:
    """One reproduction into ``out`` with its own empty compilation cache; seconds."""
    cmd = [sys.executable, str(ROOT / "benchmarks" / "reproduce.py"), "--out", str(out)]
    cmd += ["--models", *args.models, "--seeds", str(args.seeds), "--no-grid"]
    cmd += ["--episodes", str(args.episodes), "--work-dir", str(out / "work"), *extra]
    cmd += args.set
    env = dict(os.environ, NAVJAX_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, env=env, check=True)
    return time.perf_counter() - t0


def sweep(runs: list[Path], out: Path, cache: Path, args, task_cpus: float) -> float:
    cmd = [sys.executable, str(ROOT / "benchmarks" / "sweep.py"), "--runs", *map(str, runs)]
    cmd += ["--episodes", str(args.episodes), "--no-grid", "--out", str(out)]
    cmd += ["--ray", "--task-cpus", str(task_cpus)]
    env = dict(os.environ, NAVJAX_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, env=env, check=True)
    return time.perf_counter() - t0


def differences(a: Path, b: Path) -> list[str]:
    """The files of the policies and of the sweep's table that differ between two
    results folders (timings aside)."""
    import jax
    import numpy as np

    import navjax

    out = []
    for pdir in sorted((a / "policies").iterdir()):
        other = b / "policies" / pdir.name
        x, y = navjax.load_policy(pdir).params, navjax.load_policy(other).params
        pairs = zip(jax.tree.leaves(x), jax.tree.leaves(y), strict=True)
        if not all(np.array_equal(u, v) for u, v in pairs):
            out.append(f"{pdir.name}: parameters")
        if _untimed(pdir / "metrics.jsonl") != _untimed(other / "metrics.jsonl"):
            out.append(f"{pdir.name}: metrics")
    if _rows(a / "sweep.csv", a) != _rows(b / "sweep.csv", b):
        out.append("sweep.csv")
    return out


def _rows(path: Path, folder: Path) -> list[str]:
    """The header and the sorted rows of a sweep.csv (the order of the runs given is
    not part of the result), each run named relative to its results folder."""
    header, *rows = path.read_text().replace(str(folder), "<results>").splitlines()
    return [header, *sorted(rows)]


def all_differences(work: Path) -> list[str]:
    """What differs between the outputs of the plain run, the Ray run and the sweeps."""
    diff = differences(work / "plain", work / "ray")
    for folder in ("sweep1", "sweep2"):
        if _rows(work / "ray" / "sweep.csv", work / "ray") != _rows(
            work / folder / "sweep.csv", work / "ray"
        ):
            diff.append(f"{folder}/sweep.csv")
    return diff


def _untimed(path: Path) -> list[dict]:
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    return [{k: v for k, v in r.items() if "time" not in k and "per_s" not in k} for r in rows]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--models", nargs="+", default=["ours", "sac", "td3", "ddpg", "model1", "model2", "navjax"]
    )
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=1000, help="sweep episodes per scene")
    ap.add_argument("--set", nargs="*", default=[], help="overrides for every model")
    ap.add_argument("--out", default=str(ROOT / "results" / "speed" / "cluster.json"))
    ap.add_argument("--keep", help="keep the results folders here (default: a temporary one)")
    ap.add_argument(
        "--recheck",
        metavar="KEPT",
        help="compare nothing new: check the outputs of a run kept with --keep and write "
        "what differs into --out's record",
    )
    args = ap.parse_args(argv)
    if args.recheck:
        record = json.loads(Path(args.out).read_text())
        record["differences"] = all_differences(Path(args.recheck))
        Path(args.out).write_text(json.dumps(record, indent=2))
        print(f"differences: {record['differences'] or 'none'}; wrote {args.out}")
        return 1 if record["differences"] else 0

    from navjax.xla import configure_cpu, machine

    configure_cpu()
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores, {info['matmul_gflops']} GFLOP/s")
    with tempfile.TemporaryDirectory(prefix="navjax-cluster-") as tmp:
        work = Path(args.keep or tmp)
        plain, on_ray = work / "plain", work / "ray"
        t = {"plain": reproduce(plain, work / "cache-plain", args)}
        t["ray"] = reproduce(on_ray, work / "cache-ray", args, ["--ray"])
        runs = sorted((on_ray / "policies").iterdir())
        cores = float(info["cores"])
        t["sweep_1_worker"] = sweep(runs, work / "sweep1", work / "cache-s1", args, cores)
        t["sweep_2_workers"] = sweep(runs, work / "sweep2", work / "cache-s2", args, cores / 2)
        diff = all_differences(work)
        logs = {k: json.loads((work / k / "reproduce.json").read_text()) for k in ("plain", "ray")}
    table = "\n".join(
        [
            "| run | seconds | against the plain script |",
            "| --- | ---: | ---: |",
            f"| reproduce.py | {t['plain']:.0f} | 1.00 |",
            f"| reproduce.py --ray | {t['ray']:.0f} | {t['ray'] / t['plain']:.3f} |",
            "",
            "| sweep.py --ray | seconds | against one worker |",
            "| --- | ---: | ---: |",
            f"| one worker at a time | {t['sweep_1_worker']:.0f} | 1.00 |",
            f"| two workers at once | {t['sweep_2_workers']:.0f} | "
            f"{t['sweep_2_workers'] / t['sweep_1_worker']:.3f} |",
        ]
    )
    print(table)
    print("outputs the same bit for bit" if not diff else f"outputs differ: {', '.join(diff)}")
    given = sys.argv[1:] if argv is None else argv
    record = {
        "machine": info,
        "command": " ".join(["python benchmarks/cluster.py", *given]),
        "seconds": t,
        "train_seconds": {
            k: {m: v["train_seconds"] for m, v in log["models"].items()} for k, log in logs.items()
        },
        "differences": diff,
        "table": table,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(record, indent=2))
    print(f"wrote {args.out}")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
