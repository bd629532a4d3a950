"""A curriculum of the proximity penalties (ours, ``train.penalty_from`` and
``train.penalty_steps``): ``env.params.near_penalty`` and ``warn_penalty`` scaled by
``penalty_from`` at the start of training, rising linearly to their own values over the
first ``penalty_steps`` env steps. The evaluations fly the policy alone and count
outcomes, which the penalties do not change."""

from __future__ import annotations

import jax.numpy as jnp

from navjax.config import TrainConfig
from navjax.env.params import EnvParams


def penalties(t: TrainConfig, params: EnvParams, env_steps) -> EnvParams:
    """``params`` with the proximity penalties of the curriculum at ``env_steps`` (as
    they are when ``t.penalty_steps`` is 0)."""
    if not t.penalty_steps:
        return params
    rise = jnp.clip(env_steps / t.penalty_steps, 0.0, 1.0)
    scale = t.penalty_from + (1.0 - t.penalty_from) * rise
    return params.replace(
        near_penalty=params.near_penalty * scale, warn_penalty=params.warn_penalty * scale
    )
