"""Evaluations of a run's policies: held-out every few chunks, a confirmation on fresh
episodes when the held-out target is reached, the final evaluation, and the export of
each seed's policy with its summary. One evaluation program serves them all."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax

from navjax import config as config_lib
from navjax import storage
from navjax.evaluation.rollouts import BATCH, eval_key, evaluate, precompile
from navjax.policy import PolicyError, make_policy, save_policy
from navjax.spec import Spec, without_training_only
from navjax.training import processes
from navjax.training.compiled import num_chunks
from navjax.training.errors import Diverged, WriteFailed
from navjax.training.records import stop_reason
from navjax.training.run_dir import seed_dir, write_json
from navjax.training.trainer import Trainer
from navjax.xla import machine

# A run's summary takes a f32 matmul measurement of this machine (this process's or
# another's) where it is at most this many seconds old (navjax.xla.matmul_gflops).
MACHINE_MAX_AGE_S = 60.0


def compile_ahead(spec: Spec, trainer: Trainer, actor) -> list:
    """Compile the evaluation program the run will need (held-out, confirmation and
    final evaluations share one: `eval_width`) in a compile thread while it trains, so
    that no evaluation waits for its compilation then. ``actor``: one seed's actor
    parameters (any values; their shapes matter). Returns the futures of the work."""
    cfg = spec.cfg
    t = cfg.train
    if not (t.eval_episodes or t.heldout_every):
        return []
    policy = make_policy(jax.device_put(actor), trainer.agent, cfg.env.state_space, cfg.name)
    try:  # reserved here, so that no evaluation compiles it a second time
        scenario, overrides = _target(spec)
        program = precompile(policy, scenario, eval_width(cfg), **overrides)
    except Exception:  # the evaluation itself compiles then, and reports failures
        return []
    return [program.future]


def _target(spec: Spec) -> tuple:
    """What the run's evaluations fly: ``(scenario, overrides)``, or the training mix's
    params themselves for ``train.eval_scenario: mix``."""
    if spec.cfg.train.eval_scenario == config_lib.MIX:
        return without_training_only(spec.params.replace(episode=0.0)), {}
    return spec.cfg.train.eval_scenario, spec.eval_overrides


def _evaluate(spec: Spec, policy, seed: int, episodes: int) -> dict:
    scenario, overrides = _target(spec)
    width = eval_width(spec.cfg)
    return evaluate(policy, scenario, eval_key(seed), episodes, width=width, **overrides)


def eval_width(cfg: config_lib.Config) -> int:
    """Episodes flown per call of a run's evaluation program: the held-out evaluation's
    count where it is on, so that the held-out evaluation, the confirmation and the
    final evaluation share one compiled program (the episodes stay those of
    `navjax.evaluate.evaluate`; only how many fly at once differs)."""

    t = cfg.train
    if t.heldout_every:
        return t.heldout_episodes
    return max(1, min(t.eval_episodes, BATCH))


def seed_actors(trainer: Trainer, rs) -> list:
    """Each seed's actor parameters (numpy) from a vmapped training state, indexed on
    the host: no program per leaf and seed."""
    agents = processes.on_host(rs.agent)
    n = jax.tree.leaves(agents)[0].shape[0]
    return [
        trainer.agent.actor_params(trainer.replica(jax.tree.map(lambda x, i=i: x[i], agents)))
        for i in range(n)
    ]


def heldout(spec: Spec, trainer: Trainer, rs, confirm: bool = False) -> list[dict]:
    """Each seed's deterministic policy on the fixed held-out episodes (``heldout_*``:
    Rs, Rc, Rl in %, and the seconds the evaluation took), or with ``confirm`` on the
    final evaluation's episodes (``confirm_*``: ``eval_episodes`` from
    ``eval_key(eval_seed)``). One evaluation program serves every seed and chunk."""
    cfg = spec.cfg
    t = cfg.train
    prefix, seed, episodes = (
        ("confirm", t.eval_seed, t.eval_episodes)
        if confirm
        else ("heldout", t.heldout_seed, t.heldout_episodes)
    )
    out = []
    for actor in seed_actors(trainer, rs):
        policy = make_policy(jax.device_put(actor), trainer.agent, cfg.env.state_space, cfg.name)
        t0 = time.perf_counter()
        result = _evaluate(spec, policy, seed, episodes)
        out.append(
            {
                f"{prefix}_Rs": result["Rs"]["value"],
                f"{prefix}_Rc": result["Rc"]["value"],
                f"{prefix}_Rl": result["Rl"]["value"],
                f"{prefix}_time_s": time.perf_counter() - t0,
                **({"_result": result} if confirm else {}),
            }
        )
    return out


def _export(cfg: config_lib.Config, run_dir: Path, folder: Path, seed: int, actor) -> None:
    """Seed ``seed``'s policy in ``folder/policy``; Diverged for a policy holding NaN or
    infinity, WriteFailed where it cannot be written."""
    try:
        save_policy(folder / "policy", dataclasses.replace(cfg, seed=seed), actor)
    except PolicyError as err:
        raise Diverged(f"seed {seed}: {err}") from None
    except OSError as err:
        raise WriteFailed(
            f"cannot write the policy in {str(folder / 'policy')!r}: "
            f"{storage.describe(err)}; the final checkpoint is complete: continue with: "
            f"python -m navjax.train --resume {run_dir}"
        ) from None


def _heldout_summary(cfg: config_lib.Config, records: list[dict]) -> dict | None:
    """The held-out evaluations of one seed's records, or None where there were none."""
    marks = [r for r in records if "heldout_Rs" in r]
    if not marks:
        return None
    return {
        "episodes": cfg.train.heldout_episodes,
        "heldout_seed": cfg.train.heldout_seed,
        "Rs": marks[-1]["heldout_Rs"],
        # Seconds of the run (compilation included) at which the held-out Rs first
        # reached each level; None where it never did.
        "seconds_to": {
            str(level): next((r["heldout_at_s"] for r in marks if r["heldout_Rs"] >= level), None)
            for level in (90, 95)
        },
        "evaluation_seconds": sum(r["heldout_time_s"] for r in marks),
        # Confirmations on the final evaluation's episodes (train.target_success).
        "confirmations": [
            {"chunk": r["chunk"], "Rs": r["confirm_Rs"], "at_s": r["confirm_at_s"]}
            for r in records
            if "confirm_Rs" in r
        ],
    }


def _final_evaluation(spec: Spec, trainer: Trainer, actor, last_chunk, confirmed) -> dict:
    """The final evaluation's entries of a summary: the confirming evaluation of the
    chunk the run stopped at where there is one (the same policy on the same episodes),
    else a fresh evaluation."""
    cfg = spec.cfg
    # A Policy, as load_policy gives: evaluations of loaded policies share this program.
    policy = make_policy(jax.device_put(actor), trainer.agent, cfg.env.state_space, cfg.name)
    t0 = time.perf_counter()
    chunk_k, result = confirmed or (None, None)
    if chunk_k != last_chunk:
        result = _evaluate(spec, policy, cfg.train.eval_seed, cfg.train.eval_episodes)
    result["eval_seed"] = cfg.train.eval_seed
    return {
        "eval_seconds": time.perf_counter() - t0,
        "eval_from_confirmation": chunk_k == last_chunk,
        "eval": result,
    }


def _say_result(say, cfg, result: dict, who: str) -> None:
    say(
        f"{who}evaluation on {cfg.train.eval_scenario}, {result['episodes']} episodes: "
        + "  ".join(
            f"{n} {result[n]['value']:.1f}% [{result[n]['ci95'][0]:.1f}, "
            f"{result[n]['ci95'][1]:.1f}]"
            for n in ("Rs", "Rc", "Rl")
        )
    )


def finish(spec: Spec, trainer, run_dir, seeds, rs, records, elapsed, say, confirmed=None) -> list:
    """Export every seed's policy, evaluate it (or take the confirming evaluation of the
    chunk the run stopped at, which flew the same episodes), and write its summary, with
    the machine and its f32 matmul GFLOP/s, measured once the run's clock has stopped."""
    cfg = spec.cfg
    summaries = []
    for i, (seed, actor) in enumerate(zip(seeds, seed_actors(trainer, rs), strict=True)):
        folder = seed_dir(run_dir, seeds, i)
        _export(cfg, run_dir, folder, seed, actor)
        last = records[i][-1] if records[i] else {}
        summary = {
            "seed": seed,
            "seeds_in_program": len(seeds),
            "chunks": last.get("chunk", 0),
            "env_steps": last.get("env_steps", 0),
            "episodes": last.get("episodes", 0),
            "train_seconds": last.get("time_s", 0.0),
            "first_chunk_seconds": records[i][0]["time_s"] if records[i] else None,
            "stopped_by": stop_reason(cfg, records, last.get("chunk", 0), num_chunks(cfg)),
        }
        marks = _heldout_summary(cfg, records[i])
        if marks is not None:
            summary["heldout"] = marks
        if cfg.train.eval_episodes:
            final = _final_evaluation(
                spec, trainer, actor, last.get("chunk"), (confirmed or {}).get(i)
            )
            summary.update(final)
            _say_result(say, cfg, final["eval"], f"seed {seed}: " if len(seeds) > 1 else "")
        summaries.append(summary)
    total = elapsed()
    # The Unix time the run's clock read zero at: the runner's start, unless resumed.
    started_at = time.time() - total
    # About a second, after the clock: figures come with it. Runs that end within a
    # minute of each other on one machine (sweeps, notebooks, the tests) share one
    # measurement; the machine's speed can change within minutes.
    where = machine(max_age_s=MACHINE_MAX_AGE_S)
    for i, summary in enumerate(summaries):
        summary["total_seconds"] = total
        summary["started_at"] = started_at
        summary["machine"] = where
        write_json(seed_dir(run_dir, seeds, i) / "summary.json", summary)
    return summaries
