"""Guided flights (``train.guide``, ours): a share of the training environments fly the
plan follower (`navjax.env.nav_env.follow`) instead of the policy, and their
transitions go in the replay like the policy's."""

from __future__ import annotations

import math

import jax.numpy as jnp

from navjax.config import TrainConfig
from navjax.env import VecEnv, VecEnvState
from navjax.env.params import EnvParams


def guided(
    t: TrainConfig, venv: VecEnv, params: EnvParams, env_state: VecEnvState, env_steps, action
):
    """``action`` with the plan follower's command in the guided environments, and which
    those are ((num_envs,) bool): the first ``t.guide`` share of them, falling linearly
    to none over the run's first ``t.guide_steps`` env steps (0: it stays); with
    ``t.guide_movers`` off, only those whose obstacles stand still."""
    n = action.shape[0]
    # Environment i is guided while i < guide * n * (1 - env_steps / guide_steps), in
    # products only: a quotient may round one way in the mask and another where XLA
    # fuses the mask into the choice of action, and both must agree at the boundary.
    index = jnp.arange(n, dtype=jnp.float32)
    if t.guide_steps:
        left = jnp.clip(t.guide_steps - env_steps, 0, t.guide_steps).astype(jnp.float32)
        mask = index * t.guide_steps < (t.guide * n) * left
    else:
        mask = index < t.guide * n
    if not t.guide_movers:  # slot-major: (N, num_envs)
        mask &= ~jnp.any(env_state.obstacles.moving, axis=0)
    # Only the first m environments are ever guided: the follower reads their plans.
    # (A lax.cond to skip it once the share is none would not: the runner vmaps the
    # chunk over seeds, and a cond under vmap computes both branches.)
    m = math.ceil(t.guide * n)
    head = venv.follow(env_state, params, first=m).astype(action.dtype)
    follow = jnp.concatenate([head, action[m:]])
    return jnp.where(mask[:, None], follow, action), mask
