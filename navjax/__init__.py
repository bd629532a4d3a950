"""navjax: UAV navigation through dense and moving obstacle fields, end to end in JAX."""

from navjax.env import EnvParams, EnvState, NavEnv, Obstacles, VecEnv, make_env

__all__ = ["EnvParams", "EnvState", "NavEnv", "Obstacles", "VecEnv", "make_env"]
__version__ = "0.1.0"
