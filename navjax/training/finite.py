"""The chunk's checks for NaN and infinity, traced inside it: where each update metric
and each part of the learner's state first stopped being finite."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp


def first_nonfinite(per_iter: dict, updated, agent_state, iters: int) -> dict:
    """Each metric of ``per_iter`` (iters,) and each floating-point part of the learner's
    state mapped to the iteration where it was first NaN or infinite, or -1: the metrics
    at every iteration with updates, the state at the end of the chunk (iters - 1).

    Each check is one reduction over many arrays stacked together: a reduction per
    metric and per leaf of the state cost a compiled kernel each."""
    names = list(per_iter)
    first = {}
    if names:
        bad = updated & ~jnp.isfinite(jnp.stack([per_iter[k] for k in names]))
        at = jnp.where(bad.any(axis=1), jnp.argmax(bad, axis=1), -1).astype(jnp.int32)
        first.update({k: at[i] for i, k in enumerate(names)})
    for name, part in state_parts(agent_state).items():
        first[name] = jnp.where(all_finite(part), -1, iters - 1).astype(jnp.int32)
    return first


def state_parts(agent_state) -> dict[str, Any]:
    """The fields of a learner's state that hold floating-point arrays, by name."""
    parts = {}
    for f in dataclasses.fields(agent_state):
        value = getattr(agent_state, f.name)
        if any(jnp.issubdtype(x.dtype, jnp.floating) for x in jax.tree.leaves(value)):
            parts[f.name] = value
    return parts


def all_finite(tree) -> jnp.ndarray:
    """Whether every floating-point value in ``tree`` is finite, (): one check over all
    its leaves laid end to end."""
    leaves = [x.ravel() for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
    return jnp.isfinite(jnp.concatenate(leaves)).all()
