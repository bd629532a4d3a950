"""The episode pool of a training run (``train.reset_pool``, ours): the fresh episodes
of a chunk's resets, drawn before the chunk by a program of their own and taken in
order (`navjax.env.VecEnv.step_from`), so that neither the chunk nor the init holds the
scene's draw. The environments of a fresh run start in its first chunk, on the first
chunk's pool."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from navjax.env import EpisodePool
from navjax.env.state import as_env_state, as_vec_env_state, state_axes

# The side stream of a chunk's key that draws its pool.
STREAM = 0x706F6F6C


def draw(venv, params, size: int, key_data) -> EpisodePool:
    """``size`` fresh episodes for the chunk that starts from a state with this key
    (`RunnerState.key`, one device's): a side stream of the key, which the chunk goes
    on splitting as it did."""
    key = jax.random.fold_in(jax.random.wrap_key_data(key_data), STREAM)
    return venv.draw_pool(key, size, params)


def shapes(size: int, state) -> EpisodePool:
    """The shapes and dtypes of a pool of ``size`` for a state of these shapes (any
    leading axes: seeds, devices), read off the state's environments without a trace."""
    lead = state.obs.ndim - 2  # the axes before the environments'

    def grown(x, axis):
        shape = list(x.shape)
        shape[lead + axis] = size
        return jax.ShapeDtypeStruct(tuple(shape), x.dtype)

    fresh = jax.tree.map(grown, as_env_state(state.env_state), state_axes(state.env_state))
    return EpisodePool(
        obs=grown(state.obs, 0),
        state=as_vec_env_state(fresh),
        next=jax.ShapeDtypeStruct(state.obs.shape[:lead], jnp.int32),
    )


def start(venv, rs, pool: EpisodePool):
    """``rs`` with every environment on the pool's next episode where no iteration has
    run yet (a fresh run's state, whose environments hold zeros until then), and the
    pool after; ``rs`` as it is otherwise. One device's share."""
    fresh = jnp.broadcast_to(rs.iteration == 0, (venv.num_envs,))
    obs, env_state, pool = venv.take(pool, fresh, rs.obs, rs.env_state)
    return rs.replace(obs=obs, env_state=env_state), pool
