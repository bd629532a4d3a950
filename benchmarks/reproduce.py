"""Reproduce the paper: train the six models (and navjax's own) with several seeds,
then run the density x speed sweep and write everything under results/.

    python benchmarks/reproduce.py                     # 7 models x 3 seeds, then the sweep
    python benchmarks/reproduce.py --budget-minutes 60 # stop before a model that would not fit
    python benchmarks/reproduce.py --models ours sac --seeds 5

The seeds of one model train together in one program (``jax.vmap`` of the training
chunk). A model whose policies are all in ``results/policies/<model>-seed<k>/`` is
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
import time
from pathlib import Path

from navjax.xla import configure_cpu

configure_cpu()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from tqdm import tqdm  # noqa: E402

from navjax import checkpoint  # noqa: E402
from navjax import config as config_lib  # noqa: E402
from navjax.evaluate import eval_key, evaluate  # noqa: E402
from navjax.policy import Policy, save_policy  # noqa: E402
from navjax.train import make_train, summarise_chunk  # noqa: E402
from navjax.xla import machine  # noqa: E402

MODELS = ("ours", "sac", "td3", "ddpg", "model1", "model2", "navjax")
CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def policy_dir(out: Path, model: str, seed: int) -> Path:
    return out / "policies" / f"{model}-seed{seed}"


def done(out: Path, model: str, seed: int) -> bool:
    return (policy_dir(out, model, seed) / "summary.json").is_file()


def _write_json(path: Path, obj) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj))
    tmp.replace(path)


def train_seeds(
    model: str,
    seeds: list[int],
    out: Path,
    overrides: list[str],
    work: Path | None = None,
    checkpoint_every: int = 25,
    stop_after: int | None = None,
) -> float | None:
    """Train ``seeds`` of ``model`` in one vmapped program; returns its wall-clock (s).

    With ``work``, the vmapped training state is checkpointed to ``work/<model>`` every
    ``checkpoint_every`` chunks and a later call with the same seeds and config
    continues from there (bit for bit); the checkpoints are deleted once the policies
    are written. ``stop_after`` stops after that many chunks of this call (after a
    checkpoint) and returns None, as an interruption would."""
    cfg = config_lib.load(CONFIGS / f"{model}.yaml", overrides)
    trainer = make_train(cfg)
    init = jax.jit(jax.vmap(lambda s: trainer.init(jax.random.key(s))))
    chunk = jax.jit(jax.vmap(trainer.chunk), donate_argnums=0)
    seeds_array = jnp.asarray(seeds)
    records: list[list[dict]] = [[] for _ in seeds]
    done_chunks, prior_s, rs = 0, 0.0, None
    wdir = None if work is None else Path(work) / model
    identity = {"seeds": list(seeds), "config": config_lib.to_dict(cfg)}
    if wdir is not None and (wdir / "progress.json").is_file():
        progress = json.loads((wdir / "progress.json").read_text())
        step = checkpoint.latest_step(wdir)
        if progress["identity"] == identity and step is not None:
            done_chunks, rs = checkpoint.restore(wdir, jax.eval_shape(init, seeds_array))
            records = [r[:done_chunks] for r in progress["records"]]
            prior_s = records[0][-1]["time_s"] if done_chunks else 0.0
            print(f"{model}: continuing after chunk {done_chunks} of {trainer.num_chunks}")
        else:
            print(
                f"{model}: checkpoint in {wdir} is for other seeds or another config; "
                "starting again",
                flush=True,
            )
    if rs is None:
        if wdir is not None and wdir.exists():
            shutil.rmtree(wdir)
        rs = init(seeds_array)
    mgr = None if wdir is None else checkpoint.manager(wdir, max_to_keep=1)
    recents = [
        [
            (r["episodes_in_chunk"], round((r["success_rate"] or 0.0) * r["episodes_in_chunk"]))
            for r in seed_records
        ]
        for seed_records in records
    ]
    t0 = time.perf_counter() - prior_s
    per_chunk = cfg.env.num_envs * cfg.train.iters_per_chunk
    bar = tqdm(
        range(done_chunks, trainer.num_chunks),
        desc=f"{model} x{len(seeds)} seeds",
        unit="chunk",
        initial=done_chunks,
        total=trainer.num_chunks,
    )
    for k in bar:
        t_chunk = time.perf_counter()
        rs, raw = chunk(rs)
        raw = jax.device_get(raw)
        dt = time.perf_counter() - t_chunk
        for i in range(len(seeds)):
            m = summarise_chunk(
                {n: v[i] for n, v in raw.items()}, k + 1, time.perf_counter() - t0, recents[i]
            )
            m["env_steps_per_s"] = per_chunk / dt
            records[i].append(m)
        rates = [r[-1]["recent_success_rate"] or 0.0 for r in records]
        bar.set_postfix(success=" ".join(f"{100 * r:.0f}%" for r in rates))
        stopping = stop_after is not None and k + 1 - done_chunks >= stop_after
        if (
            mgr is not None
            and k + 1 < trainer.num_chunks
            and (stopping or (k + 1) % checkpoint_every == 0)
        ):
            checkpoint.save(mgr, k + 1, rs)
            _write_json(wdir / "progress.json", {"identity": identity, "records": records})
        if stopping and k + 1 < trainer.num_chunks:
            bar.close()
            return None
    train_s = time.perf_counter() - t0
    for i, seed in enumerate(seeds):
        seed_cfg = config_lib.from_dict({**config_lib.to_dict(cfg), "seed": seed})
        actor = jax.tree.map(lambda x, i=i: x[i], trainer.agent.actor_params(rs.agent))
        pdir = policy_dir(out, model, seed)
        if pdir.exists():
            shutil.rmtree(pdir)
        save_policy(pdir, seed_cfg, actor)
        (pdir / "metrics.jsonl").write_text("".join(json.dumps(m) + "\n" for m in records[i]))
        policy = Policy(actor, trainer.agent, cfg.env.state_space, model)
        result = None
        if cfg.train.eval_episodes:
            result = evaluate(
                policy,
                "train",
                eval_key(cfg.train.eval_seed),
                cfg.train.eval_episodes,
                state_space=cfg.env.state_space,
            )
        summary = {
            "model": model,
            "seed": seed,
            "seeds_in_program": len(seeds),
            "program_train_seconds": train_s,
            "train_seconds_per_seed": train_s / len(seeds),
            "env_steps": records[i][-1]["env_steps"],
            "episodes": records[i][-1]["episodes"],
            "eval_train_scene": result,
        }
        (pdir / "summary.json").write_text(json.dumps(summary, indent=2))
        score = "" if result is None else f"Rs {result['Rs']['value']:.1f}% on train "
        print(f"{model} seed {seed}: {score}({summary['episodes']} training episodes)", flush=True)
    if wdir is not None and wdir.exists():
        shutil.rmtree(wdir)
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
        seconds = train_seeds(
            model, todo, out, args.overrides, Path(args.work_dir), args.checkpoint_every
        )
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
