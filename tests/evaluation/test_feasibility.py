"""The feasibility bound on layouts whose answer is known by construction, and on a
stored suite against a trained policy: no policy succeeds where no path exists."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax.env import make_params
from navjax.env.geometry import Obstacles, Scene
from navjax.evaluation import feasibility as F
from navjax.evaluation import suites

ROOT = Path(__file__).resolve().parents[2]
PARAMS = make_params("train")  # 20 m field, clearance 0.25 m, goal radius 0.4 m
START, GOAL = (0.0, -5.0), (0.0, 5.0)


def batch(centres, start=START, goal=GOAL, velocity=None) -> Scene:
    """One episode of cylinders (radius 0.15 m) at ``centres``, as a batch of one."""
    centres = np.asarray(centres, np.float32).reshape(-1, 2)
    n = len(centres)
    ob = Obstacles.create(
        jnp.asarray(centres),
        n,
        jnp.full(n, 0.15),
        jnp.zeros(n),
        None if velocity is None else jnp.asarray(velocity, jnp.float32),
    )
    scene = Scene(jnp.asarray(start), jnp.zeros(()), jnp.asarray(goal), ob)
    return jax.tree.map(lambda x: np.asarray(x)[None], scene)


# A wall of overlapping cylinders along y = 0 across the whole field.
WALL = [(x, 0.0) for x in np.arange(-10.0, 10.01, 0.2)]
# The same wall with the cylinders of |x - 3| < 1.15 taken out: surfaces 2.1 m apart.
OPENING = [(x, y) for x, y in WALL if abs(x - 3.0) >= 1.15]


def test_an_empty_field_is_feasible_along_the_straight_line():
    r = F.feasibility(batch([(9.5, 9.5)]), PARAMS)
    assert r.static[0] and r.possible[0] and r.certain[0]
    straight = 10.0 - PARAMS.goal_radius
    assert r.straight[0] == pytest.approx(straight)
    assert straight - 0.05 <= r.shortest[0] <= straight * 1.01 + 0.1


def test_a_closed_wall_has_no_path_and_an_opening_has_the_detour():
    closed, opened = F.feasibility(batch(WALL), PARAMS), F.feasibility(batch(OPENING), PARAMS)
    assert not closed.possible[0] and not closed.certain[0] and np.isnan(closed.shortest[0])
    assert opened.possible[0] and opened.certain[0]
    # Around the opening's near edge: the surface at x = 1.95, passed 0.25 m off.
    detour = 2 * math.hypot(1.95 + 0.25, 5.0) - PARAMS.goal_radius
    assert detour - 0.15 <= opened.shortest[0] <= detour * 1.083 + 0.1
    assert opened.summary()["possible"] == 1.0 and closed.summary()["possible"] == 0.0


def test_a_gap_narrower_than_the_clearance_closes_the_way():
    def ring(n):  # n cylinders around the start, their centres on a 1 m circle
        angles = np.linspace(0, 2 * math.pi, n, endpoint=False)
        return batch([(math.cos(a), -5.0 + math.sin(a)) for a in angles])

    def gap(n):  # between neighbouring surfaces; the UAV needs 2 x 0.25 m
        return 2 * math.sin(math.pi / n) - 0.3

    # 12: surfaces 0.22 m apart, closed; 4: 1.11 m apart, open.
    assert gap(12) < 0.43 and not F.feasibility(ring(12), PARAMS).possible[0]
    assert gap(4) > 0.6 and F.feasibility(ring(4), PARAMS).certain[0]
    # 8: 0.47 m apart, closed, but within the grid's resolution of open (0.43-0.57 m
    # at h = 0.05 m): possible, not certain. A finer grid decides it.
    coarse = F.feasibility(ring(8), PARAMS)
    assert 0.43 < gap(8) < 0.5 and coarse.possible[0] and not coarse.certain[0]
    assert not F.feasibility(ring(8), PARAMS, h=0.02).possible[0]


def test_moving_fields_get_no_bound_and_bad_resolutions_are_named():
    r = F.feasibility(batch(OPENING, velocity=[[0.1, 0.0]] * len(OPENING)), PARAMS)
    assert not r.static[0] and r.summary()["static"] == 0 and r.summary()["possible"] is None
    with pytest.raises(ValueError, match="resolution h=0.5 must be in"):
        F.feasibility(batch(WALL), PARAMS, h=0.5)


def test_no_policy_succeeds_where_no_path_exists():
    suite = suites.load(ROOT / "suites" / "density-5.npz").first(12)
    bound = F.feasibility(suite.scenes, suite.params)
    policy = navjax.load_policy(ROOT / "results" / "default-run")
    outcome = np.asarray(suites.run(policy, suite)["outcome"])
    assert bound.static.all()
    success = outcome == navjax.env.SUCCESS
    assert success.any() and np.all(bound.possible[success])
    assert np.all(bound.certain <= bound.possible)


def test_the_benchmark_writes_its_table_and_record(load_benchmark, tmp_path, capsys):
    bench = load_benchmark("feasibility")
    out = tmp_path / "f.json"
    args = ["--suites", str(ROOT / "suites" / "density-1.npz"), "--scenarios", "wall"]
    args += ["--episodes", "4", "--run", str(ROOT / "results" / "default-run"), "--out", str(out)]
    assert bench.main(args) == 0
    record = json.loads(out.read_text())
    assert [r["static"] for r in record["rows"]] == [4, 4]
    assert all(r["possible"] == 1.0 for r in record["rows"])
    assert "matmul_gflops" in record["machine"]
    assert "| wall | 4 | 100.0 | 100.0 |" in capsys.readouterr().out
    assert bench.main(["--suites", str(tmp_path / "none.npz"), "--out", str(out)]) == 2


def test_a_path_longer_than_a_flight_can_cover_is_not_possible_in_time():
    from navjax.env import make_params

    p = make_params("wall")  # 0.5 m/s x 0.1 s x 500 steps: 25 m before the timeout
    reach = 25.0 * F.GRID_EXCESS
    b = F.Feasibility(
        static=np.ones(4, bool),
        possible=np.array([True, True, True, False]),
        certain=np.array([True, True, False, False]),
        shortest=np.array([20.0, reach + 0.1, reach - 0.1, np.nan]),
        straight=np.full(4, 13.6),
        resolution=F.RESOLUTION,
    )
    assert b.in_time(p).tolist() == [True, False, True, False]
    assert b.in_time(p.replace(max_steps=1000)).tolist() == [True, True, True, False]
