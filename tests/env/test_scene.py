"""Scene generation, exact surface distances and obstacle motion."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import navjax
from navjax.env import geometry, scene
from navjax.env.params import required_placement_rounds


@pytest.fixture(scope="module")
def train_scenes():
    env, params = navjax.make_env("train")
    keys = jax.random.split(jax.random.key(1), 512)
    _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    return params, states


def test_layout_and_counts(train_scenes):
    params, states = train_scenes
    o = states.obstacles
    assert o.center.shape == (512, 150, 2)
    assert (o.cylinder_slots, o.box_slots) == (75, 75)
    assert np.all(np.asarray(o.kind[:75]) == 0) and np.all(np.asarray(o.kind[75:]) == 1)
    np.testing.assert_allclose(o.size[:, :75], 0.15)
    np.testing.assert_allclose(o.size[:, 75:], 0.1)
    assert int(states.misplaced.sum()) == 0
    assert np.all(np.asarray(o.active))
    angles = np.asarray(o.angle[:, 75:])
    assert angles.min() >= 0 and angles.max() < math.pi / 2
    assert np.all(np.asarray(o.angle[:, :75]) == 0)
    np.testing.assert_allclose(o.axis[..., 0], np.cos(o.angle), atol=1e-6)


def test_placement_respects_clearances(train_scenes):
    params, states = train_scenes
    dist = jax.vmap(geometry.surface_distance)
    start = dist(jnp.zeros((512, 2)), states.obstacles)
    goal = dist(states.goal, states.obstacles)
    assert float(start.min()) >= 1.0 - 1e-6
    assert float(goal.min()) >= 0.8 - 1e-6


def test_placement_is_uniform(train_scenes):
    _, states = train_scenes
    c = np.asarray(states.obstacles.center).reshape(-1, 2)
    assert np.all(np.abs(c) <= 10)
    # Quadrant counts of 76,800 centres: within 2% of a quarter each.
    quadrants = np.histogram2d(c[:, 0], c[:, 1], bins=2, range=[[-10, 10], [-10, 10]])[0]
    np.testing.assert_allclose(quadrants / len(c), 0.25, atol=0.005)


def test_goals_drawn_from_the_four(train_scenes):
    _, states = train_scenes
    goals = {tuple(g) for g in np.round(np.asarray(states.goal), 3).tolist()}
    assert goals == {(0.0, 7.0), (0.0, -7.0), (7.0, 0.0), (-7.0, 0.0)}


def test_rounds_and_infeasible_clearances():
    _, params = navjax.make_env("train")
    assert params.placement_rounds == required_placement_rounds(params) >= 2
    assert 0.0175**params.placement_rounds < 1e-6
    with pytest.raises(ValueError, match="no valid place"):
        navjax.make_env("train", start_clearance=40.0)
    with pytest.raises(ValueError, match="rejection rounds"):
        navjax.make_env("train", start_clearance=10.5)
    with pytest.raises(ValueError, match="placement_rounds=1 is below"):
        navjax.make_env("train", placement_rounds=1)


def test_a_tight_scene_counts_misplaced_obstacles():
    # One round only and a start clearance covering a big share of the field: some
    # obstacles cannot be placed; they are deactivated and counted, never left inside.
    env, params = navjax.make_env("train", placement_failure_rate=0.5, start_clearance=6.0)
    assert params.placement_rounds == 1
    _, s = jax.jit(env.reset)(jax.random.key(0), params)
    active = np.asarray(s.obstacles.active)
    assert int(s.misplaced) == int((~active).sum()) > 0
    d = np.asarray(geometry.surface_distance(jnp.zeros(2), s.obstacles))
    assert d[active].min() >= 6.0 - 1e-5


def test_surface_distance_exact():
    o = geometry.Obstacles.create(
        jnp.array([[0.0, 0.0], [3.0, 0.0]]), [0, 1], [0.5, 0.5], [0.0, math.pi / 4]
    )
    d = geometry.surface_distance(jnp.array([1.0, 0.0]), o)
    assert float(d[0]) == pytest.approx(0.5)
    assert float(d[1]) == pytest.approx(2.0 - 0.5 * math.sqrt(2), abs=1e-6)  # to a corner
    d_in = geometry.surface_distance(jnp.array([3.1, 0.0]), o)
    assert float(d_in[1]) < 0  # inside the box


def test_derived_fields_cannot_fall_out_of_step():
    o = geometry.Obstacles.create(jnp.zeros((3, 2)), [0, 1, 1], [0.1, 0.2, 0.2], [0.0, 0.3, 0.6])
    np.testing.assert_array_equal(o.kind, [0, 1, 1])
    turned = o.replace(angle=jnp.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(turned.axis[:, 0], np.cos([0.0, 1.0, 2.0]), rtol=1e-6)
    np.testing.assert_allclose(turned.axis[:, 1], np.sin([0.0, 1.0, 2.0]), rtol=1e-6)
    with pytest.raises(TypeError, match="derives from angle"):
        o.replace(axis=jnp.zeros((3, 2)))
    with pytest.raises(TypeError, match="slot layout"):
        o.replace(cylinder_slots=2)
    with pytest.raises(ValueError, match="0 \\(cylinder\\) then 1 \\(box\\)"):
        geometry.Obstacles.create(jnp.zeros((3, 2)), [1, 0, 1], [0.1] * 3, [0.0] * 3)
    assert geometry.Obstacles.create(jnp.zeros((3, 2)), 2, [0.1] * 3, [0.0] * 3).box_slots == 1


def test_dynamic_scene_motion():
    env, params = navjax.make_env("dynamic-3")
    _, s = jax.jit(env.reset)(jax.random.key(2), params)
    v = np.asarray(s.obstacles.velocity)
    np.testing.assert_allclose(np.abs(v[:, 0]), 0.1, atol=1e-6)
    np.testing.assert_allclose(v[:, 1], 0.0)
    c = np.asarray(s.obstacles.center)
    assert np.abs(c[:, 1]).max() <= 5.0
    np.testing.assert_allclose(s.pos, [0, -7])
    np.testing.assert_allclose(s.goal, [0, 7])


def test_reflection_at_edges():
    o = geometry.Obstacles.create(
        jnp.array([[9.99, 0.0], [-9.98, 9.99]]),
        [0, 0],
        [0.15, 0.15],
        [0.0, 0.0],
        velocity=jnp.array([[0.2, 0.0], [-0.3, 0.2]]),
    )
    o2 = scene.advance(o, 0.1, 10.0)
    np.testing.assert_allclose(o2.center, [[9.99, 0.0], [-9.99, 9.99]], atol=1e-5)
    np.testing.assert_allclose(o2.velocity, [[-0.2, 0.0], [0.3, -0.2]])


ADVANCE = jax.jit(lambda o, n: jax.lax.fori_loop(0, n, lambda _, o: scene.advance(o, 0.1, 10.0), o))


@given(
    speed=st.floats(0.0, 5.0),
    steps=st.integers(1, 400),
    seed=st.integers(0, 2**31 - 1),
)
def test_obstacles_never_leave_the_field(speed, steps, seed):
    rng = np.random.default_rng(seed)
    heading = rng.uniform(-math.pi, math.pi, 32)
    o = geometry.Obstacles.create(
        jnp.asarray(rng.uniform(-10, 10, (32, 2)), jnp.float32),
        np.zeros(32, int),
        np.full(32, 0.15),
        np.zeros(32),
        velocity=jnp.asarray(speed * np.stack([np.cos(heading), np.sin(heading)], -1), jnp.float32),
    )
    out = ADVANCE(o, steps)
    c = np.asarray(out.center)
    assert np.all(np.abs(c) <= 10.0)
    # Speeds are kept, only directions flip.
    np.testing.assert_allclose(np.abs(out.velocity), np.abs(o.velocity), rtol=1e-6)


def test_per_episode_counts_and_speeds():
    env, params = navjax.make_env(
        "train",
        min_active_fraction=0.5,
        obstacle_speed=0.05,
        obstacle_speed_max=0.2,
        obstacle_direction="any",
    )
    keys = jax.random.split(jax.random.key(4), 400)
    _, s = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    active = np.asarray(s.obstacles.active)
    cylinders, boxes = active[:, :75].sum(1), active[:, 75:].sum(1)
    assert cylinders.min() == 38 and cylinders.max() == 75  # ceil(0.5 * 75) .. 75
    assert boxes.min() >= 38 and boxes.max() == 75
    assert len(np.unique(cylinders)) > 30
    speed = np.linalg.norm(np.asarray(s.obstacles.velocity), axis=-1)
    per_episode = speed.max(1)
    np.testing.assert_allclose(speed.min(1), per_episode, rtol=1e-5)  # one speed per episode
    assert per_episode.min() >= 0.05 - 1e-6 and per_episode.max() <= 0.2 + 1e-6
    assert per_episode.std() > 0.03
    with pytest.raises(ValueError, match="min_active_fraction"):
        navjax.make_env("train", min_active_fraction=1.5)


def test_defaults_draw_every_obstacle_at_the_set_speed():
    env, params = navjax.make_env("dynamic-2")
    _, s = jax.jit(env.reset)(jax.random.key(0), params)
    assert bool(s.obstacles.active.all())
    np.testing.assert_allclose(np.abs(s.obstacles.velocity[:, 0]), 0.05, rtol=1e-6)
