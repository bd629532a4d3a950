"""Does a policy care which way its goal lies? Rs on a scenario with its goals as they
are and turned about the start.

    python benchmarks/directions.py --run results/default-run --run results/policies/sac-seed0

Each policy flies the same fresh episodes (``eval_key(--seed)``) of ``--scenario``
twice: with its goals, and with every goal turned by ``--turn`` degrees about the
start. A table goes to stdout, with the machine.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from navjax.xla import configure_cpu  # noqa: E402

configure_cpu()

import numpy as np  # noqa: E402

import navjax  # noqa: E402
from navjax.evaluation.rollouts import eval_key, evaluate  # noqa: E402
from navjax.xla import machine  # noqa: E402


def turned_goals(scenario: str, degrees: float) -> list[list[float]]:
    """The scenario's goals turned about its start by ``degrees``."""
    p = navjax.make_env(scenario)[1]
    start, goals = np.asarray(p.start, float), np.asarray(p.goals, float).reshape(-1, 2)
    a = math.radians(degrees)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return ((goals - start) @ rot.T + start).tolist()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", action="append", required=True, help="a run or policy folder")
    ap.add_argument("--scenario", default="train")
    ap.add_argument("--turn", type=float, default=45.0, help="degrees")
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        policies = {r: navjax.load_policy(r) for r in args.run}
        goals = turned_goals(args.scenario, args.turn)
    except (navjax.PolicyError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"| policy | state | Rs (%), goals as drawn | Rs (%), goals turned {args.turn:g} deg |")
    print("| --- | --- | ---: | ---: |")
    for run, p in policies.items():
        common = dict(state_space=p.state_space)
        a = evaluate(p, args.scenario, eval_key(args.seed), args.episodes, **common)
        b = evaluate(p, args.scenario, eval_key(args.seed), args.episodes, goals=goals, **common)
        rates = f"{a['Rs']['value']:.1f} | {b['Rs']['value']:.1f}"
        print(f"| {Path(run).name} | {p.state_space} | {rates} |")
    m = machine()
    print(f"\n{m['cpu']}, {m['cores']} cores, f32 matmul {m['matmul_gflops']} GFLOP/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
