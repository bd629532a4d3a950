"""Typed training configuration: YAML file + ``key=value`` overrides, validated.

The dataclasses below are the schema and their defaults are navjax's fast recipe: the
paper's proposed model (SAC, proposed state, dynamic reward) on the training scene,
stopped at a held-out success rate of 95% (``configs/fast.yaml`` repeats them for
reading). ``python -m navjax.train`` without ``--config`` trains
``configs/generalist-quick.yaml``, which starts from them. The paper's models train
with the settings of ``configs/ours.yaml``, which made ``results/``. OmegaConf checks
keys and types when a YAML file or an override is merged; `validate` then checks
values and the relations between them, including every environment override, before
anything is compiled or written. Every problem surfaces as a `ConfigError` whose message is a
single line that names the key.
"""

from navjax.config.checks import resolve_devices, validate
from navjax.config.files import from_dict, load, to_yaml
from navjax.config.schema import (
    ALGOS,
    MIX,
    AgentConfig,
    Config,
    ConfigError,
    EnvConfig,
    TrainConfig,
    env_overrides,
    observation_size,
    program_identity,
    to_dict,
)

__all__ = [
    "ALGOS",
    "MIX",
    "AgentConfig",
    "Config",
    "ConfigError",
    "EnvConfig",
    "TrainConfig",
    "env_overrides",
    "from_dict",
    "load",
    "observation_size",
    "program_identity",
    "resolve_devices",
    "to_dict",
    "to_yaml",
    "validate",
]
