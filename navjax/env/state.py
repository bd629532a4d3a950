"""The state of one episode of the navigation environment, and of a batch of them."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from navjax.env.geometry import Obstacles


@dataclasses.dataclass(frozen=True)
class _StateFields:
    """The fields of an episode's state, shared by `EnvState` and `VecEnvState`."""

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
    body: jnp.ndarray | None
    geo: jnp.ndarray | None
    memory: jnp.ndarray | None


@struct.dataclass
class EnvState(_StateFields):
    """State of one episode. Units: m, rad, s; shapes for one environment.

    pos (2,), yaw () heading in [-pi, pi), goal (2,), t () steps taken (int32),
    obstacles (N slots). v_lin, v_yaw, a_lin, a_yaw (): velocities and accelerations of
    the action just executed. beam_distances (num_beams,) the current LiDAR reading;
    beam_delta (num_beams,) and yaw_delta () its change and the heading change over the
    last step (0 at reset). path_length () metres flown. misplaced () obstacles that the
    placement had to deactivate (int32). body: None with ``dynamics="kinematic"``; with
    ``"mjx"`` the quadrotor's rigid-body state (13,), MuJoCo's qpos (position, quaternion)
    then qvel (world-frame velocity, body-frame rates), whose planar pose ``pos`` and
    ``yaw`` repeat; v_lin and v_yaw are then the command, not the body's velocity.
    geo: None, or with ``reward_distance="geodesic"`` the episode's distance field to
    the goal (n, n) m (`navjax.env.geodesic`). memory: None, or with
    ``state_space="memory"`` the grid of past hits and visits (n, n, 2)
    (`navjax.env.memory`), or with ``"plan"`` the seen map and its way to the goal
    (n, n, 2) (`navjax.env.plan`).
    """


@struct.dataclass
class VecEnvState(_StateFields):
    """State of ``num_envs`` environments (`navjax.env.VecEnv`): the fields of
    `EnvState`, batched. Not an `EnvState`, so that the environment's own functions
    refuse it: take one environment with ``env(i)``.

    Layout: the obstacle arrays are slot-major, ``obstacles.center`` (N, num_envs, 2)
    and the other obstacle fields (N, num_envs), because the LiDAR loops over obstacle
    slots and this layout saves it a transpose of the whole scene every step; every
    other field has the environments first, ``pos`` (num_envs, 2), ``t`` (num_envs,).
    """

    @property
    def num_envs(self) -> int:
        return int(self.pos.shape[0])

    def env(self, i) -> EnvState:
        """Environment ``i``'s `EnvState` (``i`` may be traced)."""
        axes = state_axes(self)
        return jax.tree.map(lambda x, ax: jnp.take(x, i, axis=ax), as_env_state(self), axes)


def vmap_axes(
    obstacles: Obstacles, body: bool = False, geo: bool = False, memory: bool = False
) -> EnvState:
    """``jax.vmap`` axes of a batched state in `VecEnvState`'s layout, as an `EnvState`
    tree: 1 for the obstacle arrays (slot-major), 0 for the rest; ``body``: whether the
    state carries a rigid body (``dynamics="mjx"``), ``geo`` a distance field
    (``reward_distance="geodesic"``), ``memory`` a memory grid
    (``state_space="memory"`` or ``"plan"``)."""
    axes = {f.name: 0 for f in dataclasses.fields(EnvState)}
    axes.update(
        body=0 if body else None,
        geo=0 if geo else None,
        memory=0 if memory else None,
        obstacles=jax.tree.map(lambda _: 1, obstacles),
    )
    return EnvState(**axes)


def state_axes(state) -> EnvState:
    """`vmap_axes` of a batched state (`VecEnvState`, or an `EnvState` tree of one)."""
    present = (state.body is not None, state.geo is not None, state.memory is not None)
    return vmap_axes(state.obstacles, *present)


def as_env_state(state: VecEnvState) -> EnvState:
    """The same arrays as an `EnvState` tree, for ``jax.vmap`` with `vmap_axes` only."""
    return EnvState(**{f.name: getattr(state, f.name) for f in dataclasses.fields(EnvState)})


def as_vec_env_state(state: EnvState) -> VecEnvState:
    """The inverse of `as_env_state`."""
    return VecEnvState(**{f.name: getattr(state, f.name) for f in dataclasses.fields(EnvState)})
