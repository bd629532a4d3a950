"""``python -m navjax.evaluate``: a trained policy on fresh episodes of a scenario or on
the stored episodes of a suite, scored (SPEC 7), with a trajectory figure or an
animation on request.

    python -m navjax.evaluate --run results/default-run --scenario density-3 --episodes 1000
    python -m navjax.evaluate --run runs/fast --suite suites/dynamic-5.npz --json m.json

The evaluation itself is `navjax.evaluation` (rollouts, metrics, suites); its public
functions are importable from here too (``from navjax.evaluate import evaluate``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import navjax
from navjax.evaluation import suites as suite_lib
from navjax.evaluation.host import record_episode, run_scenes_host
from navjax.evaluation.metrics import mean_ci, metrics, wilson
from navjax.evaluation.rollouts import (
    BATCH,
    batch_keys,
    eval_key,
    evaluate,
    evaluation_program,
    precompile,
    run_episodes,
    run_scenes,
)
from navjax.policy import PolicyError, load_policy

__all__ = [
    "BATCH",
    "batch_keys",
    "eval_key",
    "evaluate",
    "evaluation_program",
    "main",
    "mean_ci",
    "metrics",
    "precompile",
    "record_episode",
    "run_episodes",
    "run_scenes",
    "run_scenes_host",
    "wilson",
]


def _table(result: dict) -> str:
    rows = [f"{result['scenario']}: {result['episodes']} episodes"]
    for name, unit in (("Rs", "%"), ("Rc", "%"), ("Rl", "%"), ("L_dis", " m"), ("N_step", "")):
        m = result[name]
        rows.append(
            f"  {name:<7}{m['value']:9.2f}{unit:<3} 95% CI [{m['ci95'][0]:.2f}, {m['ci95'][1]:.2f}]"
        )
    return "\n".join(rows)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m navjax.evaluate", description="Evaluate a trained policy on a scenario."
    )
    ap.add_argument("--run", required=True, help="run directory (or policy directory)")
    ap.add_argument("--scenario", default="train", help="a scenario name, or a scene file (.yaml)")
    ap.add_argument(
        "--suite", help="a suite file (.npz, python -m navjax.suite): its stored episodes"
    )
    ap.add_argument("--episodes", type=int, default=1000, help="fresh episodes (not with --suite)")
    ap.add_argument("--seed", type=int, default=0, help="their eval_key seed")
    ap.add_argument(
        "--dynamics",
        choices=("kinematic", "mjx"),
        default="kinematic",
        help="how the UAV executes its commands: exactly, or as an MJX quadrotor",
    )
    ap.add_argument("--json", help="write the metrics here")
    ap.add_argument("--gif", help="write an animation of one episode here")
    ap.add_argument("--trajectories", help="write a trajectory figure (PNG) here")
    return ap


def _score(args, policy, where) -> dict:
    """The metrics of ``policy`` on the suite or the scenario's fresh episodes."""
    if args.suite:
        result = suite_lib.evaluate(policy, where, dynamics=args.dynamics)
        result.update(suite=str(args.suite), run=str(args.run), dynamics=args.dynamics)
        result["scenario"] = f"{args.suite} ({where.name}, seed {where.meta.get('seed')})"
        return result
    env, params = where
    res = run_episodes(policy, env, params, eval_key(args.seed), args.episodes)
    result = metrics(res["outcome"], res["length"], res["path_length"])
    result.update(scenario=args.scenario, seed=args.seed, run=str(args.run), dynamics=args.dynamics)
    return result


def _figures(args, policy, env, params) -> None:
    """The trajectory figure and the animation the arguments ask for."""
    from navjax.env.lidar import beam_angles
    from navjax.evaluation import plots

    key = eval_key(args.seed)
    if args.trajectories:
        n = min(args.episodes, 100)
        tr = run_episodes(policy, env, params, key, n, trajectories=True, same_scene=True)
        plots.trajectories(
            tr["obstacles"],
            tr["path"],
            tr["outcome"],
            tr["length"],
            args.trajectories,
            start=params.start,
            goals=tr["goal"],
            title=f"{policy.name or args.run} on {args.scenario}, {n} flights",
        )
    if args.gif:
        ep = record_episode(policy, env, params, key)
        angles = np.asarray(beam_angles(params))
        plots.episode_gif(ep, ep["obstacles"], angles, args.gif, goal=ep["goal"])
        outcome = ("running", "success", "collision", "timeout")[ep["outcome"]]
        print(f"wrote {args.gif} ({len(ep['pos'])} frames, outcome {outcome})")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes={args.episodes} must be >= 1", file=sys.stderr)
        return 2
    if args.suite and (args.gif or args.trajectories):
        print("error: --gif and --trajectories take a --scenario, not a --suite", file=sys.stderr)
        return 2
    try:
        policy = load_policy(args.run)
        if args.suite:
            where = suite_lib.load(args.suite)
        else:
            where = navjax.make_env(args.scenario, dynamics=args.dynamics, **policy.env_overrides())
    except (PolicyError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    result = _score(args, policy, where)
    print(_table(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))
    if not args.suite:
        _figures(args, policy, *where)
    return 0


if __name__ == "__main__":
    from navjax import shutdown

    shutdown.exit(main())
