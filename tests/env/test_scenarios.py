"""make_env: the named scenarios and its errors."""

import math

import numpy as np
import pytest

import navjax
from navjax.env import SCENARIO_NAMES


def test_names():
    assert SCENARIO_NAMES == (
        "train",
        *(f"density-{k}" for k in range(1, 6)),
        *(f"dynamic-{k}" for k in range(1, 6)),
        *(
            f"{shape}{variant}"
            for shape in ("wall", "shelves", "corridor", "rooms", "cup", "dead-end")
            for variant in ("", "-clutter", "-movers")
        ),
    )


@pytest.mark.parametrize("k,n", list(enumerate((90, 120, 150, 180, 210), start=1)))
def test_density_scenes(k, n):
    _, p = navjax.make_env(f"density-{k}")
    assert p.num_cylinders + p.num_boxes == n and p.num_cylinders == n // 2
    assert p.max_obstacles == n and p.obstacle_speed == 0.0


@pytest.mark.parametrize("k,v", list(enumerate((0.01, 0.05, 0.10, 0.15, 0.20), start=1)))
def test_dynamic_scenes(k, v):
    _, p = navjax.make_env(f"dynamic-{k}")
    assert p.obstacle_speed == pytest.approx(v)
    assert (p.num_cylinders, p.num_boxes) == (15, 15)
    np.testing.assert_allclose(p.start, [0, -7])
    np.testing.assert_allclose(p.goals, [[0, 7]])
    np.testing.assert_allclose(p.obstacle_region, [-10, 10, -5, 5])


def test_training_defaults():
    _, p = navjax.make_env("train")
    assert (p.num_cylinders, p.num_boxes, p.cylinder_radius, p.box_half_size) == (75, 75, 0.15, 0.1)
    assert p.box_angle_max == pytest.approx(math.pi / 2)
    assert (p.dt, p.max_steps, p.goal_radius, p.collision_clearance) == (0.1, 500, 0.4, 0.25)
    assert (p.range_min, p.range_max, p.num_beams) == (0.14, 3.5, 25)
    assert p.fov == pytest.approx(4 * math.pi / 3)
    assert (p.r1, p.r2, p.episode_budget) == (200.0, 300.0, 400.0)
    assert (p.lin_accel_weight, p.yaw_accel_weight) == (0.02, 0.01)
    assert (p.state_space, p.reward_schedule) == ("proposed", "dynamic")
    assert p.observation_size == 83


def test_overrides():
    _, p = navjax.make_env("density-1", state_space="baseline", num_cylinders=60, box_angle_max=0)
    assert p.state_space == "baseline" and p.observation_size == 31
    assert (p.num_cylinders, p.max_cylinders) == (60, 60)
    _, p = navjax.make_env("train", num_boxes=10, max_boxes=100)
    assert (p.num_boxes, p.max_boxes) == (10, 100)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"scenario": "density-9"}, "unknown scenario 'density-9'; valid: train, density-1"),
        ({"num_obstacles": 3}, "unknown parameter 'num_obstacles'.*valid: .*num_boxes"),
        ({"state_space": "full"}, r"state_space='full'.*one of \('baseline', 'proposed', 'mem"),
        ({"reward_schedule": "greedy"}, "reward_schedule='greedy'.*one of"),
        ({"num_cylinders": -1}, "num_cylinders=-1 must be >= 0"),
        ({"num_boxes": 1.5}, "num_boxes=1.5.*integer"),
        ({"dt": 0}, "dt=0.0 must be > 0"),
        ({"obstacle_speed": "fast"}, "obstacle_speed='fast'.*number"),
        ({"num_cylinders": 80, "max_cylinders": 10}, "num_cylinders=80 exceeds max_cylinders=10"),
        ({"goals": [1, 2, 3]}, r"goals.*shape \(None, 2\)"),
        ({"start": [10.5, 0]}, "start=.*inside the field"),
        ({"obstacle_region": [5, -5, -5, 5]}, "min < max"),
        ({"range_min": 4.0}, "range_min=4.0 must be below range_max"),
        ({"dt": float("nan")}, "must be finite"),
    ],
)
def test_errors_name_the_field(kwargs, match):
    scenario = kwargs.pop("scenario", "train")
    with pytest.raises(ValueError, match=match):
        navjax.make_env(scenario, **kwargs)
