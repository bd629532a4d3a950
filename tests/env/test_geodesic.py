"""The geodesic distance reward (`navjax.env.geodesic`): the way around the static
obstacles, potential-based, never in the observation."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax.env import geodesic, layouts


@pytest.fixture(scope="module")
def wall():
    env, p = navjax.make_env("wall", reward_distance="geodesic")
    obs, state = jax.jit(env.reset)(jax.random.key(3), p)
    return env, p, obs, state


def _opening(state) -> float:
    """x of the wall's opening: between its two pieces (across the path, along x)."""
    ob = state.obstacles
    pieces = slice(-layouts.LAYOUT_SLOTS, -layouts.LAYOUT_SLOTS + 2)
    c, w = np.asarray(ob.center[pieces]), np.asarray(ob.size[pieces])
    ends = sorted([(x - h, x + h) for (x, _), h in zip(c, w, strict=True)])
    return (ends[0][1] + ends[1][0]) / 2


def test_the_way_goes_through_the_opening(wall):
    _, p, _, state = wall
    x = _opening(state)
    through = 2 * math.hypot(x, 7.0) - float(p.goal_radius)
    d = float(geodesic.distance(state.geo, state.pos, state.goal, p))
    assert through - 0.1 <= d <= 1.09 * through  # an 8-connected grid errs long, < 8.3%


def test_an_open_field_is_the_straight_line_within_the_grid():
    env, p = navjax.make_env("wall", reward_distance="geodesic", num_boxes=0, layout="none")
    _, state = env.reset(jax.random.key(0), p)
    for pos in ([0.0, -7.0], [3.0, 2.0], [-6.0, 6.5]):
        pos = jnp.asarray(pos)
        straight = float(jnp.linalg.norm(state.goal - pos))
        d = float(geodesic.distance(state.geo, pos, state.goal, p))
        assert straight - 0.2 <= d <= 1.09 * straight + 0.2


@pytest.mark.slow
def test_movers_are_left_out_and_a_closed_way_falls_back_to_the_line():
    env, p = navjax.make_env("wall-movers", reward_distance="geodesic")
    _, state = env.reset(jax.random.key(1), p)
    still = state.obstacles.replace(active=state.obstacles.active.at[:30].set(False))
    a = geodesic.distance_field(state.obstacles, state.goal, p)
    b = geodesic.distance_field(still, state.goal, p)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    first = state.obstacles.size.shape[0] - layouts.LAYOUT_SLOTS
    shut = state.obstacles.replace(size=state.obstacles.size.at[first : first + 2].set(20.0))
    field = geodesic.distance_field(shut, state.goal, p)
    d = float(geodesic.distance(field, state.pos, state.goal, p))
    assert d == pytest.approx(float(jnp.linalg.norm(state.goal - state.pos)))


def test_the_distance_reward_is_potential_based(wall):
    env, p, obs, state = wall
    step = jax.jit(lambda s, a: env.step(jax.random.key(0), s, a, p))
    start = float(geodesic.distance(state.geo, state.pos, state.goal, p))
    paid = 0.0
    for k in range(30):
        obs, state, _, _, info = step(state, jnp.array([1.0, 0.3 if k < 10 else -0.2]))
        paid += float(info["r_dis"])
    eps1 = 200.0  # the dynamic schedule's eps1 at episode 0
    now = float(geodesic.distance(state.geo, state.pos, state.goal, p))
    assert paid == pytest.approx(eps1 * (start - now), rel=1e-4)


def test_the_observation_and_the_default_are_untouched(wall):
    env, p, obs, state = wall
    plain = p.replace(reward_distance="euclidean")
    # Up to float rounding: XLA rounds the last bit by the program around an operation
    # (here the compiled reset against operations one by one).
    want = np.asarray(env.observation(state, plain))
    np.testing.assert_allclose(np.asarray(obs), want, rtol=0, atol=1e-6)
    _, default = navjax.make_env("wall")
    assert env.reset(jax.random.key(3), default)[1].geo is None
