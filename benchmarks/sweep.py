"""Evaluate trained runs over obstacle density and speed; write tables and figures.

Every run (a run directory or a policy directory) is evaluated on the five density
scenes and the five dynamic scenes of the paper, and on a finer grid: N_obs from 30
to 300 (static, half of each kind) and obstacle speed from 0 to 0.4 m/s (the dynamic
layout). Scenes of one family share their obstacle slot counts, so one compiled
program serves a family for every policy of one architecture.

    python benchmarks/sweep.py --runs runs/ours runs/sac --episodes 1000

Writes under --out (default results/): sweep.csv, tables.md (Tables 1-4 with the
paper's rows) and figures/ (training curves, trajectories, L_dis / N_step bars,
success against density and speed).
"""

from __future__ import annotations

import argparse
import csv
import time
import warnings
from pathlib import Path

from navjax.xla import configure_cpu

configure_cpu()

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import navjax  # noqa: E402
from navjax import cluster  # noqa: E402
from navjax.env import COLLISION, SUCCESS, TIMEOUT  # noqa: E402
from navjax.env.scenarios import (  # noqa: E402
    DENSITY_OBSTACLES,
    DENSITY_SCENES,
    DYNAMIC_OBSTACLES,
    DYNAMIC_SCENES,
    DYNAMIC_SPEEDS,
)
from navjax.evaluate import eval_key, metrics, run_episodes  # noqa: E402
from navjax.evaluation import plots, tables  # noqa: E402

DENSITY_GRID = tuple(range(30, 301, 30))
SPEED_GRID = tuple(round(0.05 * k, 2) for k in range(9))
# Slot counts per family: the largest scene of the family fits.
DENSITY_SLOTS = dict(max_cylinders=150, max_boxes=150)


def scenes(fine: bool):
    """(name, family, n_obs, speed, make_env kwargs) for every scene of the sweep."""
    out = []
    for name, n in zip(DENSITY_SCENES, DENSITY_OBSTACLES, strict=True):
        out.append((name, "density", n, 0.0, dict(scenario=name, **DENSITY_SLOTS)))
    for name, v in zip(DYNAMIC_SCENES, DYNAMIC_SPEEDS, strict=True):
        out.append((name, "dynamic", DYNAMIC_OBSTACLES, v, dict(scenario=name)))
    if fine:
        for n in DENSITY_GRID:
            out.append(
                (
                    f"grid-n{n}",
                    "density-grid",
                    n,
                    0.0,
                    dict(
                        scenario="train",
                        num_cylinders=n // 2,
                        num_boxes=n - n // 2,
                        **DENSITY_SLOTS,
                    ),
                )
            )
        for v in SPEED_GRID:
            out.append(
                (
                    f"grid-v{v:.2f}",
                    "speed-grid",
                    DYNAMIC_OBSTACLES,
                    v,
                    dict(scenario="dynamic-1", obstacle_speed=v),
                )
            )
    return out


def model_name(run: Path, policy) -> str:
    return policy.name or run.name.split("-seed")[0]


def read_csv(path: Path) -> list[dict]:
    """The rows of a sweep.csv, numbers as floats (NaN where empty)."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k, v in r.items():
            if k in ("episodes", "successes", "collisions", "timeouts", "n_obs"):
                r[k] = int(float(v))
            elif k not in ("run", "model", "scene", "family"):
                r[k] = float(v) if v != "" else float("nan")
    return rows


def evaluate_run(run, settings: dict, trajectories: bool, advance=None) -> tuple[list, dict]:
    """Evaluate one run on every scene of the sweep; returns its CSV rows and, with
    ``trajectories``, the flights drawn in the figures. ``settings``: episodes,
    grid_episodes, seed, dynamics, fine. ``advance(text)`` is called before each scene."""
    rows = []
    traj_scenes = {"density-3", "density-5", "dynamic-3", "dynamic-5"}
    flown: dict = {}
    policy = navjax.load_policy(run)
    model = model_name(Path(run), policy)
    if settings["dynamics"] != "kinematic":
        model = f"{model} ({settings['dynamics']})"
    for name, family, n_obs, speed, kw in scenes(settings["fine"]):
        if advance:
            advance(f"{model} {name}")
        kw = dict(kw)
        scenario = kw.pop("scenario")
        # The policy flies under its run's fields (a plan's, a correction's weight).
        fields = {**kw, **policy.env_overrides()}
        env, params = navjax.make_env(scenario, dynamics=settings["dynamics"], **fields)
        paper = family in ("density", "dynamic")
        episodes = settings["episodes"] if paper else settings["grid_episodes"]
        key = eval_key(settings["seed"])
        res = run_episodes(policy, env, params, key, episodes)
        m = metrics(res["outcome"], res["length"], res["path_length"])
        row = dict(
            run=str(run),
            model=model,
            scene=name,
            family=family,
            n_obs=n_obs,
            speed=speed,
            episodes=m["episodes"],
            successes=int(np.sum(res["outcome"] == SUCCESS)),
            collisions=int(np.sum(res["outcome"] == COLLISION)),
            timeouts=int(np.sum(res["outcome"] == TIMEOUT)),
        )
        for k in ("Rs", "Rc", "Rl", "L_dis", "N_step"):
            row[k] = m[k]["value"]
            row[f"{k}_lo"], row[f"{k}_hi"] = m[k]["ci95"]
        rows.append(row)
        if trajectories and name in traj_scenes:
            tr = run_episodes(policy, env, params, key, 100, trajectories=True, same_scene=True)
            flown[(model, name)] = (tr, params)
    return rows, flown


def evaluate_all(runs, policies, args, grid_episodes):
    """Evaluate every run on every scene (on Ray with ``args.ray``, a task per run);
    returns the CSV rows and the trajectories of each model's first run."""
    settings = dict(
        episodes=args.episodes,
        grid_episodes=grid_episodes,
        seed=args.seed,
        dynamics=args.dynamics,
        fine=not args.no_grid,
    )
    firsts = {}
    for run in runs:
        firsts.setdefault(model_name(run, policies[run]), run)
    first = set(firsts.values())
    if args.ray:
        tasks = [
            cluster.Task(
                evaluate_run,
                (str(run.resolve()), settings, run in first),
                name=f"sweep {run}",
                num_cpus=args.task_cpus,
            )
            for run in runs
        ]
        landed = lambda i, _: print(f"swept {runs[i]}", flush=True)  # noqa: E731
        shards = cluster.run(tasks, ray=args.ray, on_result=landed)
        for run, (rows, _) in zip(runs, shards, strict=True):
            for row in rows:
                row["run"] = str(run)  # as given, not the task's absolute path
    else:
        bar = tqdm(total=len(runs) * len(scenes(settings["fine"])), unit="scene")

        def advance(text):
            bar.set_description(text)
            bar.update()

        shards = [evaluate_run(run, settings, run in first, advance) for run in runs]
        bar.close()
    rows = [row for shard, _ in shards for row in shard]
    trajectories = {k: v for _, flown in shards for k, v in flown.items()}
    return rows, trajectories


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--runs", nargs="+", required=True, help="run or policy directories")
    ap.add_argument("--episodes", type=int, default=1000, help="episodes per paper scene")
    ap.add_argument(
        "--grid-episodes",
        type=int,
        default=None,
        help="episodes per scene of the finer grid (default: --episodes)",
    )
    ap.add_argument("--no-grid", action="store_true", help="only the paper's ten scenes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--dynamics",
        choices=("kinematic", "mjx"),
        default="kinematic",
        help="the UAV's dynamics (mjx: the rigid-body quadrotor; its models are marked so)",
    )
    ap.add_argument("--out", default="results")
    cluster.add_options(ap, "each run's evaluation", task_cpus=1.0)
    ap.add_argument(
        "--from-csv",
        action="store_true",
        help="rebuild tables and figures (not trajectories) from --out/sweep.csv; no evaluation",
    )
    ap.add_argument(
        "--merge",
        action="store_true",
        help="keep the rows of other runs already in --out/sweep.csv (tables and figures "
        "then cover them too)",
    )
    args = ap.parse_args(argv)
    out = Path(args.out)
    fig_dir = out / "figures"
    grid_episodes = args.grid_episodes or args.episodes

    runs = [Path(r) for r in args.runs]
    pairs = 0
    if not args.from_csv:
        policies = {r: navjax.load_policy(r) for r in runs}
        pairs = len(runs) * len(scenes(not args.no_grid))
    rows = []
    trajectories: dict = {}
    t0 = time.perf_counter()
    csv_path = out / "sweep.csv"
    if (args.from_csv or args.merge) and not csv_path.is_file():
        raise SystemExit(f"error: --{'from-csv' if args.from_csv else 'merge'}: no {csv_path}")
    if args.from_csv:
        rows = [r for r in read_csv(csv_path) if r["run"] in set(map(str, runs))]
    else:
        try:
            rows, trajectories = evaluate_all(runs, policies, args, grid_episodes)
        except (cluster.TaskError, cluster.ClusterError) as err:
            raise SystemExit(f"error: {err}") from None
        finally:
            cluster.shutdown()
    elapsed = time.perf_counter() - t0
    if args.merge:
        ours = set(map(str, runs))
        kept = [r for r in read_csv(csv_path) if r["run"] not in ours]
        kept_runs = list(dict.fromkeys(r["run"] for r in kept))
        rows = kept + rows
        runs = [Path(r) for r in kept_runs] + runs

    if not args.from_csv:
        out.mkdir(parents=True, exist_ok=True)
        # Write the whole table to a temporary file first: an interrupted write keeps the old.
        tmp = csv_path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        tmp.replace(csv_path)
    metrics_by_model: dict[str, list] = {}
    names = {r["run"]: r["model"] for r in rows}  # each run's model, as in the table
    for run in runs:
        if (run / "metrics.jsonl").is_file():
            metrics_by_model.setdefault(names[str(run)], []).append(plots.read_metrics(run))
    speed = tables.learning_speed(metrics_by_model) if metrics_by_model else ""
    (out / "tables.md").write_text(
        tables.at_a_glance(rows)
        + "\n"
        + tables.markdown(rows)
        + "\n"
        + tables.comparisons(rows)
        + ("\n" + speed if speed else "")
    )

    # Figures.
    by_model: dict[str, list[Path]] = {}
    for run in runs:
        if (run / "metrics.jsonl").is_file():
            by_model.setdefault(names[str(run)], []).append(run)
    if by_model:
        plots.training_curves(by_model, fig_dir / "training_curves.png")
    for (model, name), (tr, params) in trajectories.items():
        fig = plots.trajectories(
            tr["obstacles"],
            tr["path"],
            tr["outcome"],
            tr["length"],
            fig_dir / f"trajectories_{model}_{name}.png",
            start=params.start,
            goals=tr["goal"],
            title=f"{model} on {name}: 100 flights, one scene",
        )
        plt.close(fig)
    pooled = tables.pool(rows)
    for family in ("density", "dynamic"):
        bar_rows = []
        for model, scene in pooled:
            if not scene.startswith(family):
                continue
            sel = [r for r in rows if r["model"] == model and r["scene"] == scene]
            rec = {"run": model, "scene": scene}
            with warnings.catch_warnings():  # a model with no success has NaN distances
                warnings.simplefilter("ignore", RuntimeWarning)
                for k in ("L_dis", "N_step"):
                    rec[k] = float(np.nanmean([r[k] for r in sel]))
                    rec[f"{k}_lo"] = float(np.nanmin([r[f"{k}_lo"] for r in sel]))
                    rec[f"{k}_hi"] = float(np.nanmax([r[f"{k}_hi"] for r in sel]))
            bar_rows.append(rec)
        if bar_rows:
            plots.bars(bar_rows, fig_dir / f"bars_{family}.png")
    for family, key, xlabel in (
        ("density-grid", "n_obs", "number of obstacles (N_obs)"),
        ("speed-grid", "speed", "obstacle speed (m/s)"),
    ):
        series: dict[str, list] = {}
        for (model, scene), c in pooled.items():
            r = next(r for r in rows if r["scene"] == scene)
            if r["family"] != family:
                continue
            lo, hi = tables.wilson(c["successes"], c["episodes"])
            series.setdefault(model, []).append(
                (r[key], 100 * c["successes"] / c["episodes"], 100 * lo, 100 * hi)
            )
        if series:
            plots.success_curve(series, fig_dir / f"success_vs_{key}.png", xlabel)
    what = f"read {len(rows)}" if args.from_csv else f"evaluated {pairs}"
    print(
        f"{what} (run, scene) pairs in {elapsed:.0f} s; wrote "
        f"{'' if args.from_csv else f'{out}/sweep.csv, '}{out}/tables.md, {fig_dir}/"
    )


if __name__ == "__main__":
    main()
