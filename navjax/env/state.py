"""The per-episode state of the navigation environment."""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from navjax.env.scene import Obstacles


@struct.dataclass
class EnvState:
    """State of one episode. Units: m, rad, s; shapes for one environment.

    pos (2,), yaw () heading in [-pi, pi), goal (2,), t () steps taken (int32),
    obstacles (N slots). v_lin, v_yaw, a_lin, a_yaw (): velocities and accelerations of
    the action just executed. beam_distances (num_beams,) the current LiDAR reading;
    beam_delta (num_beams,) and yaw_delta () its change and the heading change over the
    last step (0 at reset). path_length () metres flown. misplaced () obstacles that the
    placement had to deactivate (int32).
    """

    pos: jnp.ndarray
    yaw: jnp.ndarray
    goal: jnp.ndarray
    t: jnp.ndarray
    obstacles: Obstacles
    v_lin: jnp.ndarray
    v_yaw: jnp.ndarray
    a_lin: jnp.ndarray
    a_yaw: jnp.ndarray
    beam_distances: jnp.ndarray
    beam_delta: jnp.ndarray
    yaw_delta: jnp.ndarray
    path_length: jnp.ndarray
    misplaced: jnp.ndarray
