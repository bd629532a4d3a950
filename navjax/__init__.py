"""navjax: UAV navigation through dense and moving obstacle fields, end to end in JAX."""

from navjax.env import (
    EnvParams,
    EnvState,
    NavEnv,
    Obstacles,
    VecEnv,
    VecEnvState,
    make_env,
    make_mixed_env,
)
from navjax.policy import Policy, PolicyError, RecurrentPolicy, load_policy

__all__ = [
    "EnvParams",
    "EnvState",
    "NavEnv",
    "Obstacles",
    "Policy",
    "PolicyError",
    "RecurrentPolicy",
    "VecEnv",
    "VecEnvState",
    "load_policy",
    "make_env",
    "make_mixed_env",
]
__version__ = "0.1.0"
