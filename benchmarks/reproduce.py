"""Reproduce the paper: train the six models (and navjax's own) with several seeds,
then run the density x speed sweep and write everything under results/.

    python benchmarks/reproduce.py                     # 7 models x 3 seeds, then the sweep
    python benchmarks/reproduce.py --budget-minutes 60 # stop before a model that would not fit
    python benchmarks/reproduce.py --models ours sac --seeds 5
    python benchmarks/reproduce.py --ray               # every model at once on a local Ray
    python benchmarks/reproduce.py --ray auto          # ... on the cluster `ray start` set up

The seeds of one model train together in one run of `navjax.training.train` (the seeds vmapped
in one program). A model whose policies are all in ``results/policies/<model>-seed<k>/`` is
skipped, so an interrupted or budget-limited reproduction continues where it stopped;
the model in progress is checkpointed every 25 chunks under ``runs/reproduce/`` and
continues from its last checkpoint.
Each policy directory holds the actor (orbax), its resolved config, the per-chunk
metrics and a summary with the wall-clock of its training; ``results/reproduce.json``
records the whole run.

With ``--ray``, each model's training (its seeds, one program) and each run's sweep
are Ray tasks (`navjax.cluster`): a killed worker's task is retried and continues from
its model's last checkpoint; the policies, tables and figures are those of a local run.
The results folder is locked for the call: a second reproduction there is refused.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

from navjax.xla import configure_cpu

configure_cpu()

from navjax import cluster, training  # noqa: E402
from navjax import config as config_lib  # noqa: E402
from navjax.xla import machine  # noqa: E402

MODELS = ("ours", "sac", "td3", "ddpg", "model1", "model2", "navjax")
CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def policy_dir(out: Path, model: str, seed: int) -> Path:
    return out / "policies" / f"{model}-seed{seed}"


def done(out: Path, model: str, seed: int) -> bool:
    return (policy_dir(out, model, seed) / "summary.json").is_file()


def _same_run(run_dir: Path, cfg, seeds: list[int]) -> bool:
    """Whether ``run_dir`` is a run folder of ``cfg``'s program and these seeds."""
    try:
        there = config_lib.load(run_dir / "config.yaml")
        return training.read_seeds(run_dir, there) == list(seeds) and (
            config_lib.program_identity(there) == config_lib.program_identity(cfg)
        )
    except (config_lib.ConfigError, training.RunError, OSError):
        return False


def train_seeds(
    model: str,
    seeds: list[int],
    out: Path,
    overrides: list[str],
    work: Path | None = None,
    checkpoint_every: int = 25,
    sinks: list | None = None,
    progress: bool = True,
) -> float:
    """Train ``seeds`` of ``model`` in one vmapped program; returns its wall-clock (s).

    The run folder is ``work/<model>`` (a temporary folder without ``work``): it is
    checkpointed every ``checkpoint_every`` chunks, a later call with the same seeds
    and config continues it bit for bit, and it is deleted once the policies are
    written. ``sinks`` are added to the runner's; ``progress`` shows a bar. Raises
    `navjax.training.RunError`.
    """
    cfg = config_lib.load(
        CONFIGS / f"{model}.yaml", [*overrides, f"train.checkpoint_every={checkpoint_every}"]
    )
    if work is None:
        work = Path(tempfile.mkdtemp(prefix="navjax-reproduce-"))
    run_dir = Path(work) / model
    resume = False
    if run_dir.exists():
        resume = _same_run(run_dir, cfg, seeds)
        if resume:
            print(f"{model}: continuing the run in {run_dir}", flush=True)
        else:
            print(f"{model}: {run_dir} holds other seeds or another config; starting again")
            shutil.rmtree(run_dir)
    result = training.train(
        cfg,
        seeds=seeds,
        run_dir=run_dir,
        resume=resume,
        sinks=[
            training.JsonlSink(),
            training.TensorBoardSink(),
            *([training.ProgressBar(desc=f"{model} x{len(seeds)} seeds")] if progress else []),
            *(sinks or []),
        ],
    )
    train_s = result.records[0][-1]["time_s"]
    for i, seed in enumerate(seeds):
        src, pdir = training.seed_dir(run_dir, seeds, i), policy_dir(out, model, seed)
        if pdir.exists():
            shutil.rmtree(pdir)
        pdir.parent.mkdir(parents=True, exist_ok=True)
        shutil.copytree(src / "policy", pdir)
        shutil.copy(src / "metrics.jsonl", pdir / "metrics.jsonl")
        summary = {"model": model, **result.summaries[i]}
        (pdir / "summary.json").write_text(json.dumps(summary, indent=2))
    shutil.rmtree(run_dir)
    return train_s


def parse(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument(
        "--budget-minutes",
        type=float,
        default=float("inf"),
        help="do not start a model that would end past this budget (a local run only)",
    )
    ap.add_argument("--episodes", type=int, default=1000, help="sweep episodes per paper scene")
    ap.add_argument("--grid-episodes", type=int, default=300, help="per finer-grid scene")
    ap.add_argument("--out", default="results")
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--no-grid", action="store_true", help="sweep only the paper's ten scenes")
    ap.add_argument(
        "--work-dir",
        default="runs/reproduce",
        help="training checkpoints of the model in progress (deleted when it is done)",
    )
    ap.add_argument("--checkpoint-every", type=int, default=25, help="chunks between checkpoints")
    cluster_options(ap)
    ap.add_argument("overrides", nargs="*", help="key=value applied to every model's config")
    args = ap.parse_args(argv)
    if args.ray and "=" in args.ray:  # `--ray key=value`: an override, not an address
        args.overrides.insert(0, args.ray)
        args.ray = cluster.LOCAL
    if args.seeds < 1 or args.checkpoint_every < 1:
        ap.error("--seeds and --checkpoint-every must be >= 1")
    if args.ray and args.budget_minutes != float("inf"):
        ap.error("--budget-minutes is for a local run: with --ray every model starts at once")
    return args


def cluster_options(ap: argparse.ArgumentParser) -> None:
    """--ray [ADDRESS], --task-cpus (a model's training) and --sweep-task-cpus."""
    cluster.add_options(ap, "each model's training, then each policy's sweep,")
    ap.add_argument(
        "--sweep-task-cpus",
        type=float,
        default=1.0,
        help="CPUs each policy's sweep asks of Ray (default %(default)s: on 2 cores two "
        "sweeps at once beat one at a time; docs/cluster.md)",
    )


def check_configs(models, overrides) -> str | None:
    """Why a model's config does not load, in one line, or None: asked before anything
    trains, so that a bad override costs no model's time."""
    for model in models:
        try:
            config_lib.load(CONFIGS / f"{model}.yaml", overrides)
        except config_lib.ConfigError as err:
            return f"{model}: {err}"
    return None


def main(argv=None) -> int:
    args = parse(argv)
    out = Path(args.out)
    problem = check_configs(args.models, args.overrides)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    try:
        out.mkdir(parents=True, exist_ok=True)
        with training.RunLock(out):
            code = reproduce(args, out, start)
    except (training.RunError, cluster.TaskError, cluster.ClusterError) as err:
        print(f"error: {err}", file=sys.stderr, flush=True)
        return exit_code(err)
    except OSError as err:
        print(f"error: cannot write {str(out)!r}: {err.strerror or err}", file=sys.stderr)
        return 1
    finally:
        cluster.shutdown()
    return code


def exit_code(err: Exception) -> int:
    """A run's error code (2 for bad input), a task's by its cause's."""
    cause = err.cause if isinstance(err, cluster.TaskError) else err
    if isinstance(cause, training.RunError):
        return cause.exit_code
    return 2 if isinstance(cause, config_lib.ConfigError | cluster.ClusterError) else 1


def reproduce(args, out: Path, start: float) -> int:
    """Train what is not done, then sweep; ``out`` is locked."""
    log_path = out / "reproduce.json"
    log = json.loads(log_path.read_text()) if log_path.is_file() else {"models": {}}
    log["machine"] = machine()
    todo = {}
    for model in args.models:
        todo[model] = [s for s in range(args.seeds) if not done(out, model, s)]
        if not todo[model]:
            print(f"{model}: all {args.seeds} seeds done, skipped", flush=True)
            del todo[model]

    def finished(model: str, seconds: float) -> None:
        log["models"][model] = {"seeds": todo[model], "train_seconds": seconds}
        (out / "configs").mkdir(exist_ok=True)
        first = policy_dir(out, model, todo[model][0])
        shutil.copy(first / "config.yaml", out / "configs" / f"{model}.yaml")
        log_path.write_text(json.dumps(log, indent=2))

    if args.ray:
        train_on_ray(args, out, todo, finished)
    else:
        train_here(args, out, todo, finished, start)
    complete = all(done(out, m, s) for m in args.models for s in range(args.seeds))
    if complete and not args.no_sweep:
        log["sweep_seconds"] = run_sweep(args, out)
    log["this_call_seconds"] = time.perf_counter() - start
    log_path.write_text(json.dumps(log, indent=2))
    total = sum(v["train_seconds"] for v in log["models"].values()) + log.get("sweep_seconds", 0)
    print(
        f"this call: {log['this_call_seconds'] / 60:.1f} min; training and sweep so far: "
        f"{total / 60:.1f} min; complete: {complete}",
        flush=True,
    )
    return 0


def train_here(args, out: Path, todo: dict, finished, start: float) -> None:
    """The models one after the other in this process, within the budget."""
    budget_s = 60 * args.budget_minutes
    estimate = None
    for model, seeds in todo.items():
        elapsed = time.perf_counter() - start
        if estimate is not None and elapsed + estimate > budget_s:
            print(
                f"budget: {model} would end after {(elapsed + estimate) / 60:.0f} min, past "
                f"{args.budget_minutes:.0f}; run again to continue",
                flush=True,
            )
            return
        work = Path(args.work_dir)
        try:
            estimate = train_seeds(model, seeds, out, args.overrides, work, args.checkpoint_every)
        except training.RunError as err:
            err.args = (f"{model}: {err}",)
            raise
        finished(model, estimate)


def train_on_ray(args, out: Path, todo: dict, finished) -> None:
    """Every model's training at once, a Ray task each."""
    work = Path(args.work_dir).resolve()
    models = list(todo)
    tasks = [
        cluster.Task(
            train_seeds,
            (model, todo[model], out.resolve(), args.overrides, work, args.checkpoint_every),
            dict(progress=False),
            name=model,
            num_cpus=args.task_cpus,
        )
        for model in models
    ]

    def landed(i: int, seconds: float) -> None:
        print(f"{models[i]}: {len(todo[models[i]])} seeds trained in {seconds:.0f} s", flush=True)
        finished(models[i], seconds)

    cluster.run(tasks, ray=args.ray, on_result=landed)


def run_sweep(args, out: Path) -> float:
    """The sweep over every policy of the call; returns its seconds."""
    import sweep

    runs = [str(policy_dir(out, m, s)) for m in args.models for s in range(args.seeds)]
    t0 = time.perf_counter()
    sweep.main(
        [
            "--runs",
            *runs,
            "--episodes",
            str(args.episodes),
            "--grid-episodes",
            str(args.grid_episodes),
            "--out",
            str(out),
            *(["--no-grid"] if args.no_grid else []),
            *(["--ray", args.ray, "--task-cpus", str(args.sweep_task_cpus)] if args.ray else []),
        ]
    )
    return time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
