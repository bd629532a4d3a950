"""Sim-to-sim: policies trained on the kinematic UAV, flown by the MJX quadrotor.

Every policy flies the stored episodes of the ten paper scenes (``suites/*.npz``, 1,000
episodes each, seed 0) twice: with ``dynamics="kinematic"``, the command executed
exactly, and with ``dynamics="mjx"``, the rigid-body quadrotor of `navjax.mjx` under its
velocity controller; the same episodes, obstacles and LiDAR both times. The gap in Rs
per scene goes to a Markdown table and a JSON file, with each backend's evaluation speed:
the episode steps flown per second by the first policy on the first scene flown again,
its program compiled (a batch of 1,000 episodes runs until its longest one ends, so a
single timeout halves the figure; `benchmarks/throughput.py --dynamics` times the
environment itself).

    python benchmarks/sim2sim.py                      # ours and sac, seed 0: docs/mjx.md
    python benchmarks/sim2sim.py --policy ours-mjx=runs/ours-mjx --merge
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from navjax.xla import configure_cpu

configure_cpu()

import numpy as np  # noqa: E402

import navjax  # noqa: E402
from navjax import suite as suite_lib  # noqa: E402
from navjax.env import COLLISION, PAPER_SCENES, SUCCESS  # noqa: E402
from navjax.evaluate import metrics  # noqa: E402
from navjax.xla import machine, matmul_gflops  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_POLICIES = (
    "ours=results/policies/ours-seed0",
    "sac=results/policies/sac-seed0",
)
BACKENDS = ("kinematic", "mjx")


def parse_policy(text: str) -> tuple[str, str]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise SystemExit(f"error: --policy {text!r}: expected NAME=PATH")
    return name, path


def evaluate_cells(policies, scenes, episodes: int, backends, suites: Path, say) -> list[dict]:
    """One row per (policy, scene, backend): metrics, counts and timing."""
    rows = []
    for scene in scenes:
        path = suites / f"{scene}.npz"
        suite = suite_lib.load(path).first(episodes)
        for name, policy in policies.items():
            for backend in backends:
                t0 = time.perf_counter()
                res = suite_lib.run(policy, suite, dynamics=backend)
                seconds = time.perf_counter() - t0
                m = metrics(res["outcome"], res["length"], res["path_length"])
                steps = int(np.sum(res["length"]))
                row = {
                    "policy": name,
                    "scene": scene,
                    "dynamics": backend,
                    "episodes": m["episodes"],
                    "successes": int(np.sum(res["outcome"] == SUCCESS)),
                    "collisions": int(np.sum(res["outcome"] == COLLISION)),
                    "env_steps": steps,
                    "seconds": seconds,
                }
                for k in ("Rs", "Rc", "Rl", "L_dis", "N_step"):
                    row[k] = m[k]["value"]
                    row[f"{k}_ci95"] = m[k]["ci95"]
                rows.append(row)
                say(
                    f"{name:>10} {scene:>10} {backend:>9}: Rs {row['Rs']:5.1f}%  "
                    f"Rc {row['Rc']:5.1f}%  N_step {row['N_step']:6.1f}  "
                    f"{seconds:6.1f} s (compilation included)"
                )
    return rows


def rates(policies, scene: str, episodes: int, backends, suites: Path) -> dict[str, float]:
    """Episode steps flown per second with each backend: the first policy on ``scene``
    once more, its program compiled by the first flight."""
    rows = evaluate_cells(
        dict(list(policies.items())[:1]), [scene], episodes, backends, suites, lambda _: None
    )
    return {r["dynamics"]: r["env_steps"] / r["seconds"] for r in rows}


def table(rows) -> str:
    """Markdown: per policy (in the order first seen) and scene, Rs of each backend
    and the gap."""
    by = {(r["policy"], r["scene"], r["dynamics"]): r for r in rows}
    names = list(dict.fromkeys(r["policy"] for r in rows))
    lines = ["| policy | scene | kinematic | mjx | gap |", "|---|---|---:|---:|---:|"]
    for n in names:
        for scene in PAPER_SCENES:
            k, j = by.get((n, scene, "kinematic")), by.get((n, scene, "mjx"))
            if not (k or j):
                continue
            gap = f"{j['Rs'] - k['Rs']:+.1f}" if k and j else ""
            kin = f"{k['Rs']:.1f}" if k else ""
            mjx = f"{j['Rs']:.1f}" if j else ""
            lines.append(f"| {n} | {scene} | {kin} | {mjx} | {gap} |")
    return "\n".join(lines)


def markdown(report: dict) -> str:
    """The report of a run (``OUT.json``) as Markdown."""
    m = report["machine"]
    rates = ", ".join(f"{b} {r:,.0f}" for b, r in report["env_steps_per_s"].items())
    md = (
        "# Sim-to-sim: kinematic UAV against the MJX quadrotor\n\n"
        f"`{report['command']}` on {m['cpu']} ({m['cores']} cores, f32 matmul "
        f"{m['matmul_gflops']:.0f} GFLOP/s), {report['seconds']:.0f} s. Rs (%) of each "
        "policy on the stored episodes of `suites/` (1,000 per scene unless fewer were "
        "asked), flown with each backend; gap = mjx - kinematic (points).\n\n"
        f"{table(report['rows'])}\n\nEpisode steps flown per second "
        f"({report['rates_of']} flown again, compilation excluded; a batch runs until its "
        f"longest episode ends): {rates}.\n"
    )
    for e in report["earlier"]:
        md += (
            f"\nRows of other policies kept from `{e['command']}` ({e['machine']['cpu']}, "
            f"f32 matmul {e['machine']['matmul_gflops']:.0f} GFLOP/s).\n"
        )
    return md


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--policy",
        action="append",
        metavar="NAME=PATH",
        help="a policy to fly (run or policy folder); repeat for more "
        f"(default: {' '.join(DEFAULT_POLICIES)})",
    )
    ap.add_argument("--scenes", nargs="+", default=list(PAPER_SCENES), choices=PAPER_SCENES)
    ap.add_argument("--episodes", type=int, default=1000, help="the first N of each suite")
    ap.add_argument("--dynamics", nargs="+", default=list(BACKENDS), choices=BACKENDS)
    ap.add_argument("--suites", default=str(ROOT / "suites"), help="folder of the scene suites")
    ap.add_argument("--out", default="results/sim2sim", help="writes OUT.md and OUT.json")
    ap.add_argument(
        "--merge", action="store_true", help="keep the other policies' rows already in OUT.json"
    )
    args = ap.parse_args(argv)
    if args.episodes < 1:
        raise SystemExit(f"error: --episodes={args.episodes} must be >= 1")
    out = Path(args.out)
    policies = {}
    for text in args.policy or DEFAULT_POLICIES:
        name, path = parse_policy(text)
        try:
            policies[name] = navjax.load_policy(path)
        except navjax.PolicyError as err:
            raise SystemExit(f"error: --policy {name}: {err}") from None
    old, earlier = [], []
    if args.merge:
        src = out.with_suffix(".json")
        if not src.is_file():
            raise SystemExit(f"error: --merge: no {src}")
        before = json.loads(src.read_text())
        old = [r for r in before["rows"] if r["policy"] not in policies]
        earlier = before.get("earlier", []) + [
            {k: before.get(k) for k in ("command", "machine", "env_steps_per_s", "rates_of")}
        ]

    gflops = matmul_gflops()
    info = machine()
    print(f"# {info['cpu']}, {info['cores']} cores, f32 matmul {gflops:.0f} GFLOP/s", flush=True)
    t0 = time.perf_counter()
    rows = evaluate_cells(
        policies, args.scenes, args.episodes, args.dynamics, Path(args.suites), print
    )
    total = time.perf_counter() - t0
    per_backend = rates(policies, args.scenes[0], args.episodes, args.dynamics, Path(args.suites))
    for backend, rate in per_backend.items():
        print(f"episode steps flown per second, {backend}: {rate:,.0f} ({args.scenes[0]})")
    rows = old + rows
    print(table(rows))
    command = " ".join(["python", "benchmarks/sim2sim.py", *(argv or sys.argv[1:])])
    out.parent.mkdir(parents=True, exist_ok=True)
    report = {
        "command": command,
        "machine": {**info, "matmul_gflops": gflops},
        "seconds": total,
        "env_steps_per_s": per_backend,
        "rates_of": f"{next(iter(policies))} on {args.scenes[0]}",
        "earlier": earlier,
        "rows": rows,
    }
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2))
    tmp.replace(out.with_suffix(".json"))
    out.with_suffix(".md").write_text(markdown(report))
    print(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
