"""The wall families (``wall``, ``wall-clutter``): a wall of boxes across the field with
one opening, drawn in JAX; a path through it always exists, a closed wall has none."""

from __future__ import annotations

import re
from pathlib import Path

import jax
import numpy as np
import pytest

import navjax
from navjax.env import make_params
from navjax.evaluate import eval_key, evaluate
from navjax.evaluation import feasibility as F
from navjax.evaluation import suites

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def drawn():
    return {name: suites.draw(name, seed=3, episodes=40) for name in ("wall", "wall-clutter")}


def _wall(suite, i):
    """Episode i's wall boxes: (x centres of the active ones, their y, angles)."""
    ob = suite.scenes.obstacles
    c, n = int(ob.cylinder_slots), suite.params.wall_slots
    slots = slice(c, c + n)
    on = np.asarray(ob.active[i, slots])
    return np.asarray(ob.center[i, slots])[on], np.asarray(ob.angle[i, slots])[on]


@pytest.mark.parametrize("name", ["wall", "wall-clutter"])
def test_the_wall_spans_the_field_with_one_opening(drawn, name):
    suite = drawn[name]
    p = suite.params
    b, h, w = float(p.box_half_size), float(p.field_half_size), float(p.wall_opening)
    openings = []
    for i in range(len(suite)):
        centres, angles = _wall(suite, i)
        assert np.all(centres[:, 1] == np.float32(p.wall_y)) and np.all(angles == 0)
        xs = np.sort(centres[:, 0])
        steps = np.diff(xs)
        assert np.sum(steps > 2 * b + 1e-4) == 1  # boxes side by side but for one gap
        gap = int(np.argmax(steps))
        surfaces = (xs[gap] + b, xs[gap + 1] - b)
        assert surfaces[1] - surfaces[0] >= w - 1e-4
        assert xs[0] == pytest.approx(-h + b) and xs[-1] == pytest.approx(h - b)
        openings.append(sum(surfaces) / 2)
        # No other obstacle within half the opening of its centre.
        ob = suite.scenes.obstacles
        others = np.asarray(ob.active[i]).copy()
        others[int(ob.cylinder_slots) : int(ob.cylinder_slots) + p.wall_slots] = False
        near = np.hypot(*(np.asarray(ob.center[i])[others] - [openings[-1], p.wall_y]).T)
        assert np.all(near - 0.15 >= w / 2 - 0.1 * np.sqrt(2) - 1e-4)
    assert np.ptp(openings) > 4.0  # the opening moves along the wall


def test_a_path_always_exists_through_the_opening_and_never_through_a_closed_wall(drawn):
    for suite in drawn.values():
        bound = F.feasibility(suite.scenes, suite.params)
        assert bound.certain.all()
        # Through the opening: never shorter than the straight line (within the grid),
        # longer on average, as the opening moves off it.
        assert np.all(bound.shortest >= bound.straight - 0.1)
        assert bound.shortest.mean() > bound.straight.mean() + 1.0
    closed = suites.draw("wall", seed=3, episodes=10, wall_opening=0.0)
    assert not F.feasibility(closed.scenes, closed.params).possible.any()


@pytest.mark.parametrize(
    "overrides,message",
    [
        ({"wall_slots": 50}, "do not span the 20 m field (it takes 100)"),
        ({"wall_slots": 101}, "wall_slots=101 exceeds num_boxes=100"),
        ({"wall_opening": 19.0}, "must be >= 0 and leave the margins"),
        ({"start": [0.0, -0.5]}, "lies within start_clearance of the wall"),
    ],
)
def test_bad_walls_are_named(overrides, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        make_params("wall", **overrides)


def test_a_policy_flies_the_wall_like_any_scenario():
    policy = navjax.load_policy(ROOT / "results" / "default-run")
    result = evaluate(policy, "wall", eval_key(0), 20)
    assert result["episodes"] == 20
    assert abs(sum(result[k]["value"] for k in ("Rs", "Rc", "Rl")) - 100.0) < 1e-6


def test_wall_families_mix_with_each_other_and_name_what_does_not():
    from navjax.env import make_mixed_env

    env, params = make_mixed_env([{"scenario": "wall"}, {"scenario": "wall-clutter"}])
    keys = jax.random.split(jax.random.key(0), 16)
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    counts = set(np.asarray(state.obstacles.active).sum(1).tolist())
    assert counts == {89, 149}  # the wall alone (100 less its 11-box opening), and with clutter
    with pytest.raises(ValueError, match="wall_slots=0 differs from mix\\[0\\]'s 100"):
        make_mixed_env([{"scenario": "wall"}, {"scenario": "train"}])
