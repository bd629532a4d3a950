"""Many environments at once, with auto-reset.

`VecEnv` vmaps `NavEnv` over ``num_envs`` environments. When an episode ends, its
environment starts a new one in the same step; the observation returned is the new
episode's first, and ``info["next_obs"]`` keeps the true next observation of the
finished one, for bootstrapping.

Drawing a scene (150 obstacles, several rejection rounds) costs far more random
numbers than a step, so resets are not computed for every environment and then
selected, as a plain ``jnp.where`` auto-reset would do: fresh episodes are drawn in
batches of ``reset_batch`` only for the environments that finished, by a
``lax.while_loop`` that scatters them into place (usually one round per step, none
when no episode ended). Every finished environment gets its own fresh episode.

A training chunk takes its fresh episodes from an `EpisodePool` drawn ahead instead
(`VecEnv.draw_pool`, `VecEnv.step_from`): a gather, so the chunk's program holds no
scene draw (a quarter of its XLA kernels), and the draw compiles once, in the pool's.

The batched state is a `VecEnvState`: obstacle arrays slot-major, (N, num_envs[, 2]),
every other field env-major; the LiDAR loops over obstacles, and this layout saves it a
transpose of the whole scene every step (about 20% of a step). ``state.env(i)`` gives
one environment's `EnvState`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from navjax.env.geometry import Obstacles
from navjax.env.nav_env import NavEnv, follow
from navjax.env.params import EnvParams
from navjax.env.state import (
    EnvState,
    VecEnvState,
    as_env_state,
    as_vec_env_state,
    state_axes,
    vmap_axes,
)

GRID_STATES = ("memory", "plan", "carrot")  # state spaces whose state holds a grid


def _has_grid(params: EnvParams) -> bool:
    """Whether an environment's state holds a grid a side (static)."""
    return params.reward_distance == "geodesic" or params.state_space in GRID_STATES


@struct.dataclass
class EpisodePool:
    """Fresh episodes drawn ahead (`VecEnv.draw_pool`), taken in order by
    `VecEnv.step_from`: obs (size, obs_size), state a `VecEnvState` of ``size``
    environments, next () the index of the next one to take. Past the last, the pool
    starts again from its first."""

    obs: jnp.ndarray
    state: VecEnvState
    next: jnp.ndarray

    @property
    def size(self) -> int:
        return int(self.obs.shape[0])


class VecEnv:
    """``num_envs`` auto-resetting copies of ``env``. Shapes carry a leading (num_envs,).

    reset_batch: episodes drawn per round of the reset loop; default ceil(num_envs / 64),
    a little above the share of environments that finish in a typical step.
    """

    def __init__(self, env: NavEnv, num_envs: int, reset_batch: int | None = None):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.env = env
        self.num_envs = int(num_envs)
        self.reset_batch = int(reset_batch or max(1, math.ceil(num_envs / 64)))
        if not 1 <= self.reset_batch <= self.num_envs:
            raise ValueError(f"reset_batch must be in [1, num_envs={num_envs}], got {reset_batch}")

    def reset(self, key: jax.Array, params: EnvParams) -> tuple[jnp.ndarray, VecEnvState]:
        """Start every environment: obs (num_envs, obs_size) and the batched state."""
        obs, state = self._reset(key, self.num_envs, params)
        return obs, as_vec_env_state(state)

    def _reset(self, key, n, params) -> tuple[jnp.ndarray, EnvState]:
        keys = jax.random.split(key, n)
        layout = Obstacles(*(1,) * 7, params.max_cylinders, params.box_slots)
        axes = vmap_axes(
            layout,
            params.dynamics != "kinematic",
            params.reward_distance == "geodesic",
            params.state_space in GRID_STATES,
        )
        return jax.vmap(self.env.reset, in_axes=(0, None), out_axes=(0, axes))(keys, params)

    def step(self, key: jax.Array, state: VecEnvState, action: jnp.ndarray, params: EnvParams):
        """Step every environment; finished ones start a new episode.

        Returns (obs, state, reward, done, info), each with a leading (num_envs,);
        ``info["next_obs"]`` is the pre-reset next observation.
        """
        k_step, k_reset = jax.random.split(key)
        obs, state, reward, done, info = self._advance(k_step, state, action, params)
        obs, state = self.reset_done(k_reset, done, obs, state, params)
        return obs, state, reward, done, info

    def step_from(self, pool: EpisodePool, key, state: VecEnvState, action, params):
        """`step`, with the finished environments' fresh episodes taken from ``pool`` in
        order; returns (obs, state, reward, done, info, the pool after)."""
        obs, state, reward, done, info = self._advance(key, state, action, params)
        if not _has_grid(params):
            obs, state, pool = self.take(pool, done, obs, state)
            return obs, state, reward, done, info, pool
        # A state with a grid (the plan's, the memory's, the geodesic's): gathering the
        # pool's episodes costs about as much as the step, and most steps end none.
        obs, state, pool = jax.lax.cond(
            jnp.any(done),
            lambda: self.take(pool, done, obs, state),
            lambda: (obs, state, pool),
        )
        return obs, state, reward, done, info, pool

    def _advance(self, key, state: VecEnvState, action, params):
        if not isinstance(state, VecEnvState):
            raise TypeError(f"VecEnv.step takes a VecEnvState, got {type(state).__name__}")
        keys = jax.random.split(key, self.num_envs)
        axes = state_axes(state)
        obs, batched, reward, done, info = jax.vmap(
            self.env.step, in_axes=(0, axes, 0, None), out_axes=(0, axes, 0, 0, 0)
        )(keys, as_env_state(state), action, params)
        return obs, as_vec_env_state(batched), reward, done, dict(info, next_obs=obs)

    def draw_pool(self, key: jax.Array, size: int, params: EnvParams) -> EpisodePool:
        """``size`` fresh episodes drawn as `reset` draws them, for `step_from`."""
        obs, state = self._reset(key, size, params)
        return EpisodePool(obs, as_vec_env_state(state), jnp.zeros((), jnp.int32))

    def take(self, pool: EpisodePool, done, obs, state: VecEnvState):
        """Replace the environments where ``done`` with the pool's next episodes, in the
        environments' order; returns (obs, state, the pool after)."""
        rank = jnp.cumsum(done) - 1
        idx = (pool.next + rank) % pool.size
        axes = state_axes(state)

        def put(old, new, axis=0):
            mask = done.reshape((1,) * axis + (-1,) + (1,) * (old.ndim - axis - 1))
            return jnp.where(mask, jnp.take(new, idx, axis=axis, mode="clip"), old)

        fresh = jax.tree.map(put, as_env_state(state), as_env_state(pool.state), axes)
        after = pool.replace(next=(pool.next + done.sum().astype(jnp.int32)) % pool.size)
        return put(obs, pool.obs), as_vec_env_state(fresh), after

    def follow(self, state: VecEnvState, params: EnvParams, first: int | None = None):
        """The plan follower's command (num_envs, 2) in every environment, or (first, 2)
        in the first ``first`` (`navjax.env.nav_env.follow`: ``state_space`` "plan" or
        "carrot")."""
        axes = state_axes(state)
        one = as_env_state(state)
        if first is not None:
            one = jax.tree.map(lambda x, ax: jax.lax.slice_in_dim(x, 0, first, axis=ax), one, axes)
        return jax.vmap(follow, in_axes=(axes, None))(one, params)

    def reset_done(self, key, done, obs, state: VecEnvState, params):
        """Replace the environments where ``done`` (num_envs,) with fresh episodes."""
        size, n = self.reset_batch, self.num_envs
        axes = state_axes(state)

        def pending(carry):
            return jnp.any(carry[0])

        def draw(carry):
            todo, obs, state, i = carry
            idx = jnp.nonzero(todo, size=size, fill_value=n)[0]
            fresh_obs, fresh = self._reset(jax.random.fold_in(key, i), size, params)

            def put(old, new, axis=0):
                return old.at[(slice(None),) * axis + (idx,)].set(new, mode="drop")

            state = jax.tree.map(put, state, fresh, axes)
            return put(todo, jnp.zeros(size, bool)), put(obs, fresh_obs), state, i + 1

        carry = (done, obs, as_env_state(state), 0)
        _, obs, state, _ = jax.lax.while_loop(pending, draw, carry)
        return obs, as_vec_env_state(state)
