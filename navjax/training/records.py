"""A chunk's record (what the metrics file holds per chunk and seed), the first NaN or
infinity a chunk reports, and the rules that stop a run."""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np

from navjax import config as config_lib
from navjax.training import checkpoint
from navjax.training.trainer import COUNTS


def summarise_chunk(raw: dict, chunk_index: int, seconds: float, recent) -> dict:
    """One metrics record from a chunk's raw sums (one seed's); ``recent`` collects
    (episodes, successes) of the chunks so far, for the success rate over the last
    >= 200 episodes."""
    m = {k: float(np.asarray(v)) for k, v in raw.items() if k != "first_nonfinite"}
    n = m["episodes"]
    out = {
        "chunk": chunk_index,
        "env_steps": int(m.pop("env_steps")),
        "episodes": int(m.pop("episode")),
        "time_s": seconds,
        "episodes_in_chunk": int(n),
        "success_rate": m["successes"] / n if n else None,
        "collision_rate": m["collisions"] / n if n else None,
        "timeout_rate": m["timeouts"] / n if n else None,
        "episode_return": m["return_sum"] / n if n else None,
        "episode_length": m["length_sum"] / n if n else None,
    }
    recent.append((n, m["successes"]))
    window = [0, 0]
    for e, s in reversed(recent):
        window[0] += e
        window[1] += s
        if window[0] >= 200:
            break
    out["recent_success_rate"] = window[1] / window[0] if window[0] else None
    for k in COUNTS:
        m.pop(k)
    out.update(m)
    return out


def recent_from(records: list[dict]) -> deque:
    recent: deque = deque(maxlen=64)
    for r in records:
        n = r["episodes_in_chunk"]
        recent.append((n, round((r["success_rate"] or 0.0) * n)))
    return recent


def pool_overrun(new: list[dict], trainer) -> str | None:
    """A one-line warning where a chunk took more fresh episodes than its pool holds
    (`navjax.training.pool`: the pool then starts again at its first, so those episodes
    fly twice), else None. ``new``: the chunk's records, one per seed; the first chunk
    of a fresh run also takes every environment's first episode."""
    if not trainer.pool_size:
        return None
    first = trainer.local_envs if new[0]["chunk"] == 1 else 0
    taken = -(-max(r["episodes_in_chunk"] for r in new) // trainer.devices) + first
    if taken <= trainer.pool_size:
        return None
    where = " per device" if trainer.devices > 1 else ""
    return (
        f"chunk {new[0]['chunk']} took {taken} fresh episodes{where} from a pool of "
        f"{trainer.pool_size} (train.reset_pool): {taken - trainer.pool_size} flew twice; "
        "a larger train.reset_pool draws them all"
    )


def first_nonfinite(first: dict, iters: int, num_envs: int, end_env_steps: int):
    """(quantity, env step) of the earliest NaN or infinity a chunk's summary reports,
    or None. ``first`` maps a quantity to the chunk iteration where it first appeared
    (-1: never)."""
    found = [(int(i), name) for name, i in first.items() if int(i) >= 0]
    if not found:
        return None
    i, name = min(found)
    return name, end_env_steps - (iters - 1 - i) * num_envs


def stop_reason(cfg: config_lib.Config, records: list[list[dict]], done: int, total: int):
    """Why a run stops after ``done`` chunks, or None while it goes on: "steps" (all
    chunks done), "max_episodes", "target_success" (every seed's latest held-out Rs
    reached it) or "time_budget"."""
    t = cfg.train
    last = [r[-1] for r in records if r]
    if done >= total:
        return "steps"
    if not last or len(last) < len(records):
        return None
    if t.max_episodes and min(r["episodes"] for r in last) >= t.max_episodes:
        return "max_episodes"
    if t.target_success:
        # The held-out Rs reached the target, and so did the confirming evaluation on
        # fresh episodes (where there is one: train.eval_episodes > 0).
        key = "confirm_Rs" if t.eval_episodes else "heldout_Rs"
        if all(r.get(key, -1.0) >= t.target_success for r in last):
            return "target_success"
    if t.time_budget_s and last[0]["time_s"] >= t.time_budget_s:
        return "time_budget"
    return None


def goes_on(cfg: config_lib.Config, run_dir: Path, total: int) -> bool:
    """Whether a resume of ``run_dir`` will train, by its newest checkpoint's records
    (True where they cannot be read: the restore then decides)."""
    step = checkpoint.latest_step(run_dir)
    try:
        records = checkpoint.read_manifest(run_dir, step)["records"]
        return stop_reason(cfg, [list(r) for r in records], step, total) is None
    except (checkpoint.CheckpointError, KeyError, TypeError):
        return True
