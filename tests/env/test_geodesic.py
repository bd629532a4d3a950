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

# Compiled once each: called op by op, the field's search compiles some 600 programs.
distance = jax.jit(geodesic.distance)
distance_field = jax.jit(geodesic.distance_field)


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
    d = float(distance(state.geo, state.pos, state.goal, p))
    assert through - 0.1 <= d <= 1.09 * through  # an 8-connected grid errs long, < 8.3%


def test_an_open_field_is_the_straight_line_within_the_grid():
    env, p = navjax.make_env("wall", reward_distance="geodesic", num_boxes=0, layout="none")
    _, state = jax.jit(env.reset)(jax.random.key(0), p)
    for pos in ([0.0, -7.0], [3.0, 2.0], [-6.0, 6.5]):
        pos = jnp.asarray(pos)
        straight = float(jnp.linalg.norm(state.goal - pos))
        d = float(distance(state.geo, pos, state.goal, p))
        assert straight - 0.2 <= d <= 1.09 * straight + 0.2


@pytest.mark.slow
def test_movers_are_left_out_and_a_closed_way_falls_back_to_the_line():
    env, p = navjax.make_env("wall-movers", reward_distance="geodesic")
    _, state = jax.jit(env.reset)(jax.random.key(1), p)
    still = state.obstacles.replace(active=state.obstacles.active.at[:30].set(False))
    a = distance_field(state.obstacles, state.goal, p)
    b = distance_field(still, state.goal, p)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    first = state.obstacles.size.shape[0] - layouts.LAYOUT_SLOTS
    shut = state.obstacles.replace(size=state.obstacles.size.at[first : first + 2].set(20.0))
    field = distance_field(shut, state.goal, p)
    d = float(distance(field, state.pos, state.goal, p))
    assert d == pytest.approx(float(jnp.linalg.norm(state.goal - state.pos)))


def test_the_distance_reward_is_potential_based(wall):
    env, p, obs, state = wall
    step = jax.jit(lambda s, a: env.step(jax.random.key(0), s, a, p))
    start = float(distance(state.geo, state.pos, state.goal, p))
    paid = 0.0
    for k in range(30):
        obs, state, _, _, info = step(state, jnp.array([1.0, 0.3 if k < 10 else -0.2]))
        paid += float(info["r_dis"])
    eps1 = 200.0  # the dynamic schedule's eps1 at episode 0
    now = float(distance(state.geo, state.pos, state.goal, p))
    assert paid == pytest.approx(eps1 * (start - now), rel=1e-4)


def test_the_observation_and_the_default_are_untouched(wall):
    env, p, obs, state = wall
    plain = p.replace(reward_distance="euclidean")
    # Up to float rounding: XLA rounds the last bit by the program around an operation
    # (here the reset's program against the observation's own).
    want = np.asarray(jax.jit(env.observation)(state, plain))
    np.testing.assert_allclose(np.asarray(obs), want, rtol=0, atol=1e-6)
    _, default = navjax.make_env("wall")
    assert jax.jit(env.reset)(jax.random.key(3), default)[1].geo is None


def _descent(field, p, pos) -> np.ndarray:
    """The cells' centres down the field from ``pos``, the steepest neighbour each step."""
    f, n = np.asarray(field), field.shape[0]
    c, h = float(geodesic.cell(p)), float(p.field_half_size)
    i, j = int((pos[1] + h) // c), int((pos[0] + h) // c)
    path = [(i, j)]
    while True:
        _, a, b = min(
            (f[a, b], a, b)
            for a in range(max(i - 1, 0), min(i + 2, n))
            for b in range(max(j - 1, 0), min(j + 2, n))
        )
        if f[a, b] >= f[i, j]:
            return np.array([[-h + c * (x + 0.5), -h + c * (y + 0.5)] for y, x in path])
        i, j = a, b
        path.append((i, j))


@pytest.mark.parametrize("opening", [2.0, 0.8])
def test_a_margin_keeps_the_way_off_the_edges_and_still_through_a_narrow_opening(opening):
    """Down the plain field the way brushes the opening's edge (least clearance below
    0.4 m); with a margin of 0.45 m beyond the 0.25 m collision clearance it keeps about
    0.7 m where the 2 m opening allows, and an opening of 0.8 m, narrower than the
    margin's band, still lets it through, along its middle."""
    from navjax.env.geometry import clearance

    least = {}
    for margin in (0.0, 0.45):
        env, p = navjax.make_env(
            "wall", reward_distance="geodesic", geodesic_margin=margin, layout_opening=opening
        )
        _, state = jax.jit(env.reset)(jax.random.key(3), p)
        path = _descent(state.geo, p, np.asarray(state.pos))
        assert np.linalg.norm(path[-1] - np.asarray(state.goal)) < 0.5  # it reaches the goal
        gaps = jax.vmap(lambda q, s=state: clearance(q, s.obstacles))(jnp.asarray(path))
        least[margin] = float(jnp.min(gaps))
    assert least[0.0] < 0.4
    if opening == 2.0:
        assert least[0.45] > 0.65
    else:
        assert least[0.45] > least[0.0] and least[0.45] > opening / 2 - 0.1


def test_a_negative_margin_is_refused_in_one_line():
    with pytest.raises(ValueError, match="geodesic_margin=-0.1 must be >= 0"):
        navjax.make_env("wall", reward_distance="geodesic", geodesic_margin=-0.1)
