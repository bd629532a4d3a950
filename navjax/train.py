"""``python -m navjax.train``: train a config in a run folder.

    python -m navjax.train                               # configs/generalist-quick.yaml
    python -m navjax.train --config configs/fast.yaml    # the fast recipe, one scene
    python -m navjax.train --config configs/td3.yaml seed=3 env.num_envs=64
    python -m navjax.train --resume runs/ours
    python -m navjax.train --init-from runs/fast env.dynamics=mjx   # fine-tune a learner

The command parses, loads the config and calls `navjax.training.train`; the compiled
program is `navjax.training.Trainer` (``make_train(cfg)``), importable from here too.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from navjax.xla import configure_cpu

if __name__ == "__main__":
    configure_cpu()

from navjax import config as config_lib  # noqa: E402
from navjax.agents import Transition  # noqa: E402
from navjax.training import Interrupted, RunError, Trainer, make_train  # noqa: E402
from navjax.training import train as train_run  # noqa: E402

__all__ = ["DEFAULT_CONFIG", "Trainer", "Transition", "main", "make_train", "run"]

# What the command trains without --config (ours): a generalist, the costly-ring
# correction to the plan follower on the broad mix, in a quarter of a million steps.
DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "generalist-quick.yaml"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m navjax.train",
        description="Train a navjax agent. Overrides are key=value, e.g. agent.batch_size=256.",
        epilog="Exit status: 0 done, 2 bad input (config, run folder in use, unusable "
        "checkpoint), 3 diverged (NaN or infinity), 4 cannot write the run folder, "
        "130 interrupted.",
    )
    ap.add_argument("--config", help="YAML config (default: configs/generalist-quick.yaml)")
    ap.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    ap.add_argument(
        "--init-from",
        metavar="RUN_DIR",
        help="a new run starting from that run's learner (its config, unless --config, "
        "with the overrides on top): e.g. fine-tune on env.dynamics=mjx",
    )
    ap.add_argument(
        "--seeds",
        type=int,
        default=1,
        metavar="N",
        help="train seeds seed, seed+1, ..., seed+N-1 together in one program",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("overrides", nargs="*", help="key=value overrides")
    return ap


def _config(args) -> config_lib.Config:
    """The config the arguments name; ConfigError, one line, where they do not fit."""
    if args.seeds < 1:
        raise config_lib.ConfigError(f"--seeds={args.seeds} must be >= 1")
    if args.resume:
        saved = Path(args.resume) / "config.yaml"
        if not saved.is_file():
            raise config_lib.ConfigError(f"--resume {args.resume!r}: no config.yaml in it")
        if args.config or args.overrides or args.seeds != 1 or args.init_from:
            raise config_lib.ConfigError(
                "--resume takes the run's own config, seeds and start: no overrides"
            )
        return config_lib.load(saved)
    if args.init_from:
        source = Path(args.init_from) / "config.yaml"
        if not args.config and not source.is_file():
            raise config_lib.ConfigError(
                f"--init-from {args.init_from!r}: no config.yaml in it (a run folder?)"
            )
        return config_lib.load(args.config or source, args.overrides)
    if args.config is None and not DEFAULT_CONFIG.is_file():
        raise config_lib.ConfigError(
            f"the default config {str(DEFAULT_CONFIG)!r} is missing (navjax installed "
            "without its configs/ folder?): pass --config"
        )
    return config_lib.load(args.config or DEFAULT_CONFIG, args.overrides)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_intermixed_args(argv)
    try:
        cfg = _config(args)
    except config_lib.ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    seeds = None if args.resume else list(range(cfg.seed, cfg.seed + args.seeds))
    return run(
        cfg,
        Path(args.resume) if args.resume else None,
        progress=not args.no_progress,
        seeds=seeds,
        init_from=None if args.resume else args.init_from,
    )


def run(
    cfg: config_lib.Config,
    resume_dir: Path | None = None,
    progress: bool = True,
    seeds: list[int] | None = None,
    init_from: str | None = None,
) -> int:
    """Train ``cfg`` (or continue ``resume_dir``) with `navjax.training.train`; returns
    the command's exit status, with a failure reported in one line on stderr."""
    try:
        train_run(
            cfg,
            seeds=seeds,
            run_dir=resume_dir,
            resume=resume_dir is not None,
            progress=progress,
            init_from=init_from,
        )
    except RunError as err:
        print(
            f"\nerror: {err}" if isinstance(err, Interrupted) else f"error: {err}",
            file=sys.stderr,
            flush=True,
        )
        return err.exit_code
    return 0


if __name__ == "__main__":
    from navjax import shutdown

    shutdown.exit(main())
