"""The map-like memory of ``state_space="memory"`` (`navjax.env.memory`): hits and
visits in a grid of the field, read around the UAV as it turns and moves."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax.classical import bug
from navjax.env import memory
from navjax.env.geometry import Obstacles, Scene
from navjax.env.observation import observation_bounds
from navjax.evaluation import suites
from navjax.evaluation.rollouts import run_scenes

R = len(memory.MEMORY_RADII)
HALF = memory.MEMORY_SIZE // 2


def _one_cylinder(p, center):
    """A scene: the UAV at (0.25, 0.25), the middle of a cell, heading +x, the goal at
    (0, 7), one cylinder of 0.15 m radius."""
    n, m = p.max_obstacles, p.max_cylinders
    centers = jnp.full((n, 2), 50.0).at[0].set(jnp.asarray(center))
    active = jnp.zeros(n, bool).at[0].set(True)
    obstacles = Obstacles.create(centers, m, jnp.full(n, 0.15), jnp.zeros(n), active=active)
    return Scene(jnp.full(2, 0.25), jnp.zeros(()), jnp.array([0.0, 7.0]), obstacles)


@pytest.fixture(scope="module")
def setup():
    _, p = navjax.make_env("density-3", state_space="memory")
    env = navjax.NavEnv()
    return env, p, jax.jit(env.reset_to), jax.jit(env.step)


def _hit(obs, direction, radius):
    return float(obs[83 + direction * R + radius])


def test_the_observation_is_the_proposed_state_then_the_memory(setup):
    env, p, reset_to, step = setup
    _, proposed = navjax.make_env("density-3")
    scene = _one_cylinder(p, (3.4, 0.25))
    obs, state = reset_to(scene, p)
    obs_p, _ = reset_to(scene, proposed)
    assert obs.shape == (p.observation_size,) == (83 + memory.MEMORY_SIZE,)
    # Up to float rounding (two programs; XLA rounds the last bit by the program).
    np.testing.assert_allclose(np.asarray(obs[:83]), np.asarray(obs_p), rtol=0, atol=1e-6)
    low, high = observation_bounds(p)
    for _ in range(20):
        obs, state, *_ = step(jax.random.key(0), state, jnp.array([1.0, 0.5]), p)
        assert np.all((obs >= low) & (obs <= high))
    assert np.all((obs[83:] >= 0) & (obs[83:] <= 1))


def test_a_hit_ahead_is_remembered_behind_after_a_turn(setup):
    env, p, reset_to, step = setup
    # The centre beam ends 3 m ahead on the cylinder: read point "ahead, 3 m".
    obs, state = reset_to(_one_cylinder(p, (3.4, 0.25)), p)
    assert _hit(obs, 0, 1) == 1.0
    assert _hit(obs, memory.MEMORY_DIRECTIONS // 2, 1) == 0.0  # nothing behind yet
    # Turn on the spot (v_lin = 0 at action -1) until the cylinder is behind.
    turns = int(round(np.pi / (p.max_yaw_rate * p.dt)))
    for _ in range(turns):
        obs, state, *_ = step(jax.random.key(0), state, jnp.array([-1.0, 1.0]), p)
    assert abs(abs(float(state.yaw)) - np.pi) < 0.15
    # Out of the LiDAR's 240 degrees for the last 10 steps: remembered, faded a little.
    assert np.all(np.asarray(state.beam_distances) == np.float32(p.range_max))
    behind = _hit(obs, memory.MEMORY_DIRECTIONS // 2, 1)
    assert p.memory_decay**turns <= behind < 1.0
    assert _hit(obs, 0, 1) == 0.0
    # The UAV's own cell was visited every step, at no read point; out of the field
    # reads as a hit (the 5 m ring ahead of a UAV at x = 9.5 lies beyond the edge).
    assert float(state.memory[20, 20, 1]) > 0.5
    far = _one_cylinder(p, (3.4, 0.25)).replace(start=jnp.array([9.5, 0.0]))
    obs, _ = reset_to(far, p)
    assert _hit(obs, 0, 2) == 1.0 and float(obs[83 + HALF]) == 0.0


def test_decay_fades_old_hits_and_visits(setup):
    _, p, reset_to, _ = setup
    p = p.replace(memory_decay=0.5)
    _, state = reset_to(_one_cylinder(p, (3.4, 0.25)), p)
    grid = state.memory
    assert float(grid[26, 20, 0]) == 1.0  # the hit at (3.25, 0.25): cell (26, 20) of 0.5 m
    assert float(grid[20, 20, 1]) == pytest.approx(memory.VISIT_GAIN)
    nothing = jnp.full(p.num_beams, p.range_max)
    update = jax.jit(memory.update)
    for _ in range(3):  # three steps far away, seeing nothing
        grid = update(grid, jnp.array([-8.0, -8.0]), jnp.zeros(()), nothing, p)
    assert float(grid[26, 20, 0]) == pytest.approx(0.125)
    assert float(grid[20, 20, 1]) == pytest.approx(memory.VISIT_GAIN / 8)
    assert float(grid[4, 4, 1]) == pytest.approx(memory.VISIT_GAIN * (1 + 0.5 + 0.25))
    assert float(grid[..., 0].sum()) == pytest.approx(0.125)  # no new hit was marked


def test_memory_starts_anew_with_each_episode():
    _, p = navjax.make_env("density-3", state_space="memory", max_steps=20)
    vec = navjax.VecEnv(navjax.NavEnv(), 4)
    obs, state = jax.jit(vec.reset)(jax.random.key(0), p)
    step = jax.jit(vec.step)
    first = None
    for i in range(20):
        obs, state, _, done, _ = step(jax.random.key(i), state, jnp.ones((4, 2)), p)
        if bool(done.any()):
            first = int(np.argmax(np.asarray(done)))
            break
    assert first is not None  # every episode ends by its 20th step
    visits = float(state.env(first).memory[..., 1].sum())
    assert visits == pytest.approx(memory.VISIT_GAIN)  # the new episode's start alone


def test_distbug_flies_the_same_with_or_without_the_memory():
    suite = suites.draw("wall", seed=3, episodes=4, max_steps=300)
    env = navjax.NavEnv()
    plain = run_scenes(bug(suite.params), env, suite.params, suite.scenes)
    p = suite.params_for("memory")
    with_memory = run_scenes(bug(p), env, p, suite.scenes)
    np.testing.assert_array_equal(plain["outcome"], with_memory["outcome"])
    np.testing.assert_allclose(plain["path_length"], with_memory["path_length"], atol=1e-4)


def test_bad_numbers_are_named():
    with pytest.raises(ValueError, match="memory_decay=1.5 must be in"):
        navjax.make_env("train", state_space="memory", memory_decay=1.5)
    with pytest.raises(ValueError, match="memory_cells=1 must be in"):
        navjax.make_env("train", state_space="memory", memory_cells=1)
