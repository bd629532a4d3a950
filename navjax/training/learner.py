"""A run that starts from another run's learner (``--init-from``): the networks,
optimiser states, temperature and reward-schedule episode counter of its newest usable
checkpoint, with fresh environments and an empty replay buffer."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from navjax.training import checkpoint
from navjax.training.errors import BadInput
from navjax.training.run_dir import RUN_FILE


def read_init_from(run_dir: Path) -> str | None:
    """The run folder a run's learner started from (``run.json``), or None."""
    try:
        value = json.loads((run_dir / RUN_FILE).read_text()).get("init_from")
    except (OSError, ValueError, AttributeError):
        return None
    return value if isinstance(value, str) else None


def learner_from(source: str | Path, rs: Any, n_seeds: int, say, warn) -> dict:
    """The learner (networks, optimiser states, temperature) and the episode counter E
    of the newest usable checkpoint of run folder ``source``, as ``{"agent", "episode"}``
    fields of a training state like ``rs`` (which may be abstract): a run that goes on
    from another's learner, with fresh environments and an empty replay buffer, and the
    reward schedule where the other left it. A source that trained one seed starts every
    seed; one of several seeds starts as many."""
    src = Path(source)
    where = f"--init-from {str(src)!r}"
    if not src.is_dir():
        raise BadInput(f"{where}: no such run folder")
    if not checkpoint.steps(src):
        raise BadInput(
            f"{where}: it holds no checkpoints (a run folder that training wrote has them; "
            "a policy folder holds only the actor)"
        )
    part = {
        "agent": jax.eval_shape(lambda a: a, rs.agent),
        "episode": jax.eval_shape(lambda e: e, rs.episode),
    }
    try:
        restored = checkpoint.restore_part(src, part, on_skip=warn)
    except checkpoint.CheckpointMismatch as err:
        raise BadInput(f"{where}: its learner does not fit this config: {err}") from None
    except checkpoint.CheckpointError as err:
        raise BadInput(f"{where}: {err}") from None
    agent, episode = restored.state["agent"], restored.state["episode"]
    have = int(episode.shape[0])
    if have not in (1, n_seeds):
        raise BadInput(
            f"{where}: it trained {have} seeds together, this run {n_seeds}: "
            f"train 1 or {have} seeds"
        )
    if have != n_seeds:
        agent, episode = jax.tree.map(
            lambda x: jnp.broadcast_to(x, (n_seeds, *x.shape[1:])), (agent, episode)
        )
    say(
        f"learner from {src} (checkpoint {restored.step}; reward schedule at episode "
        f"{float(np.asarray(episode).max()):,.0f})"
    )
    return {"agent": agent, "episode": episode}
