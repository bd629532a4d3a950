"""How good a policy is everywhere: the held-out suite, the ten paper suites, the
feasibility bound and the classical references (DistBug; the plan follower, which
flies the way planned on the map its LiDAR has built), in one table and one figure.

The held-out suite (`suites/heldout/`) holds fixed episodes of families and numbers
that no training mix draws: other layouts' sizes, tilts, openings and counts, other
start-goal directions, denser clutter with larger obstacles, faster movers in every
direction. It never feeds training, a stop rule or a choice of design.

    python benchmarks/generalise.py --build              # draw suites/heldout/ (once)
    python benchmarks/generalise.py --run results/default-run --bug --bug-steps 2000
    python benchmarks/generalise.py --run results/default-run --follower  # the plan follower
    python benchmarks/generalise.py --run results/default-run --carrot  # flown to a carrot
    python benchmarks/generalise.py --figure-layouts     # one episode of each family
    python benchmarks/generalise.py --mix configs/generalist.yaml --follower \
        --mix-set env.params.plan_sweeps=2 --follower-set slow_turn=4.0  # on a mix
    python benchmarks/generalise.py --follower --follower-steps 2000 \
        --follower-set plan_inflate=2 plan_inflate_cost=2  # its plan's ring, given time

Per suite: the feasibility bound (the share of episodes where a path may exist that a
flight can cover before its timeout; for moving fields that of the static part, a
looser bound), and per policy Rs, Rc, Rl,
Rs as a share of the bound and L_dis over the shortest path (episodes it flew to the
goal). Bounds are cached by the suite file's hash in ``--bounds``. ``--scenarios``
adds episodes drawn here (``eval_key(--seed)``) of named scenarios: the training
families, for comparison with the held-out ones.
"""

from __future__ import annotations

import argparse
import hashlib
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
from navjax import config  # noqa: E402
from navjax.classical import bug, plan_follower  # noqa: E402
from navjax.env import PAPER_SCENES, SUCCESS, make_params  # noqa: E402
from navjax.env.layouts import SCENARIOS as LAYOUT_SCENARIOS  # noqa: E402
from navjax.env.plan import PLAN_FIELDS  # noqa: E402
from navjax.evaluation import feasibility as F  # noqa: E402
from navjax.evaluation import suites  # noqa: E402
from navjax.policy import flight_fields  # noqa: E402
from navjax.xla import machine  # noqa: E402

HELDOUT_DIR = ROOT / "suites" / "heldout"
HELDOUT_SEED = 7  # eval_key(7): no evaluation elsewhere draws from it
PATH = {"start": [0.0, -7.0], "goals": [[0.0, 7.0]]}
MOVERS = {"obstacle_region": [-10.0, 10.0, -5.0, 5.0], "obstacle_direction": "any"}

# Family: (base scenario, overrides). None of these numbers is a training family's.
HELDOUT = {
    "wall-tilted": ("wall-clutter", {"layout_tilt": 0.6, "layout_opening": 1.4,
                                     "layout_offset": 1.5, "num_cylinders": 25, "num_boxes": 25}),
    "shelves-dense": ("shelves", {"layout_count": 4, "layout_spacing": 2.4, "layout_opening": 1.3,
                                  "layout_tilt": 0.15, "layout_spread": 6.0}),
    "corridor-narrow": ("corridor", {"layout_spacing": 2.2, "layout_count": 6,
                                     "layout_opening": 0.9}),
    "rooms-turned": ("rooms", {"layout_spacing": 3.4, "layout_opening": 1.0, "layout_tilt": 1.2}),
    "cup-wide": ("cup-clutter", {"layout_spacing": 5.0, "layout_depth": 2.8, "layout_offset": -0.5,
                                 "layout_spread": 1.0, "num_cylinders": 20, "num_boxes": 20}),
    "dead-end-deep": ("dead-end", {"layout_spacing": 1.3, "layout_depth": 4.5,
                                   "layout_offset": -0.5, "layout_spread": 0.3}),
    "diagonal-dense": ("density-5", {"start": [-6.5, -6.5], "goals": [[6.5, 6.5]],
                                     "num_cylinders": 110, "num_boxes": 110,
                                     "cylinder_radius": 0.2, "box_half_size": 0.15}),
    "movers-any": ("dynamic-5", {**MOVERS, "num_cylinders": 20, "num_boxes": 20,
                                 "obstacle_speed": 0.15, "obstacle_speed_max": 0.25}),
    "shelves-movers-any": ("shelves-movers", {**MOVERS, "layout_count": 2, "layout_spacing": 4.0,
                                              "num_cylinders": 10, "num_boxes": 10,
                                              "obstacle_speed": 0.15}),
    "slanted-shelves-clutter": ("shelves-clutter", {"start": [-7.0, -2.0], "goals": [[7.0, 3.0]],
                                                    "layout_count": 2, "layout_spacing": 5.0,
                                                    "num_cylinders": 40, "num_boxes": 40}),
}  # fmt: skip


def build(episodes: int, force: bool) -> list[Path]:
    """Draw every held-out family's episodes into ``suites/heldout/<family>.npz``."""
    written = []
    for name, (base, overrides) in HELDOUT.items():
        path = HELDOUT_DIR / f"{name}.npz"
        if path.exists() and not force:
            raise FileExistsError(f"{path} exists; pass --force to draw it again")
        suite = suites.draw(base, HELDOUT_SEED, episodes, **overrides)
        meta = {**suite.meta, "scenario": f"heldout/{name}", "base": base, "overrides": overrides}
        suites.save(suites.Suite(suite.scenes, suite.params, meta), path)
        written.append(path)
        print(f"wrote {path} ({episodes} episodes of {base} with {overrides})", flush=True)
    return written


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def bound_of(path: Path, suite, cache: dict) -> dict:
    """The suite's feasibility (possible and shortest per episode), from the cache when
    the file is unchanged: a suite's first N episodes read the first N of a longer
    entry, so a short check adds nothing to the cache."""
    if isinstance(path, str):  # episodes drawn here: keyed by what drew them
        key, digest = f"{path}:seed{suite.meta['seed']}:{len(suite)}", "drawn"
    else:
        key = f"{path.relative_to(ROOT) if path.is_absolute() else path}:{len(suite)}"
        digest = _digest(path)
    n = len(suite)
    stem = key.rsplit(":", 1)[0]
    for k, hit in cache.items():
        longer = digest != "drawn" and k.rsplit(":", 1)[0] == stem and int(k.rsplit(":")[-1]) >= n
        if hit["digest"] == digest and (k == key or longer):
            return {**hit, **{f: hit[f][:n] for f in ("static", "possible", "shortest")}}
    b = F.feasibility(suite.scenes, suite.params, movers="drop")
    cache[key] = {
        "digest": digest,
        "static": b.static.tolist(),
        "possible": b.possible.tolist(),
        "shortest": [None if not np.isfinite(x) else float(x) for x in b.shortest],
    }
    return cache[key]


def _shortest(bound: dict) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in bound["shortest"]])


def possible_in_time(bound: dict, params) -> np.ndarray:
    """(E,) the bound's episodes where a path may exist that a flight can cover before
    the timeout (`navjax.evaluation.feasibility.in_time`)."""
    return F.in_time(np.asarray(bound["possible"]), _shortest(bound), params)


def row(policy, suite, bound: dict) -> dict:
    """Rs, Rc, Rl, Rs over the bound and L_dis over the shortest path on one suite."""
    res = suites.run(policy, suite)
    outcome = np.asarray(res["outcome"])
    success = outcome == SUCCESS
    possible = possible_in_time(bound, suite.params)
    shortest = _shortest(bound)
    both = success & possible & np.isfinite(shortest)
    ratio = np.asarray(res["path_length"])[both] / shortest[both]
    rs = 100.0 * float(success.mean())
    cap = 100.0 * float(possible.mean())
    return {
        "Rs": rs,
        "Rc": 100.0 * float(np.mean(outcome == 2)),
        "Rl": 100.0 * float(np.mean(outcome == 3)),
        "of_bound": 100.0 * rs / cap if cap else None,
        "path_over_shortest": float(ratio.mean()) if ratio.size else None,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    ap.add_argument("--build", action="store_true", help="draw suites/heldout/ and stop")
    ap.add_argument("--force", action="store_true", help="with --build: draw over old files")
    ap.add_argument("--episodes", type=int, default=200, help="the first N of each suite")
    ap.add_argument("--run", action="append", default=[], help="a run or policy folder")
    ap.add_argument("--bug", action="store_true", help="fly the classical reference too")
    ap.add_argument("--bug-steps", type=int, default=0, help="and again with this timeout")
    ap.add_argument(
        "--follower", action="store_true", help="fly the plan follower (state_space=plan) too"
    )
    ap.add_argument(
        "--follower-steps", type=int, default=0, help="with --follower: and again with this timeout"
    )
    ap.add_argument(
        "--carrot",
        action="store_true",
        help="fly each proposed-state policy again with its goal on the planned way "
        "(state_space=carrot)",
    )
    ap.add_argument(
        "--carrot-set",
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        help="with --carrot: the plan's fields the carrot is read on (plan_inflate, ...)",
    )
    ap.add_argument("--no-paper", action="store_true", help="the held-out suite alone")
    ap.add_argument(
        "--scenarios", nargs="*", default=[], help="also episodes drawn here of these scenarios"
    )
    ap.add_argument("--seed", type=int, default=0, help="the eval_key seed of drawn episodes")
    ap.add_argument(
        "--mix",
        help="only this config's training mix: each policy on its final evaluation's "
        "episodes (no bound)",
    )
    ap.add_argument(
        "--mix-set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="with --mix: overrides of that config, e.g. env.params.plan_sweeps=2",
    )
    ap.add_argument(
        "--follower-set",
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        help="the plan follower's numbers (keep, push, turn_gain, slow_turn, slow_ahead) "
        "and its plan's fields (plan_cells, plan_sweeps, plan_window, plan_inflate, "
        "plan_inflate_cost)",
    )
    ap.add_argument("--bounds", default="results/generalise-bounds.json")
    ap.add_argument(
        "--add-to",
        help="a record of this script (its suites): add these policies' rows to it and "
        "write it back, with its tables (instead of --out)",
    )
    ap.add_argument(
        "--join",
        nargs="+",
        metavar="RECORD",
        help="records of this script on the same suites: one record of all their rows, "
        "in the order given, with its tables and figure (flies nothing)",
    )
    ap.add_argument("--out", default="results/generalise.json")
    ap.add_argument("--figure", default="results/figures/generalise.png")
    ap.add_argument("--figure-layouts", action="store_true", help="draw the families and stop")
    args = ap.parse_args(argv)
    try:
        if args.build:
            build(args.episodes, args.force)
            return 0
        if args.figure_layouts:
            return figure_layouts()
        if args.join:
            return write(join(args.join), args)
        args.numbers = follower_numbers(args)
        policies = {name: navjax.load_policy(r) for name, r in run_names(args.run).items()}
        carrot_plan = key_values("--carrot-set", args.carrot_set)
        if carrot_plan and not args.carrot:
            raise ValueError("--carrot-set sets the carrot's plan: add --carrot")
        if args.carrot:
            policies = with_carrot(policies, carrot_plan)
        if args.mix:
            follower = args.numbers if args.follower else None
            return on_mix(args.mix, policies, follower, args.mix_set)
        paths = sorted(HELDOUT_DIR.glob("*.npz"))
        if not paths:
            raise suites.SuiteError(f"{HELDOUT_DIR} holds no suite; run with --build first")
        if not args.no_paper:
            paths += [ROOT / "suites" / f"{s}.npz" for s in PAPER_SCENES]
        loaded = {p: suites.load(p).first(args.episodes) for p in paths}
        for name in args.scenarios:
            loaded[name] = suites.draw(name, args.seed, args.episodes)
    except (
        navjax.PolicyError,
        suites.SuiteError,
        ValueError,
        FileExistsError,
        config.ConfigError,
    ) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.add_to:
        try:
            base = json.loads(Path(args.add_to).read_text())
            wanted = [r["suite"] for r in base["rows"]]
        except (OSError, ValueError, KeyError, TypeError) as err:
            print(f"error: --add-to {args.add_to}: not a record of this script ({err})",
                  file=sys.stderr)  # fmt: skip
            return 2
        loaded = {k: v for k, v in loaded.items() if v.name in wanted}
        missing = sorted(set(wanted) - {v.name for v in loaded.values()})
        if missing:
            print(f"error: --add-to {args.add_to}: holds {missing[0]}, which this command "
                  "does not fly (give the same --scenarios)", file=sys.stderr)  # fmt: skip
            return 2
    record = evaluate_all(loaded, policies, args)
    if args.add_to:
        record, args.out = merge(base, record), args.add_to
    return write(record, args)


def write(record: dict, args) -> int:
    """The record to ``args.out``, its tables beside it and its figure."""
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=1))
    tables = "\n\n".join([summary(record)] + [table(record, w) for w in ("Rs", "RcRl", "path")])
    out.with_suffix(".md").write_text(tables + "\n")
    print(tables)
    figure(record, Path(args.figure))
    m = record["added"][-1]["machine"] if record.get("added") else record["machine"]
    print(f"\n{m['cpu']}, {m['cores']} cores, f32 matmul {m['matmul_gflops']} GFLOP/s; "
          f"wrote {out} and {args.figure}")  # fmt: skip
    return 0


def with_carrot(policies: dict, plan: dict | None = None) -> dict:
    """``policies`` and, after each of the proposed state, the same network flown to a
    carrot on the planned way (``state_space="carrot"``: the same 83 entries, d_goal
    and beta read to a point down the way), as a row "NAME, to the carrot", the plan
    under the fields ``plan`` (`navjax.env.plan.PLAN_FIELDS`, checked as the plan
    follower's are) where given. ValueError where none reads the proposed state."""
    fields = plan_fields(plan or {})
    note = "".join(f" {k}={v}" for k, v in fields.items())
    out = {}
    for name, policy in policies.items():
        out[name] = policy
        if policy.state_space == "proposed":
            env_fields = tuple(sorted({**dict(policy.env_fields), **fields}.items()))
            out[f"{name}, to the carrot{note}"] = policy.replace(
                state_space="carrot", env_fields=env_fields
            )
    if len(out) == len(policies):
        raise ValueError("--carrot flies proposed-state policies to a carrot: no --run has one")
    return out


def key_values(flag: str, given: list[str]) -> dict:
    """NAME=VALUE arguments by name; ValueError where one is not NAME=VALUE."""
    out = dict(n.split("=", 1) for n in given if "=" in n)
    if len(out) != len(given):
        raise ValueError(f"{flag} {' '.join(given)}: each NAME=VALUE")
    return out


def plan_fields(given: dict) -> dict:
    """``given`` plan fields, typed and checked as the plan follower takes them;
    ValueError naming the first that is not a plan field or is refused."""
    unknown = sorted(set(given) - set(PLAN_FIELDS))
    if unknown:
        raise ValueError(f"--carrot-set: {unknown[0]!r} is not one of {', '.join(PLAN_FIELDS)}")
    follower = plan_follower(make_params("train", state_space="plan"), **given)
    return dict(follower.env_fields)


def follower_numbers(args) -> dict:
    """``--follower-set``'s numbers by name; ValueError where one is not NAME=VALUE,
    where the follower has no such number or plan field or refuses its value, or where
    there is no ``--follower`` to take them: before anything flies."""
    numbers = key_values("--follower-set", args.follower_set)
    if numbers and not args.follower:
        raise ValueError("--follower-set sets the plan follower's numbers: add --follower")
    if args.follower_steps and not args.follower:
        raise ValueError("--follower-steps flies the plan follower again: add --follower")
    for flag, steps in (("--bug-steps", args.bug_steps), ("--follower-steps", args.follower_steps)):
        if steps < 0:
            raise ValueError(f"{flag} {steps}: a timeout in steps, at least 1")
    if args.follower:
        plan_follower(make_params("train", state_space="plan"), **numbers)
    return numbers


def run_names(runs: list[str]) -> dict:
    """Each ``--run`` folder by the name its rows carry: the folder's name, or, where two
    folders share it, its parent's name and its own (``fixed/generalist-seed0``).
    ValueError for a folder given twice."""
    paths = [Path(r) for r in runs]
    short = [p.name for p in paths]
    names = [f"{p.parent.name}/{p.name}" if short.count(p.name) > 1 else p.name for p in paths]
    for name in names:
        if names.count(name) > 1:
            raise ValueError(f"--run: two folders are both named {name!r}")
    return dict(zip(names, runs, strict=True))


def on_mix(path: str, policies: dict, follower: dict | None = None, overrides=()) -> int:
    """Each policy on a config's training mix (with ``overrides``): the episodes of its
    final evaluation (``eval_key(train.eval_seed)``, ``train.eval_episodes`` of them);
    with ``follower`` (its numbers, or {}) the plan follower too."""
    from navjax.evaluation.rollouts import eval_key, evaluate
    from navjax.spec import resolve

    spec = resolve(config.load(path, list(overrides)))
    if not spec.cfg.env.mix:
        raise ValueError(f"{path}: env.mix is empty; --mix needs a config with a mix")
    t = spec.cfg.train
    if follower is not None:
        policies = {
            **policies,
            " ".join(["plan follower", *(f"{k}={v}" for k, v in follower.items())]): plan_follower(
                spec.params.replace(state_space="plan"), **follower
            ),
        }
    lines = [
        f"| policy | Rs (%) on the mix of {' '.join([path, *overrides])} | Rc (%) | Rl (%) |",
        "| --- | ---: | ---: | ---: |",
    ]
    for name, policy in policies.items():
        params = spec.params.replace(episode=0.0, **flight_fields(policy))
        r = evaluate(policy, params, eval_key(t.eval_seed), t.eval_episodes, width=200)
        lines.append(f"| {name} | " + " | ".join(
            f"{r[k]['value']:.1f} [{r[k]['ci95'][0]:.1f}, {r[k]['ci95'][1]:.1f}]"
            for k in ("Rs", "Rc", "Rl")) + " |")  # fmt: skip
    m = machine()
    print("\n".join(lines))
    print(f"\n{m['cpu']}, {m['cores']} cores, f32 matmul {m['matmul_gflops']} GFLOP/s")
    return 0


def evaluate_all(loaded: dict, policies: dict, args) -> dict:
    """Every policy (and the reference) on every suite, with the bounds."""
    bounds_path = Path(args.bounds)
    cache = json.loads(bounds_path.read_text()) if bounds_path.exists() else {}
    t0 = time.perf_counter()
    rows = []
    for path, suite in loaded.items():
        bound = bound_of(path, suite, cache)
        if any(v is bound for v in cache.values()):  # computed here, not read
            bounds_path.parent.mkdir(parents=True, exist_ok=True)
            bounds_path.write_text(json.dumps(cache))
        entry = {
            "suite": suite.name,
            "episodes": len(suite),
            "moving": not all(bound["static"]),
            "bound": 100.0 * float(np.mean(possible_in_time(bound, suite.params))),
            "bound_untimed": 100.0 * float(np.mean(bound["possible"])),
            "policies": {name: row(p, suite, bound) for name, p in policies.items()},
        }
        if args.bug:
            reference = bug(suite.params_for("proposed"))
            entry["policies"]["bug"] = row(reference, suite, bound)
            if args.bug_steps:
                longer = suite.with_timeout(args.bug_steps)
                label = f"bug ({args.bug_steps} steps)"
                entry["policies"][label] = row(bug(longer.params_for("proposed")), longer, bound)
        if args.follower:
            name = " ".join(["plan follower", *(f"{k}={v}" for k, v in args.numbers.items())])
            reference = plan_follower(suite.params_for("plan"), **args.numbers)
            entry["policies"][name] = row(reference, suite, bound)
            if args.follower_steps:
                longer = suite.with_timeout(args.follower_steps)
                reference = plan_follower(longer.params_for("plan"), **args.numbers)
                label = f"{name} ({args.follower_steps} steps)"
                entry["policies"][label] = row(reference, longer, bound)
        rows.append(entry)
        print(f"{suite.name}: bound {entry['bound']:.1f}%  " + "  ".join(
            f"{k} {v['Rs']:.1f}" for k, v in entry["policies"].items()), flush=True)  # fmt: skip
    return {
        "argv": sys.argv[1:],
        "rows": rows,
        "seconds": time.perf_counter() - t0,
        "machine": machine(),
    }


def join(paths: list[str]) -> dict:
    """The records at ``paths`` as one: each suite's policies in the order given, the
    first record's command, time and machine, the others' in ``added``. ValueError
    where one cannot be read or their suites differ."""
    records = []
    for path in paths:
        try:
            records.append(json.loads(Path(path).read_text()))
            suites_of = [r["suite"] for r in records[-1]["rows"]]
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ValueError(f"--join {path}: not a record of this script ({err})") from None
        if suites_of != [r["suite"] for r in records[0]["rows"]]:
            raise ValueError(f"--join {path}: its suites are not those of {paths[0]}")
    base = records[0]
    rows = [
        {**row, "policies": {k: v for r in records for k, v in r["rows"][i]["policies"].items()}}
        for i, row in enumerate(base["rows"])
    ]
    added = [{k: r[k] for k in ("argv", "seconds", "machine")} for r in records[1:]]
    return {**base, "rows": rows, "added": [*base.get("added", []), *added]}


def merge(base: dict, new: dict) -> dict:
    """``base`` with ``new``'s policies added to each suite's row, before the classical
    references; ``new``'s command, time and machine go in ``base["added"]``."""
    by_suite = {r["suite"]: r["policies"] for r in new["rows"]}
    references = ("bug", "plan follower")
    for r in base["rows"]:
        old = r["policies"]
        learned = {k: v for k, v in old.items() if not k.startswith(references)}
        rest = {k: v for k, v in old.items() if k.startswith(references)}
        r["policies"] = {**learned, **by_suite[r["suite"]], **rest}
    added = {k: new[k] for k in ("argv", "seconds", "machine")}
    return {**base, "added": [*base.get("added", []), added]}


def _f(x, digits=1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def table(record: dict, what: str = "Rs") -> str:
    """Markdown, a row per suite and a column per policy: ``what`` is "Rs" (its share
    of the bound in brackets), "RcRl" (Rc / Rl) or "path" (L_dis over the shortest
    path); the last row is the mean over the held-out families."""
    rows = record["rows"]
    names = list(rows[0]["policies"]) if rows else []
    lines = ["| suite | bound (%) | " + " | ".join(names) + " |",
             "| --- | ---: |" + " ---: |" * len(names)]  # fmt: skip
    cell = {
        "Rs": lambda p: f"{p['Rs']:.1f} ({_f(p['of_bound'], 0)})",
        "RcRl": lambda p: f"{_f(p.get('Rc'))} / {_f(p.get('Rl'))}",
        "path": lambda p: _f(p["path_over_shortest"], 3),
    }[what]
    for r in rows:
        bound = _f(r["bound"]) + (" (static part)" if r["moving"] else "")
        lines.append(f"| {r['suite']} | {bound} | " + " | ".join(
            cell(r["policies"][n]) for n in names) + " |")  # fmt: skip
    held = [r for r in rows if r["suite"].startswith("heldout/")]
    if held and what == "Rs":
        mean = lambda n, k: float(np.mean([r["policies"][n][k] for r in held]))  # noqa: E731
        cells = [f"{mean(n, 'Rs'):.1f} ({mean(n, 'of_bound'):.0f})" for n in names]
        bound = float(np.mean([r["bound"] for r in held]))
        lines.append(f"| held-out mean | {bound:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _group(suite: str) -> str:
    if suite.startswith("heldout/"):
        return "held out"
    return "paper suites" if suite in PAPER_SCENES else "training families"


def summary(record: dict) -> str:
    """Markdown, a row per policy: its mean Rs over the held-out suite (and as a share
    of the bound) and over the paper's suites, and the bounds' means."""
    groups = {g: [r for r in record["rows"] if _group(r["suite"]) == g]
              for g in ("held out", "paper suites")}  # fmt: skip
    names = list(record["rows"][0]["policies"]) if record["rows"] else []
    lines = ["| policy | held-out suite: mean Rs (% of bound) | paper suites: mean Rs |",
             "| --- | ---: | ---: |"]  # fmt: skip

    def mean(rows, f):
        return float(np.mean([f(r) for r in rows])) if rows else float("nan")

    held, paper = groups["held out"], groups["paper suites"]
    for n in names:
        rs = mean(held, lambda r, n=n: r["policies"][n]["Rs"])
        share = mean(held, lambda r, n=n: r["policies"][n]["of_bound"] or 0.0)
        lines.append(f"| {n} | {rs:.1f} ({share:.0f}) | "
                     f"{mean(paper, lambda r, n=n: r['policies'][n]['Rs']):.1f} |")  # fmt: skip
    lines.append(f"| the bound | {mean(held, lambda r: r['bound']):.1f} | "
                 f"{mean(paper, lambda r: r['bound']):.1f} |")  # fmt: skip
    return "\n".join(lines)


def figure(record: dict, path: Path) -> None:
    """Grouped bars: each policy's Rs per suite, the bound as a black tick; the
    held-out suite, the paper's suites and the training families apart."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = record["rows"]
    names = list(rows[0]["policies"]) if rows else []
    x = np.arange(len(rows))
    width = 0.8 / max(1, len(names))
    fig, ax = plt.subplots(figsize=(max(8, 0.6 * len(rows) + 2), 4.6))
    for k, n in enumerate(names):
        ax.bar(x + (k - (len(names) - 1) / 2) * width, [r["policies"][n]["Rs"] for r in rows],
               width, label=n)  # fmt: skip
    ax.scatter(x, [r["bound"] for r in rows], marker="_", s=400, color="black", label="bound")
    groups = [_group(r["suite"]) for r in rows]
    for i in range(len(rows)):
        if i == 0 or groups[i] != groups[i - 1]:
            if i:
                ax.axvline(i - 0.5, color="0.6", lw=0.8)
            ax.text(i - 0.4, 103, groups[i], fontsize=8, va="bottom")
    ax.set_xticks(x, [r["suite"].replace("heldout/", "") for r in rows], rotation=60, ha="right")
    ax.set_ylabel("Rs (%)")
    ax.set_ylim(0, 110)
    ax.set_xlim(-0.6, len(rows) - 0.4)
    columns = min(len(names) + 1, 8)
    ax.legend(fontsize=7, ncol=columns, loc="lower center", bbox_to_anchor=(0.5, 1.06))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_layouts() -> int:
    """One episode of each structured training family and each held-out family."""
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from navjax.evaluation.plots import draw_scene

    families = {
        "layouts.png": {n: suites.draw(n, 0, 1) for n in LAYOUT_SCENARIOS
                        if not n.endswith("-movers")},
        "heldout.png": {f"heldout/{n}": suites.load(HELDOUT_DIR / f"{n}.npz").first(1)
                        for n in HELDOUT if (HELDOUT_DIR / f"{n}.npz").exists()},
    }  # fmt: skip
    for filename, drawn in families.items():
        cols = 6 if len(drawn) > 10 else 5
        rows = -(-len(drawn) // cols)
        fig, axs = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.7 * rows), squeeze=False)
        for ax in axs.flat:
            ax.axis("off")
        for ax, (name, suite) in zip(axs.flat, drawn.items(), strict=False):
            one = jax.tree.map(lambda x: np.asarray(x)[0], suite.scenes)
            draw_scene(ax, one.obstacles)
            ax.plot(*one.start, "o", color="tab:green", ms=5)
            ax.plot(*one.goal, "*", color="tab:red", ms=9)
            ax.set(xlim=(-10, 10), ylim=(-10, 10), aspect="equal", title=name)
            ax.title.set_fontsize(8)
        fig.tight_layout()
        out = ROOT / "results" / "figures" / filename
        fig.savefig(out, dpi=90)
        plt.close(fig)
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
