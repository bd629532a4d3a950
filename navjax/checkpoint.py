"""Orbax checkpoints of the whole training state.

The state (networks, optimiser states, temperature, replay buffer, environments,
episode counter, keys) is one pytree of plain arrays (the training state keeps its PRNG
key as raw key data), so a restored run continues bit for bit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

CHECKPOINT_DIR = "checkpoints"


class CheckpointError(RuntimeError):
    """A missing, partial or mismatched checkpoint; the message says which."""


def manager(run_dir: str | Path, max_to_keep: int = 2) -> ocp.CheckpointManager:
    path = Path(run_dir).absolute() / CHECKPOINT_DIR
    options = ocp.CheckpointManagerOptions(
        max_to_keep=max_to_keep, create=True, enable_async_checkpointing=False
    )
    return ocp.CheckpointManager(path, options=options)


def save(mgr: ocp.CheckpointManager, step: int, state: Any) -> None:
    """Write ``state`` as checkpoint ``step`` (a chunk count) and wait for it."""
    mgr.save(step, args=ocp.args.StandardSave(state), force=True)
    mgr.wait_until_finished()


def latest_step(run_dir: str | Path) -> int | None:
    path = Path(run_dir) / CHECKPOINT_DIR
    if not path.is_dir():
        return None
    return manager(run_dir).latest_step()


def restore(run_dir: str | Path, template: Any, step: int | None = None) -> tuple[int, Any]:
    """Restore the latest (or ``step``) checkpoint of ``run_dir`` into ``template``'s
    structure. ``template`` may be abstract (``jax.eval_shape`` of the initial state)."""
    path = Path(run_dir) / CHECKPOINT_DIR
    if not path.is_dir():
        raise CheckpointError(f"no checkpoints in {str(path)!r}")
    mgr = manager(run_dir)
    step = mgr.latest_step() if step is None else step
    if step is None:
        raise CheckpointError(f"no complete checkpoint in {str(path)!r}")
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), template)
    try:
        restored = mgr.restore(step, args=ocp.args.StandardRestore(abstract))
    except (ValueError, KeyError, TypeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(
            f"checkpoint {step} in {str(path)!r} does not match this config's training "
            f"state: {first}"
        ) from None
    except FileNotFoundError as err:
        raise CheckpointError(f"checkpoint {step} in {str(path)!r} is incomplete: {err}") from None
    return step, restored
