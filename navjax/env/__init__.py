"""The pure-JAX 2-D LiDAR navigation environment."""

from navjax.env.geometry import Obstacles, Scene
from navjax.env.nav_env import COLLISION, OUTCOMES, RUNNING, SUCCESS, TIMEOUT, NavEnv
from navjax.env.params import EnvParams, EpisodeMix, observation_size
from navjax.env.scenarios import (
    DENSITY_SCENES,
    DYNAMIC_SCENES,
    PAPER_SCENES,
    SCENARIO_NAMES,
    make_env,
    make_mixed_env,
    make_mixed_params,
    make_params,
    scene_params,
)
from navjax.env.scene_file import SceneError, read_scene, write_scene
from navjax.env.state import EnvState, VecEnvState
from navjax.env.wrappers import EpisodePool, VecEnv

__all__ = [
    "COLLISION",
    "DENSITY_SCENES",
    "DYNAMIC_SCENES",
    "PAPER_SCENES",
    "OUTCOMES",
    "RUNNING",
    "SCENARIO_NAMES",
    "SUCCESS",
    "TIMEOUT",
    "EnvParams",
    "EnvState",
    "EpisodeMix",
    "NavEnv",
    "Obstacles",
    "Scene",
    "SceneError",
    "EpisodePool",
    "VecEnv",
    "VecEnvState",
    "make_env",
    "make_mixed_env",
    "make_mixed_params",
    "make_params",
    "observation_size",
    "read_scene",
    "scene_params",
    "write_scene",
]
