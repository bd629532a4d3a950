"""VecEnv: vmapped stepping with auto-reset that keeps the pre-reset observation."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax.env import TIMEOUT, VecEnv


@pytest.fixture(scope="module")
def short():
    """8 environments whose episodes time out after 3 steps; resets 2 at a time."""
    env, params = navjax.make_env("train", max_steps=3)
    venv = VecEnv(env, 8, reset_batch=2)
    return env, params, venv, jax.jit(venv.reset), jax.jit(venv.step)


def test_shapes_and_layout(short):
    env, params, venv, reset, step = short
    obs, state = reset(jax.random.key(0), params)
    chex.assert_shape(obs, (8, 83))
    chex.assert_shape(state.pos, (8, 2))
    chex.assert_shape(state.obstacles.center, (150, 8, 2))  # obstacle-major
    one = state.env(5)
    chex.assert_shape(one.obstacles.center, (150, 2))
    np.testing.assert_allclose(env.observation(one, params), obs[5], atol=1e-6)


def test_auto_reset_keeps_the_true_next_observation(short):
    env, params, venv, reset, step = short
    obs, state = reset(jax.random.key(0), params)
    actions = jnp.tile(jnp.array([[-1.0, 0.3]]), (8, 1))  # turn in place: no collision
    for t in range(3):
        prev = state
        obs, state, reward, done, info = step(jax.random.key(t), state, actions, params)
    assert bool(done.all())
    assert np.all(np.asarray(info["outcome"]) == TIMEOUT)
    assert bool(info["truncated"].all())
    # The true next observation: what the plain step of the last state gives.
    plain = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))
    unbatched = jax.vmap(prev.env)(jnp.arange(8))
    ref_obs, ref_state, *_ = plain(jax.random.key(0), unbatched, actions, params)
    np.testing.assert_allclose(info["next_obs"], ref_obs, atol=1e-6)
    # Every environment was reset (in four rounds of two) to a fresh, distinct episode.
    assert np.all(np.asarray(state.t) == 0)
    np.testing.assert_allclose(state.pos, 0.0)
    assert not np.allclose(obs, info["next_obs"])
    centres = np.asarray(state.obstacles.center)  # (150, 8, 2)
    assert len({centres[:, i].tobytes() for i in range(8)}) == 8
    observe = jax.jit(env.observation)
    for i in range(8):
        np.testing.assert_allclose(observe(state.env(i), params), obs[i], atol=1e-6)


def test_the_batched_state_is_its_own_type(short):
    import dataclasses

    from navjax.env import EnvState, VecEnvState

    env, params, venv, reset, step = short
    obs, state = reset(jax.random.key(0), params)
    assert isinstance(state, VecEnvState) and state.num_envs == 8
    assert [f.name for f in dataclasses.fields(VecEnvState)] == [
        f.name for f in dataclasses.fields(EnvState)
    ]
    # The functions of one environment refuse it, and say how to take one.
    with pytest.raises(TypeError, match=r"state.env\(i\)"):
        env.step(jax.random.key(0), state, jnp.zeros(2), params)
    with pytest.raises(TypeError, match=r"state.env\(i\)"):
        env.observation(state, params)
    # Indexing every leaf on its first axis does not make one environment of it.
    wrong = jax.tree.map(lambda x: x[0], state)
    with pytest.raises(TypeError):
        env.lidar(wrong, params)
    with pytest.raises(TypeError, match="VecEnvState"):
        venv.step(jax.random.key(0), state.env(0), jnp.zeros((8, 2)), params)


def test_only_finished_environments_reset():
    env, params = navjax.make_env(
        "train", start=[9.9, 0.0], start_heading_spread=0.0, goals=[[0.0, 0.0]], start_clearance=0.0
    )
    venv = VecEnv(env, 4)
    obs, state = jax.jit(venv.reset)(jax.random.key(1), params)
    # Env 0 and 2 fly out of the field (+x), env 1 and 3 stand still.
    actions = jnp.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    step = jax.jit(venv.step)
    for t in range(3):
        before = state
        obs, state, reward, done, info = step(jax.random.key(t), state, actions, params)
    np.testing.assert_array_equal(done, [True, False, True, False])
    np.testing.assert_array_equal(state.t, [0, 3, 0, 3])
    for i in (1, 3):  # untouched: same scene as before the step
        np.testing.assert_array_equal(state.obstacles.center[:, i], before.obstacles.center[:, i])
        np.testing.assert_allclose(obs[i], info["next_obs"][i])


@pytest.fixture(scope="module")
def pool(short):
    """A pool of 5 fresh episodes of the short environments, drawn once."""
    env, params, venv, reset, step = short
    return jax.jit(venv.draw_pool, static_argnums=1)(jax.random.key(7), 5, params)


def test_resets_take_the_pools_episodes_in_order(short, pool):
    env, params, venv, reset, step = short
    obs, state = reset(jax.random.key(0), params)
    assert pool.size == 5 and int(pool.next) == 0
    # Fresh episodes: at the start, each observation its state's own.
    np.testing.assert_array_equal(pool.state.t, 0)
    np.testing.assert_allclose(pool.state.pos, 0.0)
    for i in range(5):
        one = pool.state.env(i)
        np.testing.assert_allclose(env.observation(one, params), pool.obs[i], atol=1e-6)
    centres = np.asarray(pool.state.obstacles.center)  # (150, 5, 2)
    take = jax.jit(venv.take)
    done = jnp.array([True, False, True, False, False, False, True, False])
    new_obs, new, pool = take(pool, done, obs, state)
    assert int(pool.next) == 3
    for env_i, entry in ((0, 0), (2, 1), (6, 2)):
        np.testing.assert_array_equal(new.obstacles.center[:, env_i], centres[:, entry])
        np.testing.assert_array_equal(new_obs[env_i], np.asarray(pool.obs)[entry])
    for i in (1, 3, 4, 5, 7):  # untouched
        np.testing.assert_array_equal(new.obstacles.center[:, i], state.obstacles.center[:, i])
        np.testing.assert_array_equal(new_obs[i], obs[i])
    # Past the last entry the pool starts again from its first.
    done = jnp.array([False, True, False, True, True, False, False, False])
    _, again, pool = take(pool, done, new_obs, new)
    assert int(pool.next) == 1
    for env_i, entry in ((1, 3), (3, 4), (4, 0)):
        np.testing.assert_array_equal(again.obstacles.center[:, env_i], centres[:, entry])


def test_a_step_from_the_pool_is_the_step_with_the_pools_episodes(short, pool):
    env, params, venv, reset, step = short
    obs, state = reset(jax.random.key(0), params)
    step_from = jax.jit(venv.step_from)
    actions = jnp.tile(jnp.array([[-1.0, 0.3]]), (8, 1))
    a, b = (obs, state), (obs, state, pool)
    for t in range(3):
        a_obs, a_state, a_reward, a_done, a_info = step(jax.random.key(t), a[1], actions, params)
        b_obs, b_state, b_reward, b_done, b_info, b_pool = step_from(
            b[2], jax.random.key(t), b[1], actions, params
        )
        a, b = (a_obs, a_state), (b_obs, b_state, b_pool)
        np.testing.assert_array_equal(a_reward, b_reward)
        np.testing.assert_array_equal(a_done, b_done)
        np.testing.assert_array_equal(a_info["next_obs"], b_info["next_obs"])
    assert bool(b_done.all()) and int(b[2].next) == 3  # 8 episodes from a pool of 5
    centres = np.asarray(pool.state.obstacles.center)
    for i, entry in enumerate([0, 1, 2, 3, 4, 0, 1, 2]):
        np.testing.assert_array_equal(b[1].obstacles.center[:, i], centres[:, entry])


@pytest.mark.slow
def test_vmap_over_4096_environments():
    env, params = navjax.make_env("train")
    actions = jax.random.uniform(jax.random.key(1), (4096, 2), minval=-1, maxval=1)
    venv = VecEnv(env, 4096)
    vobs, vstate = jax.jit(venv.reset)(jax.random.key(2), params)
    vobs, vstate, reward, done, info = jax.jit(venv.step)(
        jax.random.key(3), vstate, actions, params
    )
    chex.assert_shape(vobs, (4096, 83))
    chex.assert_shape(info["next_obs"], (4096, 83))
    assert vstate.num_envs == 4096 and np.all(np.isfinite(np.asarray(vobs)))


def test_bad_sizes():
    env, _ = navjax.make_env("train")
    with pytest.raises(ValueError, match="num_envs"):
        VecEnv(env, 0)
    with pytest.raises(ValueError, match="reset_batch"):
        VecEnv(env, 4, reset_batch=9)


def test_a_grid_state_takes_the_pools_episodes_only_where_they_end():
    """With a grid in the state (the plan's), the pool's episodes are taken under a
    condition: steps that end no episode leave the pool's index where it was, and the
    step that ends them takes the next episodes, grids included, in order."""
    env, params = navjax.make_env("dead-end", state_space="plan", max_steps=3)
    venv = VecEnv(env, 2)
    _, state = jax.jit(venv.reset)(jax.random.key(0), params)
    pool = jax.jit(venv.draw_pool, static_argnums=1)(jax.random.key(1), 5, params)
    step = jax.jit(venv.step_from)
    for t in range(3):
        obs, state, _, done, _, pool = step(
            pool, jax.random.key(t), state, jnp.zeros((2, 2)), params
        )
        assert int(pool.next) == (2 if t == 2 else 0) and bool(done.all()) == (t == 2)
    np.testing.assert_array_equal(state.memory, pool.state.memory[:2])
    np.testing.assert_array_equal(obs, pool.obs[:2])
