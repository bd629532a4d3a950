"""The structured layouts (`navjax.env.layouts`): drawn in JAX, as documented, a path
always there, bad numbers refused in one line, and the LiDAR exact on rectangles."""

from __future__ import annotations

import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpy_twin import NumpyNavEnv, NumpyState

from navjax.env import layouts, make_mixed_env, make_params, scene
from navjax.env.geometry import Obstacles
from navjax.env.lidar import sense
from navjax.evaluation import feasibility as F
from navjax.evaluation import suites

SHAPES = ("wall", "shelves", "corridor", "rooms", "cup", "dead-end")


@pytest.fixture(scope="module")
def drawn():
    names = [*SHAPES, "shelves-clutter", "rooms-clutter", "corridor-clutter", "wall-movers"]
    return {name: suites.draw(name, seed=5, episodes=12) for name in names}


def _layout(suite, i):
    """Episode i's active layout rectangles: centre, half length, half width, angle.
    A wall across the path has its axis along the path: its length runs across."""
    ob = suite.scenes.obstacles
    slots = slice(ob.center.shape[1] - layouts.LAYOUT_SLOTS, None)
    on = np.asarray(ob.active[i, slots])
    pick = lambda x: np.asarray(x[i, slots])[on]  # noqa: E731
    return pick(ob.center), pick(ob.half_length), pick(ob.size), pick(ob.angle)


@pytest.mark.parametrize(
    "name,count", [("wall", 2), ("shelves", 6), ("corridor", 6), ("rooms", 10), ("cup", 3)]
)
def test_each_layout_has_its_rectangles(drawn, name, count):
    suite = drawn[name]
    for i in range(len(suite)):
        centre, length, width, _ = _layout(suite, i)
        assert len(centre) == count
        assert np.all(np.minimum(length, width) == pytest.approx(0.1))  # 0.2 m thick walls


def test_the_wall_crosses_the_path_with_one_opening_that_moves(drawn):
    suite = drawn["wall"]
    p = suite.params
    openings = []
    for i in range(len(suite)):
        centre, _, across, angle = _layout(suite, i)
        assert np.allclose(centre[:, 1], 0.0, atol=1e-5) and np.allclose(
            np.cos(angle), 0, atol=1e-6
        )
        # Along the wall (x, across the path's axis y): the two pieces' inner ends.
        ends = sorted([(c[0] - h, c[0] + h) for c, h in zip(centre, across, strict=True)])
        gap = ends[1][0] - ends[0][1]
        assert gap == pytest.approx(float(p.layout_opening), abs=1e-4)
        openings.append((ends[1][0] + ends[0][1]) / 2)
    assert np.ptp(openings) > 4.0 and np.max(np.abs(openings)) <= 7.0 + 1e-4


def test_shelves_rows_are_spaced_and_clutter_keeps_out_of_their_openings(drawn):
    suite = drawn["shelves-clutter"]
    ob, p = suite.scenes.obstacles, suite.params
    clutter = slice(0, ob.center.shape[1] - layouts.LAYOUT_SLOTS)
    for i in range(len(suite)):
        centre, _, across, _ = _layout(suite, i)
        assert sorted(set(np.round(centre[:, 1], 4))) == pytest.approx([-3.0, 0.0, 3.0])
        for y in (-3.0, 0.0, 3.0):
            row = sorted((c[0] - h, c[0] + h) for c, h in zip(centre, across, strict=True)
                         if abs(c[1] - y) < 1e-3)  # fmt: skip
            hole = np.array([(row[0][1] + row[1][0]) / 2, y])
            on = np.asarray(ob.active[i, clutter])
            near = np.linalg.norm(np.asarray(ob.center[i, clutter])[on] - hole, axis=1)
            assert np.all(near - 0.15 >= float(p.layout_opening) / 2 - 0.1 * math.sqrt(2) - 1e-4)


def test_rooms_enclose_start_and_goal_with_one_door_each(drawn):
    suite = drawn["rooms"]
    for i in range(len(suite)):
        centre, *_ = _layout(suite, i)
        for point in (np.asarray(suite.scenes.start[i]), np.asarray(suite.scenes.goal[i])):
            near = np.linalg.norm(centre - point, axis=1) < 3.2
            assert near.sum() == 5  # three walls and the door wall's two pieces


def test_movers_never_move_the_layout(drawn):
    ob = drawn["wall-movers"].scenes.obstacles
    lay = np.asarray(ob.velocity[:, -layouts.LAYOUT_SLOTS :])
    assert np.all(lay == 0) and np.any(np.asarray(ob.velocity[:, :30]) != 0)
    # Nor does their motion: the wall's pieces run past the field's edge, so their
    # centres lie outside it, and a piece at rest must not be mirrored into the field
    # (onto the opening) as a mover that crossed the edge is.
    assert np.any(np.abs(np.asarray(ob.center[:, -layouts.LAYOUT_SLOTS :])) > 10.0)
    later = jax.jit(
        lambda o: jax.lax.fori_loop(0, 100, lambda _, o: scene.advance(o, 0.1, 10.0), o)
    )(ob)
    slots = slice(-layouts.LAYOUT_SLOTS, None)
    np.testing.assert_array_equal(later.center[:, slots], ob.center[:, slots])
    moved = np.asarray(later.center[:, :30]) - np.asarray(ob.center[:, :30])
    assert np.all(np.linalg.norm(moved, axis=-1) > 0)  # every mover has moved


@pytest.mark.slow
def test_a_path_always_exists(drawn):
    for name, suite in drawn.items():
        if name.endswith("-movers"):
            continue
        bound = F.feasibility(suite.scenes, suite.params)
        assert bound.possible.all(), name
        assert np.all(bound.shortest >= bound.straight - 0.1), name


def test_a_cup_is_a_trap_and_a_closed_wall_has_no_path(drawn):
    cup = F.feasibility(drawn["dead-end"].scenes, drawn["dead-end"].params)
    assert np.all(cup.shortest > cup.straight + 0.5)  # the way round the dead end
    closed = suites.draw("wall", seed=3, episodes=6, layout_opening=0.52, layout_spread=0.0)
    narrow = closed.params.replace(collision_clearance=0.32)
    assert not F.feasibility(closed.scenes, narrow).possible.any()


@pytest.mark.parametrize(
    "scenario,overrides,message",
    [
        ("wall", {"layout_opening": 0.4}, "layout_opening=0.4 must exceed twice the collision"),
        ("shelves", {"layout_count": 5}, "layout_count=5 must be in [1, 4]"),
        ("shelves", {"layout_spacing": 6.0}, "the rows reach"),
        ("shelves", {"layout_spacing": 0.6, "layout_count": 2}, "leaves no room between"),
        ("wall", {"layout_spread": 9.5}, "puts an opening outside the field"),
        ("corridor", {"layout_opening": 3.0}, "layout_spacing=3.0 must exceed layout_opening"),
        ("corridor", {"layout_count": 6, "goals": [[0.0, -1.0]]}, "leave no room between"),
        ("rooms", {"layout_spacing": 1.5}, "too small a room"),
        ("cup", {"layout_depth": 6.0}, "the cup reaches within"),
        ("wall", {"layout": "maze"}, "layout='maze' must be one of"),
        ("wall", {"layout_tilt": 2.0}, "layout_tilt=2.0 must be in [0, pi/2)"),
        ("wall", {"layout_slots": 4}, "layout_slots=4 is derived from the layout (10 here)"),
    ],
)
def test_bad_layouts_are_named(scenario, overrides, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        make_params(scenario, **overrides)


def test_layouts_mix_with_random_families_in_one_program():
    env, params = make_mixed_env(
        [{"scenario": "train"}, {"scenario": "shelves-clutter"}, {"scenario": "dynamic-3"}]
    )
    assert params.layout_slots == layouts.LAYOUT_SLOTS
    keys = jax.random.split(jax.random.key(0), 64)
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    lay = np.asarray(state.obstacles.active[:, -layouts.LAYOUT_SLOTS :]).sum(1)
    assert set(lay.tolist()) == {0, 6}  # no layout, or the three rows of shelves


def test_a_tilted_layout_turns_about_its_anchor():
    suite = suites.draw("wall", seed=1, episodes=16, layout_tilt=0.5)
    angles = [np.unique(np.round(_layout(suite, i)[3], 5)) for i in range(len(suite))]
    assert all(len(a) == 1 for a in angles)
    turn = np.array([a[0] for a in angles]) - math.pi / 2
    assert np.all(np.abs(turn) <= 0.5 + 1e-5) and np.ptp(turn) > 0.3


def test_lidar_and_clearance_are_exact_on_rectangles():
    rng = np.random.default_rng(0)
    n = 12
    center = rng.uniform(-3, 3, (n, 2)).astype(np.float32)
    width = rng.uniform(0.05, 0.3, n).astype(np.float32)
    length = rng.uniform(0.05, 2.0, n).astype(np.float32)
    angle = rng.uniform(0, math.pi, n).astype(np.float32)
    ob = Obstacles.create(jnp.asarray(center), 0, width, angle, half_length=length)
    p = make_params("train", num_cylinders=0, num_boxes=n)
    twin = NumpyNavEnv(p)
    scan = jax.jit(lambda pos, yaw: sense(pos, yaw, ob, p))
    f64 = lambda x: np.asarray(x, np.float64)  # noqa: E731
    state = NumpyState(
        pos=np.zeros(2), yaw=0.0, goal=np.zeros(2), t=0, center=f64(center),
        kind=np.ones(n, int), size=f64(width), angle=f64(angle), velocity=np.zeros((n, 2)),
        active=np.ones(n, bool), half_length=f64(length),
    )  # fmt: skip
    checked = 0
    for _ in range(40):
        pos, yaw = rng.uniform(-4, 4, 2), rng.uniform(-math.pi, math.pi)
        beams, gap = scan(jnp.asarray(pos, jnp.float32), jnp.float32(yaw))
        want = twin.lidar(pos, yaw, state)
        np.testing.assert_allclose(np.asarray(beams), want, atol=2e-5)
        assert float(gap) == pytest.approx(twin.clearance(pos, state), abs=2e-5)
        checked += int(np.sum(want < p.range_max))
    assert checked > 100  # many beams hit a rectangle
