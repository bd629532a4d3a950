"""The classical reference (`navjax.classical`): DistBug with memory, flown by the same
rollouts as a learned policy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax.classical import FOLLOW, GO, bug, plan_follower
from navjax.evaluation import suites
from navjax.evaluation.rollouts import run_scenes
from navjax.evaluation.suites import Suite


@pytest.fixture(scope="module")
def wall():
    return suites.draw("wall", seed=2, episodes=12, max_steps=1500)


def _fly(suite: Suite, policy):
    return run_scenes(policy, navjax.NavEnv(), suite.params, suite.scenes)


def test_an_open_field_is_flown_straight_to_the_goal():
    open_field = suites.draw("wall", seed=0, episodes=4, layout_opening=19.0 - 14.0,
                             layout_spread=0.0)  # fmt: skip
    res = _fly(open_field, bug(open_field.params))
    assert np.all(res["outcome"] == 1)
    straight = 14.0 - float(open_field.params.goal_radius)
    assert np.all(res["path_length"] < straight + 0.2)


@pytest.mark.slow
def test_it_finds_the_opening_of_a_wall_given_time(wall):
    res = _fly(wall, bug(wall.params))
    assert np.mean(res["outcome"] == 1) >= 0.9
    assert np.all(res["outcome"] != 2)  # it follows the wall without touching it


def test_memory_switches_to_following_at_a_wall_and_back(wall):
    env, p = navjax.NavEnv(), wall.params
    b = bug(p)
    obs, state = jax.jit(env.reset_to)(jax.tree.map(lambda x: x[0], wall.scenes), p)
    carry, modes = b.initial_carry(1), []
    step = jax.jit(lambda s, a: env.step(jax.random.key(0), s, a, p))
    act = jax.jit(b.step)
    for _ in range(400):
        action, carry = act(carry, obs[None])
        obs, state, _, done, _ = step(state, action[0])
        modes.append(int(carry["mode"][0]))
        if done:
            break
    assert modes[0] == GO and FOLLOW in modes
    assert GO in modes[modes.index(FOLLOW) :]  # it leaves the wall for the goal again


def test_both_state_spaces_read_the_same_beams():
    _, proposed = navjax.make_env("density-3")
    _, baseline = navjax.make_env("density-3", state_space="baseline")
    env = navjax.NavEnv()
    _, state = jax.jit(env.reset)(jax.random.key(1), proposed)

    def act(p):  # one program per state space, not one per operation
        b = bug(p)
        return jax.jit(lambda s: b.step(b.initial_carry(1), env.observation(s, p)[None]))(state)

    a, b = act(proposed), act(baseline)
    np.testing.assert_allclose(np.asarray(a[0]), np.asarray(b[0]), atol=1e-5)


def test_unknown_numbers_are_named():
    _, p = navjax.make_env("wall")
    with pytest.raises(ValueError, match="bug: unknown number 'speed'"):
        bug(p, speed=1.0)
    assert float(bug(p, wall=0.7).wall) == pytest.approx(0.7)
    assert jnp.asarray(bug(p).scales).shape == (83,)


def test_the_plan_follower_flies_out_of_dead_ends_that_distbug_enters():
    """On ``state_space="plan"`` the follower turns along the way planned on the map it
    has seen: out of the dead end's mouth and round it, where DistBug, which has no
    map, follows the U's walls and runs out of time."""
    suite = suites.draw("dead-end", seed=5, episodes=8)
    planned = Suite(suite.scenes, suite.params_for("plan"), suite.meta)
    follower = _fly(planned, plan_follower(planned.params))
    distbug = _fly(suite, bug(suite.params))
    assert np.mean(follower["outcome"] == 1) >= 7 / 8
    assert np.mean(follower["outcome"] == 1) > np.mean(distbug["outcome"] == 1)


def test_the_plan_follower_reads_the_plan_and_names_unknown_numbers():
    _, p = navjax.make_env("train")
    with pytest.raises(ValueError, match="plan_follower reads state_space='plan'"):
        plan_follower(p)
    with pytest.raises(ValueError, match="unknown number 'speed'"):
        plan_follower(p.replace(state_space="plan"), speed=1.0)


def _constant(action, obs):
    return jnp.broadcast_to(action, obs.shape[:-1] + (2,))


def test_a_residual_policy_that_does_nothing_flies_the_plan_follower():
    """``residual``: the command is the follower's plus the policy's correction, so a
    policy of zeros flies exactly as the follower does."""
    suite = suites.draw("cup-clutter", seed=1, episodes=4, max_steps=300)
    planned = Suite(suite.scenes, suite.params_for("plan"), suite.meta)
    corrected = Suite(suite.scenes, planned.params.replace(residual=1.0), suite.meta)
    follower = _fly(planned, plan_follower(planned.params))
    # Constant policies as pytrees of one structure: the two share one program.
    nothing = _fly(corrected, jax.tree_util.Partial(_constant, jnp.zeros(2)))
    np.testing.assert_array_equal(follower["outcome"], nothing["outcome"])
    # The follower reads the normalised observation, the residual the state: the last
    # bits differ, and over hundreds of steps a path may drift by a little.
    np.testing.assert_allclose(follower["path_length"], nothing["path_length"], rtol=0.05)
    full_left = _fly(corrected, jax.tree_util.Partial(_constant, jnp.array([-1.0, 1.0])))
    assert not np.array_equal(
        np.asarray(full_left["path_length"]), np.asarray(follower["path_length"])
    )


def test_a_residual_needs_the_plan_and_a_weight_in_range():
    with pytest.raises(ValueError, match="residual=1.0 corrects the plan follower"):
        navjax.make_env("train", residual=1.0)
    with pytest.raises(ValueError, match=r"residual=3.0 must be in \[0, 2\]"):
        navjax.make_env("train", state_space="plan", residual=3.0)
    with pytest.raises(ValueError, match="residual_near=1.0 raises the weight of a correction"):
        navjax.make_env("train", state_space="plan", residual_near=1.0)
    with pytest.raises(ValueError, match="it needs 0 < residual <= 1, not 1.5"):
        navjax.make_env("train", state_space="plan", residual=1.5, residual_near=1.0)
    with pytest.raises(ValueError, match=r"residual_near=-1.0 must be in \[0, 10\]"):
        navjax.make_env("train", state_space="plan", residual=0.3, residual_near=-1.0)
    with pytest.raises(ValueError, match="residual_near_speed=True raises the speed's weight"):
        navjax.make_env("train", state_space="plan", residual=0.3, residual_near_speed=True)
    with pytest.raises(ValueError, match="it needs 0 < residual < residual_max, not 0.0"):
        navjax.make_env("train", state_space="plan", residual_max=2.0)
    with pytest.raises(ValueError, match=r"residual_max=2.5 must be in \[0, 2\]"):
        navjax.make_env("train", state_space="plan", residual=0.3, residual_max=2.5)
    with pytest.raises(ValueError, match="residual_cost=1.0 charges the policy's correction"):
        navjax.make_env("train", state_space="plan", residual_cost=1.0)
    with pytest.raises(ValueError, match=r"residual_cost=-1.0 must be in \[0, 100\]"):
        navjax.make_env("train", state_space="plan", residual=0.3, residual_cost=-1.0)
    with pytest.raises(ValueError, match="both set the correction's weight: choose one"):
        navjax.make_env(
            "train", state_space="plan", residual=0.3, residual_max=2.0, residual_near=1.0
        )


def test_the_weight_of_a_correction_rises_as_the_nearest_hit_nears():
    from navjax.env.nav_env import residual_weight

    _, p = navjax.make_env("train", state_space="plan", residual=0.3)
    beams = np.full(p.num_beams, 4.0, np.float32)
    assert residual_weight(beams, p) == 0.3  # residual_near=0: the fixed weight
    near = p.replace(residual_near=1.0)
    for nearest, weight in ((4.0, 0.3), (1.0, 0.3), (0.5, 0.65), (0.0, 1.0)):
        beams[7] = nearest
        assert float(residual_weight(beams, near)) == pytest.approx(weight, abs=1e-6)
    # The speed's weight alone rises, to 2; the yaw rate's stays.
    speed = near.replace(residual_near_speed=True)
    for nearest, weight in ((4.0, 0.3), (0.5, 1.15), (0.0, 2.0)):
        beams[7] = nearest
        np.testing.assert_allclose(residual_weight(beams, speed), [weight, 0.3], atol=1e-6)


@pytest.fixture(scope="module")
def planned():
    """The training mix on the plan with a correction, and one episode's start (one
    reset program for the tests below; the correction's settings do not change it)."""
    env, p = navjax.make_env("train", state_space="plan", residual=0.3)
    _, state = jax.jit(env.reset)(jax.random.key(5), p)
    return env, p, state


def test_a_correction_costs_its_squared_size_each_step(planned):
    env, p, state = planned
    action = np.array([0.5, -1.0], np.float32)
    charged_p = p.replace(residual_cost=2.0)
    both = jax.jit(lambda s, a: [env.step(jax.random.key(0), s, a, q) for q in (p, charged_p)])
    free, charged = both(state, action)
    np.testing.assert_allclose(charged[2], free[2] - 2.0 * 1.25, rtol=1e-6)
    np.testing.assert_array_equal(charged[0], free[0])  # the flight is the same


def test_the_weight_of_a_correction_rises_with_its_size_and_a_full_push_takes_over(planned):
    from navjax.env.nav_env import _corrected, residual_weight

    _, p, state = planned
    p = p.replace(residual_max=2.0)
    beams = np.full(p.num_beams, 4.0, np.float32)
    for size, weight in ((0.0, 0.3), (0.5, 1.15), (1.0, 2.0)):
        action = np.array([size, -size], np.float32)
        np.testing.assert_allclose(residual_weight(beams, p, action), [weight] * 2, atol=1e-6)
    corrected = jax.jit(lambda a: _corrected(state, a, p))  # one program for the four
    follow = corrected(np.zeros(2, np.float32))  # no correction: the follower's
    assert np.all(np.abs(follow) <= 1)
    np.testing.assert_allclose(
        corrected(np.full(2, 0.1, np.float32)),
        np.clip(follow + 0.1 * (0.3 + 1.7 * 0.1), -1, 1),
        atol=1e-6,
    )
    # Pushed fully, either component reaches either end whatever the follower commands.
    np.testing.assert_array_equal(corrected(np.array([-1, 1], np.float32)), [-1, 1])
    np.testing.assert_array_equal(corrected(np.array([1, -1], np.float32)), [1, -1])


def test_the_follower_flies_under_the_plan_fields_it_is_given():
    """``plan_follower``'s plan fields go into the fields it flies under, typed as the
    environment's; a bad one is one line naming it."""
    from navjax.policy import flight_fields

    _, p = navjax.make_env("dead-end", state_space="plan")
    follower = plan_follower(p, keep=0.5, plan_inflate="2", plan_inflate_cost="2.5")
    assert flight_fields(follower) == {
        "state_space": "plan", "plan_inflate": 2, "plan_inflate_cost": 2.5
    }  # fmt: skip
    assert float(follower.keep) == 0.5
    assert flight_fields(plan_follower(p)) == {"state_space": "plan"}
    for bad, message in (
        ({"plan_inflate": "1.5"}, "plan_inflate='1.5' must be a whole number"),
        ({"plan_inflate_cost": "-1"}, "plan_inflate_cost=-1.0 must be in [0, 100]"),
        ({"plan_sweeps": "x"}, "plan_sweeps='x' is not a number"),
        ({"speed": "1"}, "unknown number 'speed'"),
    ):
        with pytest.raises(ValueError) as err:
            plan_follower(p, **bad)
        assert message in str(err.value) and "\n" not in str(err.value)
