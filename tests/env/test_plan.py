"""The way planned on the seen map, ``state_space="plan"`` (`navjax.env.plan`): built
from the LiDAR alone, it leads round what has been seen and out of a cup; the carrot
of ``state_space="carrot"`` walks down it."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax.env import geodesic, observation, plan
from navjax.env.geometry import Obstacles, Scene
from navjax.env.observation import observation_bounds

P0 = 83  # the plan's entries follow the proposed state


def _scene(p, rects, start, goal, heading=0.0):
    """A scene of rectangles (cx, cy, half_width, half_length, angle) in the box slots."""
    n, m = p.max_obstacles, p.max_cylinders
    centers = np.full((n, 2), 50.0)
    size = np.full(n, 0.1)
    half = np.full(n, 0.1)
    angle = np.zeros(n)
    active = np.zeros(n, bool)
    for i, (cx, cy, w, length, a) in enumerate(rects):
        j = m + i
        centers[j], size[j], half[j], angle[j], active[j] = (cx, cy), w, length, a, True
    obstacles = Obstacles.create(
        jnp.asarray(centers, jnp.float32),
        m,
        jnp.asarray(size, jnp.float32),
        jnp.asarray(angle, jnp.float32),
        active=jnp.asarray(active),
        half_length=jnp.asarray(half, jnp.float32),
    )
    return Scene(
        jnp.asarray(start, jnp.float32),
        jnp.asarray(heading, jnp.float32),
        jnp.asarray(goal, jnp.float32),
        obstacles,
    )


# A cup open towards -y: back wall at y = 2, side walls at x = -1.5 and 1.5 from y = -1
# to 2 (boxes are 0.1 m thick; angle pi/2 lays a box's length along y).
CUP = [
    (0.0, 2.0, 0.05, 1.55, 0.0),
    (-1.5, 0.5, 0.05, 1.5, math.pi / 2),
    (1.5, 0.5, 0.05, 1.5, math.pi / 2),
]


@pytest.fixture(scope="module")
def setup():
    _, p = navjax.make_env("dead-end", state_space="plan")
    env = navjax.NavEnv()
    return env, p, jax.jit(env.reset_to), jax.jit(env.step)


def _descent(obs, yaw):
    """The world direction (rad) of the plan's way down: the read direction of least
    rise."""
    k = int(np.argmin(np.asarray(obs[P0 : P0 + plan.PLAN_DIRECTIONS])))
    return float(yaw) + k * 2 * math.pi / plan.PLAN_DIRECTIONS


def _angle_between(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def test_in_the_open_the_way_is_the_straight_line_and_leads_to_the_goal(setup):
    env, p, reset_to, step = setup
    obs, state = reset_to(_scene(p, [], (0.0, -5.0), (4.0, 5.0), heading=1.0), p)
    assert obs.shape == (p.observation_size,) == (P0 + plan.PLAN_SIZE,)
    way = float(plan._at(state.memory[..., 1], state.pos, p))
    straight = float(jnp.linalg.norm(state.goal - state.pos))
    assert straight <= way + 1e-3 and way <= straight * 1.001  # the straight line at first
    assert float(state.memory[..., 0].sum()) == 0.0  # nothing seen
    to_goal = math.atan2(10.0, 4.0)
    # The read direction of least rise is one of the two beside the goal's bearing.
    assert _angle_between(_descent(obs, state.yaw), to_goal) <= 2 * math.pi / plan.PLAN_DIRECTIONS
    assert float(obs[-1]) < 0.01  # no detour: within the grid's 2.7% of the line
    low, high = observation_bounds(p)
    for _ in range(10):
        obs, state, *_ = step(jax.random.key(0), state, jnp.array([0.0, 0.3]), p)
        assert np.all((obs >= low) & (obs <= high))
    assert np.all((np.asarray(obs[P0:]) >= 0) & (np.asarray(obs[P0:]) <= 1))


def test_the_first_83_entries_are_the_proposed_state(setup):
    _, p, reset_to, _ = setup
    _, proposed = navjax.make_env("dead-end")
    scene = _scene(p, CUP, (0.0, 0.5), (0.0, 6.0), heading=math.pi / 2)
    obs, _ = reset_to(scene, p)
    obs_p, _ = reset_to(scene, proposed)
    np.testing.assert_allclose(np.asarray(obs[:P0]), np.asarray(obs_p), rtol=0, atol=1e-6)


@pytest.fixture(scope="module")
def turned_in_a_cup(setup):
    """Inside the cup, facing its back wall, the goal beyond it, after a turn on the
    spot (v_lin = 0 at action -1) through a full circle and a little: obs, state."""
    env, p, reset_to, step = setup
    scene = _scene(p, CUP, (0.0, 0.5), (0.0, 6.0), heading=math.pi / 2)
    obs, state = reset_to(scene, p)
    for _ in range(int(2.2 * math.pi / (p.max_yaw_rate * p.dt))):
        obs, state, _, done, _ = step(jax.random.key(0), state, jnp.array([-1.0, 1.0]), p)
        assert not bool(done)
    return obs, state


def test_in_a_cup_the_way_leads_out_of_its_mouth_once_seen(setup, turned_in_a_cup):
    _, p, _, _ = setup
    obs, state = turned_in_a_cup
    seen = np.asarray(state.memory[..., 0]) > 0.5
    assert seen.sum() >= 30  # the three walls
    # The true way round the walls (privileged: all obstacles known), for comparison.
    field = geodesic.distance_field(state.obstacles, state.goal, p)
    true = float(geodesic.distance(field, state.pos, state.goal, p))
    way = float(plan._at(state.memory[..., 1], state.pos, p))
    straight = float(jnp.linalg.norm(state.goal - state.pos))
    assert true > straight + 3.0  # out of the mouth and round: a long detour
    assert way == pytest.approx(true, rel=0.1)
    # The way down points out of the mouth (-y), not at the goal (+y).
    assert _angle_between(_descent(obs, state.yaw), -math.pi / 2) <= math.pi / 4
    assert float(obs[-1]) == pytest.approx((way - straight) / plan.DETOUR_SCALE, abs=0.1)


@pytest.fixture(scope="module")
def carrot():
    return jax.jit(plan.carrot)


def test_in_the_open_the_carrot_is_3_m_down_the_line_and_the_goal_when_near(setup, carrot):
    _, p, reset_to, _ = setup
    _, state = reset_to(_scene(p, [], (0.0, -5.0), (4.0, 5.0), heading=1.0), p)
    c = np.asarray(carrot(state.memory, state.pos, state.goal, p))
    reach = plan.CARROT_STEPS * plan.PLAN_RADIUS
    assert np.linalg.norm(c - np.asarray(state.pos)) == pytest.approx(reach, rel=0.05)
    bearing = math.atan2(c[1] + 5.0, c[0])
    assert _angle_between(bearing, math.atan2(10.0, 4.0)) <= 2 * math.pi / plan.PLAN_DIRECTIONS
    _, near = reset_to(_scene(p, [], (3.0, 3.5), (4.0, 5.0)), p)
    c = np.asarray(carrot(near.memory, near.pos, near.goal, p))
    np.testing.assert_array_equal(c, np.asarray(near.goal))  # within the walk: the goal


def test_in_a_cup_the_carrot_leads_out_of_its_mouth(setup, carrot, turned_in_a_cup):
    _, p, _, _ = setup
    _, state = turned_in_a_cup
    c = np.asarray(carrot(state.memory, state.pos, state.goal, p))
    # Out past the mouth (y = -1, the goal beyond the back wall at y = 2), on the way
    # round a side wall.
    assert c[1] < -1.0 and abs(c[0]) > 1.0


def test_the_carrot_state_is_the_proposed_state_aimed_at_the_carrot(setup, carrot, turned_in_a_cup):
    _, p, _, _ = setup
    _, state = turned_in_a_cup
    observe = jax.jit(observation.observe)
    aimed = observe(state, p.replace(state_space="carrot"))
    assert aimed.shape == (P0,) == (p.replace(state_space="carrot").observation_size,)
    c = carrot(state.memory, state.pos, state.goal, p)
    proposed = p.replace(state_space="proposed")
    np.testing.assert_array_equal(
        np.asarray(aimed), np.asarray(observe(state.replace(goal=c), proposed))
    )
    at_goal = np.asarray(observe(state, proposed))
    np.testing.assert_array_equal(np.asarray(aimed)[:-2], at_goal[:-2])
    assert not np.allclose(np.asarray(aimed)[-2:], at_goal[-2:])  # the goal's two entries move


def test_a_seen_cell_is_freed_when_a_beam_passes_through_it(setup):
    _, p, _, _ = setup
    n = p.plan_cells
    update = jax.jit(plan.update)  # one program for both grids
    beams = np.full(p.num_beams, p.range_max, np.float32)  # nothing in sight now
    at = (np.zeros(2, np.float32), np.float32(0.0), np.array([0.0, 9.0], np.float32))
    seen = np.zeros((n, n, 2), np.float32)
    seen[48, 40, 0] = 1.0  # a cell 2 m ahead of the UAV at (0, 0)
    assert float(update(seen, *at, beams, p)[48, 40, 0]) == 0.0
    behind = np.zeros((n, n, 2), np.float32)
    behind[32, 40, 0] = 1.0  # 2 m behind: outside the 240 degrees
    assert float(update(behind, *at, beams, p)[32, 40, 0]) == 1.0


def test_a_window_smaller_than_the_lidar_s_range_is_refused():
    with pytest.raises(ValueError, match=r"plan_window=9 must be at least 31 cells"):
        navjax.make_env("train", state_space="plan", plan_window=9)
    with pytest.raises(ValueError, match=r"plan_sweeps=0 must be in \[1, 64\]"):
        navjax.make_env("train", state_space="plan", plan_sweeps=0)


def test_a_costly_ring_keeps_an_opening_narrower_than_it_open(setup):
    """A wall of seen cells across the whole field with an opening two cells wide
    (0.5 m, twice the collision clearance): grown by a cell it closes, and the way
    beyond it only rises, sweep by sweep, with no way to settle on; with
    ``plan_inflate_cost`` the ring only costs, and the way passes the opening, longer
    than the straight line by about that cost over the ring it crosses."""
    _, p, _, _ = setup
    n, c = p.plan_cells, 2 * p.field_half_size / p.plan_cells
    seen = np.zeros((n, n), np.float32)
    seen[:, 40] = 1.0
    seen[39:41, 40] = 0.0  # the opening: x in [-0.25, 0.25]
    goal = jnp.asarray([0.0, 5.0], jnp.float32)
    axis = -p.field_half_size + c * (np.arange(n) + 0.5)
    straight = np.hypot(axis[:, None] - 0.0, axis[None, :] - 5.0).astype(np.float32)

    @jax.jit
    def settled(params):
        return jax.lax.fori_loop(
            0, 160, lambda _, w: plan._sweeps(w, jnp.asarray(seen), goal, params), straight
        )

    below = (39, 20)  # the cell centred at (-0.125, -4.875)
    hard = np.asarray(settled(p))
    soft = np.asarray(settled(p.replace(plan_inflate_cost=2.0)))
    line = straight[below]
    assert hard[below] > line + 20.0  # still rising after 160 sweeps
    assert line < soft[below] <= 1.03 * line + 2.0 * 4 * c  # at most 4 ring cells crossed
    # Off the wall both keep the way round what is seen; the ring's cost keeps it off.
    assert soft[39, 41] > soft[39, 43] + 2 * c
