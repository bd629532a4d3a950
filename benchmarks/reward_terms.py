"""Where an episode's reward goes: each of the seven terms, summed over a flight, for
the flights that reached the goal and for those that crashed.

    python benchmarks/reward_terms.py --scenario corridor-clutter density-5 \
        --set reward_distance=geodesic                       # the plan follower
    python benchmarks/reward_terms.py --run results/default-run --scenario density-5
    python benchmarks/reward_terms.py --scenario corridor-clutter \
        --set near_penalty=2.5 warn_penalty=1.0            # another reward, same flights

A flight's return is what a learner is trained to raise. Where the flights that reach
the goal return less than a crash, crashing early is the better policy under that
reward. Each policy flies fresh episodes (``eval_key(--seed)``) of each scenario, with
the reward schedule at episode ``--episode`` (8,000: the end of the fast recipe's
schedule); the flights do not depend on the reward, only the sums do. A table goes to
stdout with the machine; ``--out`` writes the record.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from navjax.xla import configure_cpu  # noqa: E402

configure_cpu()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import navjax  # noqa: E402
from navjax.classical import plan_follower  # noqa: E402
from navjax.env.reward import RewardTerms  # noqa: E402
from navjax.evaluation.rollouts import batch_keys, eval_key  # noqa: E402
from navjax.xla import machine  # noqa: E402

TERMS = tuple(RewardTerms.__dataclass_fields__)
OUTCOMES = {"success": 1, "collision": 2}


def _value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return text


def overrides(pairs: list[str]) -> dict:
    """``--set``'s KEY=VALUE pairs as env params overrides; ValueError for one without
    an equals sign."""
    bad = [p for p in pairs if "=" not in p]
    if bad:
        raise ValueError(f"--set {bad[0]}: each KEY=VALUE")
    return {k: _value(v) for k, v in (p.split("=", 1) for p in pairs)}


_reset = jax.jit(jax.vmap(navjax.NavEnv().reset, in_axes=(0, None)))


@functools.partial(jax.jit, static_argnames="steps")
def _fly(start, policy, params, steps: int):
    """``steps`` steps of every flight from ``start``; ended flights keep their sums.
    One program for every reward: its coefficients are leaves of ``params``."""
    step = jax.vmap(navjax.NavEnv().step, in_axes=(None, 0, 0, None))

    def body(c, _):
        obs, state, done, total, outcome = c
        o, s, _, d, info = step(jax.random.key(0), state, policy(obs), params)
        live = ~done

        def keep(new, old):
            return jnp.where(live.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)

        total = {k: total[k] + jnp.where(live, info[k], 0.0) for k in TERMS}
        outcome = jnp.where(live & d, info["outcome"], outcome)
        return (keep(o, obs), jax.tree.map(keep, s, state), done | d, total, outcome), None

    return jax.lax.scan(body, start, None, length=steps)[0]


def sums(policy, scenario: str, episodes: int, seed: int, episode: float, fields: dict) -> dict:
    """Per flight: its outcome and each term summed over its steps."""
    params = navjax.make_env(scenario, **fields)[1]
    params = params.replace(episode=float(episode))
    keys = batch_keys(eval_key(seed), 0, episodes)
    obs, state = _reset(keys, params)
    zeros = jnp.zeros(episodes)
    start = (obs, state, zeros.astype(bool), {k: zeros for k in TERMS}, zeros.astype(jnp.int32))
    *_, total, outcome = _fly(start, policy, params, int(params.max_steps))
    return {"outcome": np.asarray(outcome), **{k: np.asarray(v) for k, v in total.items()}}


def summary(flights: dict) -> dict:
    """Per outcome (success, collision): the flights' share and each term's mean sum,
    and the return (the terms' total)."""
    out = {}
    for name, code in OUTCOMES.items():
        mask = flights["outcome"] == code
        row = {"share": 100.0 * float(mask.mean())}
        for k in TERMS:
            row[k] = float(flights[k][mask].mean()) if mask.any() else None
        row["return"] = sum(row[k] for k in TERMS) if mask.any() else None
        out[name] = row
    return out


def table(record: dict) -> str:
    head = ["scenario", "flights", "share (%)", *TERMS, "return"]
    lines = ["| " + " | ".join(head) + " |", "| --- | --- |" + " ---: |" * (len(head) - 2)]
    for scenario, rows in record["scenarios"].items():
        for name, row in rows.items():
            cells = [f"{row['share']:.0f}"] + [
                "-" if row[k] is None else f"{row[k]:,.0f}" for k in (*TERMS, "return")
            ]
            lines.append(f"| {scenario} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", help="a run or policy folder (default: the plan follower)")
    ap.add_argument("--scenario", nargs="+", default=["corridor-clutter"])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1, help="the eval_key seed of the episodes")
    ap.add_argument("--episode", type=float, default=8000.0, help="the schedule's counter E")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="env params")
    ap.add_argument("--out", help="write the record (JSON) here")
    args = ap.parse_args(argv)
    try:
        fields = overrides(args.set)
        if args.run:
            policy = navjax.load_policy(args.run)
            fields = {**fields, **policy.env_overrides()}
            name = args.run
        else:
            fields = {**fields, "state_space": "plan"}
            policy = plan_follower(navjax.make_env(args.scenario[0], **fields)[1])
            name = "the plan follower"
        record = {"policy": name, "set": args.set, "episode": args.episode, "scenarios": {}}
        for scenario in args.scenario:
            flights = sums(policy, scenario, args.episodes, args.seed, args.episode, fields)
            record["scenarios"][scenario] = summary(flights)
    except (navjax.PolicyError, ValueError, TypeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    record["machine"] = machine()
    print(f"{name}, {args.episodes} episodes each, schedule at E = {args.episode:,.0f}")
    print(table(record))
    m = record["machine"]
    print(f"\n{m['cpu']}, {m['cores']} cores, f32 matmul {m['matmul_gflops']} GFLOP/s")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
