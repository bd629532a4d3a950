"""The Gymnasium face: Gymnasium's own checker, the ids, and the same episodes as the
JAX API."""

import gymnasium
import jax
import numpy as np
import pytest
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import check_env

import navjax.gym  # registers the ids
from navjax.env import make_env
from navjax.env.scenarios import PAPER_SCENES

SMALL = dict(num_cylinders=5, num_boxes=5)


def test_observations_lie_in_the_bounded_space():
    """The space's bounds hold on random flights of both state spaces, dense scenes
    included (beams at their clip range, the goal across the field)."""
    for space in ("proposed", "baseline"):
        e = gymnasium.make("navjax/density-5-v0", state_space=space)
        box = e.observation_space
        assert np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))
        obs, _ = e.reset(seed=0)
        rng = np.random.default_rng(1)
        for _ in range(150):
            assert box.contains(obs), (space, obs[~((obs >= box.low) & (obs <= box.high))])
            obs, _, terminated, truncated, _ = e.step(rng.uniform(-1, 1, 2).astype(np.float32))
            if terminated or truncated:
                obs, _ = e.reset()


@pytest.fixture(scope="module")
def env():
    return gymnasium.make("navjax/train-v0", render_mode="rgb_array", **SMALL)


def test_gymnasiums_checker_passes(env):
    check_env(env.unwrapped, skip_render_check=False)


def test_every_paper_scene_has_an_id():
    ids = {f"navjax/{s}-v0" for s in ("train", *PAPER_SCENES)} | {"navjax/nav-v0"}
    assert ids <= set(gymnasium.registry)
    e = gymnasium.make("navjax/nav-v0", scenario="dynamic-2", state_space="baseline")
    assert e.unwrapped.scenario == "dynamic-2" and e.observation_space.shape == (31,)


def test_an_episode_is_the_jax_apis_episode(env):
    """The same keys through `NavEnv` give the same observations, rewards and end."""
    obs, _ = env.reset(seed=3)
    jenv, params = make_env("train", **SMALL)
    key = jax.random.key(int(seeding.np_random(3)[0].integers(0, 2**31 - 1)))
    key, k = jax.random.split(key)
    want, state = jax.jit(jenv.reset)(k, params)
    np.testing.assert_array_equal(obs, np.asarray(want))
    step = jax.jit(jenv.step)
    rng = np.random.default_rng(0)
    for _ in range(40):
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        key, k = jax.random.split(key)
        want, state, want_r, done, jinfo = step(k, state, action, params)
        np.testing.assert_allclose(obs, np.asarray(want), rtol=1e-6, atol=1e-6)
        assert reward == pytest.approx(float(want_r), rel=1e-5, abs=1e-5)
        assert (terminated or truncated) == bool(done)
        if done:
            break
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[-1] == 3 and frame.dtype == np.uint8


def test_terminated_is_success_or_collision_and_truncated_the_timeout():
    # Every episode ends at its first step: a timeout, then a cylinder on the start.
    e = gymnasium.make("navjax/train-v0", max_steps=1, **SMALL)
    e.reset(seed=0)
    _, _, terminated, truncated, info = e.step(np.zeros(2, np.float32))
    assert (terminated, truncated, info["outcome"]) == (False, True, "timeout")
    e = gymnasium.make(
        "navjax/train-v0",
        obstacle_region=[0.3, 0.31, -0.01, 0.01],
        start_clearance=0.0,
        num_boxes=0,
        num_cylinders=5,
    )
    e.reset(seed=0)
    _, _, terminated, truncated, info = e.step(np.zeros(2, np.float32))
    assert (terminated, truncated, info["outcome"]) == (True, False, "collision")


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="render_mode='ansi' must be one of"):
        navjax.gym.NavJaxEnv(render_mode="ansi")
    with pytest.raises(ValueError, match="max_stepz"):
        gymnasium.make("navjax/train-v0", max_stepz=3)
    e = gymnasium.make("navjax/train-v0", **SMALL)
    e.reset(seed=0)
    with pytest.raises(ValueError, match=r"action of shape \(3,\), expected \(2,\)"):
        e.step(np.zeros(3, np.float32))


def test_the_vector_env_is_the_jitted_batch_with_same_step_autoreset():
    from navjax.env import VecEnv

    n = 4
    venv = gymnasium.make_vec(
        "navjax/train-v0", num_envs=n, vectorization_mode="vector_entry_point", max_steps=6, **SMALL
    )
    assert venv.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    assert venv.observation_space.shape == (n, 83) and venv.action_space.shape == (n, 2)
    obs, _ = venv.reset(seed=1)
    jenv, params = make_env("train", max_steps=6, **SMALL)
    vec = VecEnv(jenv, n)
    key = jax.random.key(int(seeding.np_random(1)[0].integers(0, 2**31 - 1)))
    key, k = jax.random.split(key)
    want, state = jax.jit(vec.reset)(k, params)
    np.testing.assert_array_equal(obs, np.asarray(want))
    step = jax.jit(vec.step)
    ended = 0
    for _ in range(8):
        actions = np.full((n, 2), 0.1, np.float32)
        obs, reward, terminated, truncated, info = venv.step(actions)
        key, k = jax.random.split(key)
        # The reward schedule reads the episodes ended so far, as in navjax's trainer.
        want, state, want_r, done, jinfo = step(k, state, actions, params.replace(episode=ended))
        np.testing.assert_allclose(obs, np.asarray(want), atol=1e-6)
        assert all(venv.single_observation_space.contains(o) for o in obs)
        np.testing.assert_allclose(reward, np.asarray(want_r), rtol=1e-4, atol=1e-4)
        np.testing.assert_array_equal(terminated | truncated, np.asarray(done))
        np.testing.assert_array_equal(info["_final_obs"], np.asarray(done))
        np.testing.assert_allclose(info["final_obs"], np.asarray(jinfo["next_obs"]), atol=1e-6)
        # An episode that ended returns the next one's first observation.
        assert np.all(np.asarray(state.t)[np.asarray(done)] == 0)
        ended += int(np.sum(done))
    assert ended >= n  # every environment timed out at step 6 at the latest
    assert venv.unwrapped.episodes == ended
    with pytest.raises(ValueError, match=r"actions of shape \(2,\), expected \(4, 2\)"):
        venv.step(np.zeros(2, np.float32))
