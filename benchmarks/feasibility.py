"""What is possible at all on the stored suites, and how close policies come to it.

For each suite (static fields only; a field with moving obstacles gets no bound) the
feasibility bound of `navjax.evaluation.feasibility`: the share of episodes where a
path may exist (an upper bound on any policy's Rs), the share where one certainly
exists, and the shortest path against the straight line. With ``--run``, each policy's
Rs on the same episodes and its L_dis over the shortest path, on the episodes it flew
to the goal.

    python benchmarks/feasibility.py                                   # density-1..5
    python benchmarks/feasibility.py --episodes 200 --run results/default-run \\
        --run results/policies/ours-seed0
    python benchmarks/feasibility.py --suites --scenarios wall wall-clutter --seed 0 \\
        --run results/default-run            # episodes drawn here, not stored
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from navjax.xla import configure_cpu  # noqa: E402

configure_cpu()

import numpy as np  # noqa: E402

import navjax  # noqa: E402
from navjax.evaluation import feasibility as F  # noqa: E402
from navjax.evaluation import suites  # noqa: E402
from navjax.xla import machine  # noqa: E402

SUITES = [f"suites/density-{k}.npz" for k in range(1, 6)]


def policy_row(policy, suite, bound) -> dict:
    """Rs on the suite's episodes and L_dis / shortest over the successful ones."""
    res = suites.run(policy, suite)
    success = np.asarray(res["outcome"]) == navjax.env.SUCCESS
    both = success & bound.possible & bound.static
    ratio = np.asarray(res["path_length"])[both] / bound.shortest[both]
    return {
        "Rs": 100.0 * float(success.mean()),
        "path_over_shortest": float(ratio.mean()) if ratio.size else None,
        "successes_not_possible": int(np.sum(success & ~bound.possible & bound.static)),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suites", nargs="*", default=SUITES, help="stored suite files")
    ap.add_argument("--scenarios", nargs="*", default=[], help="scenarios to draw episodes of")
    ap.add_argument("--seed", type=int, default=0, help="the eval_key seed of drawn episodes")
    ap.add_argument("--episodes", type=int, default=200, help="the first N of each suite")
    ap.add_argument("--resolution", type=float, default=F.RESOLUTION, help="grid cell (m)")
    ap.add_argument("--run", action="append", default=[], help="a run or policy folder")
    ap.add_argument("--out", default="results/feasibility.json")
    args = ap.parse_args(argv)
    try:
        policies = {r: navjax.load_policy(r) for r in args.run}
        loaded = {p: suites.load(p).first(args.episodes) for p in args.suites}
        for name in args.scenarios:
            loaded[name] = suites.draw(name, args.seed, args.episodes)
    except (navjax.PolicyError, suites.SuiteError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    rows = []
    for path, suite in loaded.items():
        t0 = time.perf_counter()
        bound = F.feasibility(suite.scenes, suite.params, h=args.resolution)
        row = {"suite": path, **bound.summary(), "seconds": time.perf_counter() - t0}
        row["policies"] = {r: policy_row(p, suite, bound) for r, p in policies.items()}
        rows.append(row)
        print(f"{path}: possible {row['possible']}, certain {row['certain']}", flush=True)
    record = {"argv": sys.argv[1:], "rows": rows, "machine": machine()}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=1))
    print(table(record))
    m = record["machine"]
    print(f"\n{m['cpu']}, {m['cores']} cores, f32 matmul {m['matmul_gflops']} GFLOP/s; wrote {out}")
    return 0


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def table(record: dict) -> str:
    runs = list(record["rows"][0]["policies"]) if record["rows"] else []
    head = "| suite | episodes | path possible (%) | path certain (%) | shortest / straight |"
    head += "".join(f" {Path(r).name} Rs (%) | its L_dis / shortest |" for r in runs)
    lines = [head, "| --- |" + " ---: |" * (4 + 2 * len(runs))]
    for row in record["rows"]:
        ratio = row["shortest_over_straight"]
        cells = [
            Path(row["suite"]).stem,
            str(row["static"]),
            _pct(row["possible"]),
            _pct(row["certain"]),
            "-" if ratio is None else f"{ratio:.3f}",
        ]
        for r in runs:
            p = row["policies"][r]
            cells += [
                f"{p['Rs']:.1f}",
                "-" if p["path_over_shortest"] is None else f"{p['path_over_shortest']:.3f}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
