"""Reproduce the paper: train the six models (and navjax's own) with several seeds,
then run the density x speed sweep and write everything under results/.

    python benchmarks/reproduce.py                     # 7 models x 3 seeds, then the sweep
    python benchmarks/reproduce.py --budget-minutes 60 # stop before a model that would not fit
    python benchmarks/reproduce.py --models ours sac --seeds 5

The seeds of one model train together in one run of `navjax.training.train` (the seeds vmapped
in one program). A model whose policies are all in ``results/policies/<model>-seed<k>/`` is
skipped, so an interrupted or budget-limited reproduction continues where it stopped;
the model in progress is checkpointed every 25 chunks under ``runs/reproduce/`` and
continues from its last checkpoint.
Each policy directory holds the actor (orbax), its resolved config, the per-chunk
metrics and a summary with the wall-clock of its training; ``results/reproduce.json``
records the whole run.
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

from navjax import config as config_lib  # noqa: E402
from navjax import training  # noqa: E402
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
) -> float:
    """Train ``seeds`` of ``model`` in one vmapped program; returns its wall-clock (s).

    The run folder is ``work/<model>`` (a temporary folder without ``work``): it is
    checkpointed every ``checkpoint_every`` chunks, a later call with the same seeds
    and config continues it bit for bit, and it is deleted once the policies are
    written. ``sinks`` are added to the runner's. Raises `navjax.training.RunError`.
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
            training.ProgressBar(desc=f"{model} x{len(seeds)} seeds"),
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument(
        "--budget-minutes",
        type=float,
        default=float("inf"),
        help="do not start a model that would end past this budget",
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
    ap.add_argument("overrides", nargs="*", help="key=value applied to every model's config")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.checkpoint_every < 1:
        ap.error("--seeds and --checkpoint-every must be >= 1")
    out = Path(args.out)
    start = time.perf_counter()
    log_path = out / "reproduce.json"
    log = json.loads(log_path.read_text()) if log_path.is_file() else {"models": {}}
    log["machine"] = machine()
    budget_s = 60 * args.budget_minutes
    estimate = None
    for model in args.models:
        todo = [s for s in range(args.seeds) if not done(out, model, s)]
        if not todo:
            print(f"{model}: all {args.seeds} seeds done, skipped", flush=True)
            continue
        elapsed = time.perf_counter() - start
        if estimate is not None and elapsed + estimate > budget_s:
            print(
                f"budget: {model} would end after {(elapsed + estimate) / 60:.0f} min, past "
                f"{args.budget_minutes:.0f}; run again to continue",
                flush=True,
            )
            break
        try:
            seconds = train_seeds(
                model, todo, out, args.overrides, Path(args.work_dir), args.checkpoint_every
            )
        except training.RunError as err:
            print(f"error: {model}: {err}", file=sys.stderr, flush=True)
            return err.exit_code
        except config_lib.ConfigError as err:
            print(f"error: {model}: {err}", file=sys.stderr, flush=True)
            return 2
        estimate = seconds
        log["models"][model] = {"seeds": todo, "train_seconds": seconds}
        out.mkdir(parents=True, exist_ok=True)
        (out / "configs").mkdir(exist_ok=True)
        shutil.copy(
            policy_dir(out, model, todo[0]) / "config.yaml", out / "configs" / f"{model}.yaml"
        )
        log_path.write_text(json.dumps(log, indent=2))
    complete = all(done(out, m, s) for m in args.models for s in range(args.seeds))
    if complete and not args.no_sweep:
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
            ]
        )
        log["sweep_seconds"] = time.perf_counter() - t0
    log["this_call_seconds"] = time.perf_counter() - start
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log_path.write_text(json.dumps(log, indent=2))
    total = sum(v["train_seconds"] for v in log["models"].values()) + log.get("sweep_seconds", 0)
    print(
        f"this call: {log['this_call_seconds'] / 60:.1f} min; training and sweep so far: "
        f"{total / 60:.1f} min; complete: {complete}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
