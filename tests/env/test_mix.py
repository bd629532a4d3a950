"""Episodes drawn from a mix of scene families (`make_mixed_params`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpy_twin import NumpyNavEnv, NumpyState

import navjax
from navjax import config as config_lib
from navjax.env import make_mixed_env, make_mixed_params
from navjax.spec import resolve

DENSE = {"scenario": "train", "num_cylinders": 105, "num_boxes": 105, "min_active_fraction": 0.43}
MOVING = {"scenario": "dynamic-5", "obstacle_speed": 0.0, "obstacle_speed_max": 0.25}
EPISODES = 600


@pytest.fixture(scope="module")
def mixed():
    env, params = make_mixed_env([{**DENSE, "weight": 3}, {**MOVING, "weight": 2}])
    keys = jax.random.split(jax.random.key(0), EPISODES)
    obs, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    return env, params, obs, jax.device_get(state)


def test_families_are_drawn_by_weight(mixed):
    _, params, _, s = mixed
    np.testing.assert_allclose(params.mix.weights, [0.6, 0.4])
    moving = np.asarray(s.pos)[:, 1] == -7.0
    assert np.all(moving | np.all(np.asarray(s.pos) == 0.0, axis=1))  # one of the two starts
    # 0.4 of 600 episodes: 240, binomial sd 12.
    assert 190 < moving.sum() < 290


def test_each_family_keeps_its_own_scene(mixed):
    _, params, _, s = mixed
    assert (params.max_cylinders, params.max_boxes) == (105, 105)
    moving = np.asarray(s.pos)[:, 1] == -7.0
    goal, active = np.asarray(s.goal), np.asarray(s.obstacles.active)
    center, velocity = np.asarray(s.obstacles.center), np.asarray(s.obstacles.velocity)
    speed = np.linalg.norm(velocity, axis=-1)

    # Moving family: goal (0, 7), 15 + 15 obstacles in |y| <= 5, along x, one speed each.
    np.testing.assert_array_equal(np.unique(goal[moving], axis=0), [[0.0, 7.0]])
    np.testing.assert_array_equal(active[moving][:, :105].sum(1), 15)
    np.testing.assert_array_equal(active[moving][:, 105:].sum(1), 15)
    assert np.abs(center[moving][active[moving]][:, 1]).max() <= 5.0
    np.testing.assert_array_equal(velocity[moving][..., 1], 0.0)
    per_episode = speed[moving].max(1)
    assert per_episode.max() <= 0.25 + 1e-6 and per_episode.min() < 0.02
    assert per_episode.max() > 0.23

    # Dense family: the four training goals, uniformly; 46-105 of each kind; static.
    goals, counts = np.unique(goal[~moving], axis=0, return_counts=True)
    np.testing.assert_array_equal(goals, [[-7, 0], [0, -7], [0, 7], [7, 0]])
    assert counts.min() > 0.15 * (~moving).sum()
    cylinders = active[~moving][:, :105].sum(1)
    assert cylinders.min() >= 46 and cylinders.max() <= 105 and cylinders.max() > 95
    assert cylinders.min() < 55
    np.testing.assert_array_equal(speed[~moving], 0.0)


def test_obstacles_move_only_in_moving_episodes(mixed):
    env, params, _, s = mixed
    moving = np.asarray(s.pos)[:, 1] == -7.0
    i_static, i_moving = int(np.argmin(moving)), int(np.argmax(moving))
    step = jax.jit(env.step)
    for i, moves in ((i_static, False), (i_moving, True)):
        state = jax.tree.map(lambda x, i=i: jnp.asarray(x[i]), s)
        _, after, *_ = step(jax.random.key(0), state, jnp.zeros(2), params)
        shift = np.abs(np.asarray(after.obstacles.center) - np.asarray(state.obstacles.center))
        assert (shift.max() > 0) == moves


def test_one_family_mix_draws_exactly_its_scenario():
    env, plain = navjax.make_env("density-2")
    _, one = make_mixed_env([{"scenario": "density-2", "weight": 5}])
    key = jax.random.key(3)
    a = jax.jit(env.reset)(key, plain)
    b = jax.jit(env.reset)(key, one)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def test_numpy_twin_draws_and_steps_a_mix(mixed):
    env, params, _, s = mixed
    twin = NumpyNavEnv(params)
    rng = np.random.default_rng(0)
    starts = np.array([twin.reset(rng)[1].pos for _ in range(200)])
    moving = starts[:, 1] == -7.0
    assert 50 < moving.sum() < 110  # 0.4 of 200
    # From the JAX state of a moving episode, the twin takes the same steps.
    i = int(np.argmax(np.asarray(s.pos)[:, 1] == -7.0))
    state = jax.tree.map(lambda x: jnp.asarray(x[i]), s)
    step = jax.jit(env.step)
    for _ in range(30):
        a = rng.uniform(-1, 1, 2)
        ref_obs, *_ = twin.step(NumpyState.from_jax(state), a)
        obs, state, *_ = step(jax.random.key(0), state, jnp.asarray(a, jnp.float32), params)
        np.testing.assert_allclose(obs, ref_obs, atol=5e-5)


@pytest.mark.parametrize(
    ("families", "common", "message"),
    [
        ([], {}, "at least one family"),
        ([{"weight": 1}], {}, "mix\\[0\\]: missing 'scenario'"),
        ([{"scenario": "nowhere"}], {}, "mix\\[0\\]: unknown scenario 'nowhere'"),
        ([{"scenario": "train", "weight": 0}], {}, "weight=0 must be > 0"),
        ([{"scenario": "train", "weight": "heavy"}], {}, "must be a number"),
        ([{"scenario": "train"}, {"scenario": "dynamic-1", "dt": 0.2}], {}, "dt=0.2 differs"),
        ([{"scenario": "train", "max_steps": 9}], {"max_steps": 9}, "set both"),
        ([{"scenario": "train", "num_cylinders": -1}], {}, "mix\\[0\\]: train: num_cylinders"),
        (["train"], {}, "expected a mapping"),
    ],
)
def test_bad_mixes_name_what_is_wrong(families, common, message):
    with pytest.raises(ValueError, match=message):
        make_mixed_params(families, **common)


def test_navjax_config_trains_on_its_mix(tmp_path):
    cfg = config_lib.load("configs/navjax.yaml")
    params = resolve(cfg).params
    assert params.mix is not None and params.mix.num_families == 2
    assert params.state_space == "proposed"
    np.testing.assert_array_equal(params.mix.num_goals, [4, 1])
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "env:\n  mix:\n    - {scenario: train}\n    - {scenario: dynamic-1, weight: -2}\n"
    )
    with pytest.raises(config_lib.ConfigError, match="env.mix\\[1\\]: weight=-2 must be > 0"):
        config_lib.load(bad)
    with pytest.raises(config_lib.ConfigError, match="is set whole"):
        config_lib.load("configs/navjax.yaml", ["env.mix.1.weight=-2"])


@pytest.mark.slow
def test_auto_reset_draws_fresh_families():
    """VecEnv's auto-reset (what training runs) draws each new episode's family."""
    env, params = make_mixed_env(
        [{"scenario": "density-1", "weight": 1}, {"scenario": "dynamic-3", "weight": 1}],
        max_steps=5,
    )
    venv = navjax.VecEnv(env, 16)
    step = jax.jit(venv.step)
    obs, state = jax.jit(venv.reset)(jax.random.key(0), params)
    starts = [np.asarray(state.pos)[:, 1]]
    for i in range(4):  # every episode times out after 5 steps: 4 generations of 16
        for j in range(5):
            key = jax.random.key(100 * i + j)
            obs, state, _, done, _ = step(key, state, jnp.zeros((16, 2)), params)
        assert bool(done.all())
        starts.append(np.asarray(state.pos)[:, 1])
    starts = np.stack(starts)
    assert set(np.unique(starts)) == {-7.0, 0.0}
    assert 0.3 < np.mean(starts == -7.0) < 0.7  # 80 episodes, weights 1:1
    assert np.any(starts[0] != starts[-1])  # fresh draws, not the first families kept
