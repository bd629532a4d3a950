"""A config resolved once: the value every layer below an entry point receives.

`resolve` checks a `Config` (`navjax.config.validate`), counts the devices the run
spreads over, and builds what the settings name: the training environment and its
parameters (a scenario, a scene file or a mix of scene families, with the reward
schedule and every override), the environment overrides every evaluation applies, and
the program identity that decides which compiled program and which checkpoints fit.
The trainer, the run loop, its evaluations and its checkpoints read these; none of
them resolves the config's environment section again.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from navjax import config as config_lib
from navjax.env import EnvParams, NavEnv, make_env, make_mixed_env

# EnvParams overrides that shape training's reward only; evaluations leave them out.
TRAINING_ONLY = ("reward_distance",)


def without_training_only(params: EnvParams) -> EnvParams:
    """``params`` with every `TRAINING_ONLY` field at its default, as evaluations fly."""
    defaults = {f.name: f.default for f in dataclasses.fields(EnvParams) if f.name in TRAINING_ONLY}
    return params.replace(**defaults)


@dataclasses.dataclass(frozen=True, eq=False)
class Spec:
    """A resolved config. ``cfg`` keeps the settings as written (the run folder stores
    them); the rest is what they resolve to."""

    cfg: config_lib.Config
    env: NavEnv
    params: EnvParams  # the training episodes' parameters (a mix's, where there is one)
    eval_overrides: dict[str, Any]  # EnvParams overrides of every evaluation
    devices: int  # the devices one run spreads over (data parallel when > 1)
    identity: dict  # `navjax.config.program_identity`: the program and its state


def resolve(cfg: config_lib.Config | Spec) -> Spec:
    """``cfg`` checked and resolved (a `Spec` is returned as it is). Raises ConfigError,
    one line naming the key, for a bad value or a device count that does not fit."""
    if isinstance(cfg, Spec):
        return cfg
    config_lib.validate(cfg)
    devices = config_lib.resolve_devices(cfg)
    overrides = config_lib.env_overrides(cfg)
    if cfg.env.mix:
        env, params = make_mixed_env(cfg.env.mix, **overrides)
    else:
        env, params = make_env(cfg.env.scenario, **overrides)
    return Spec(
        cfg=cfg,
        env=env,
        params=params,
        # Evaluations read outcomes: a training-only reward signal would cost every
        # evaluation episode its start-up work for nothing.
        eval_overrides={k: v for k, v in overrides.items() if k not in TRAINING_ONLY},
        devices=devices,
        identity=config_lib.program_identity(cfg),
    )
