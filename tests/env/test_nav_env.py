"""reset / step: observations, outcomes, determinism, robustness, and the NumPy twin."""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy_twin import NumpyNavEnv, NumpyState

import navjax
from navjax.env import COLLISION, RUNNING, SUCCESS, TIMEOUT
from navjax.env.geometry import Obstacles
from navjax.env.observation import observation_scales

FORWARD = jnp.array([1.0, 0.0])  # full speed, no turn

# Compiled once per static config and shared by the tests: called op by op, a reset and
# a step compile some 400 programs of one operation each.
ENV = navjax.NavEnv()
reset, step = jax.jit(ENV.reset), jax.jit(ENV.step)
observation = jax.jit(ENV.observation, static_argnames="normalize")


def empty(**kw):
    """An obstacle-free scene starting at the origin heading +x, goal far ahead."""
    base = dict(
        num_cylinders=1,
        num_boxes=1,
        start_heading=0.0,
        start_heading_spread=0.0,
        goals=[[9.0, 0.0]],
        start_clearance=0.0,
        goal_clearance=0.0,
    )
    base.update(kw)
    env, params = navjax.make_env("train", **base)
    _, state = reset(jax.random.key(0), params)
    none = state.obstacles.replace(active=jnp.zeros(2, bool))
    return env, params, state.replace(obstacles=none)


def with_cylinder(state, x, y, r=0.15):
    o = state.obstacles
    return state.replace(
        obstacles=o.replace(
            center=o.center.at[0].set(jnp.array([x, y])),
            size=o.size.at[0].set(r),
            active=o.active.at[0].set(True),
        )
    )


def rollout(env, params, state, actions):
    outcomes, infos = [], []
    for a in actions:
        _, state, reward, done, info = step(jax.random.key(0), state, a, params)
        outcomes.append(int(info["outcome"]))
        infos.append(info)
        if done:
            break
    return state, outcomes, infos


# Observations -----------------------------------------------------------------------


@pytest.mark.parametrize("space,size", [("proposed", 83), ("baseline", 31)])
def test_observation_layout(space, size):
    env, params = navjax.make_env("train", state_space=space)
    obs, state = reset(jax.random.key(3), params)
    obs, state, *_ = step(jax.random.key(0), state, jnp.array([0.2, 0.4]), params)
    chex.assert_shape(obs, (size,))
    raw = np.asarray(observation(state, params, normalize=False))
    np.testing.assert_allclose(
        raw, np.asarray(obs) * np.asarray(observation_scales(params)), rtol=1e-5, atol=1e-6
    )
    beams = np.asarray(state.beam_distances)
    tail = [state.v_lin, state.v_yaw, state.a_lin, state.a_yaw]
    if space == "proposed":
        np.testing.assert_allclose(raw[0:50:2], beams)
        np.testing.assert_allclose(np.degrees(raw[1:50:2]), np.arange(-120, 121, 10), atol=1e-4)
        assert raw[50] == pytest.approx(float(state.yaw))
        np.testing.assert_allclose(raw[51:76], state.beam_delta)
        assert raw[76] == pytest.approx(float(state.yaw_delta))
        rest = raw[77:]
    else:
        np.testing.assert_allclose(raw[:25], beams)
        rest = raw[25:]
    np.testing.assert_allclose(rest[:4], np.asarray(tail, float), rtol=1e-6)
    assert rest[0] == pytest.approx(0.25 * 1.2)  # v_lin = 0.25 (a0 + 1)
    assert rest[2] == pytest.approx(0.0)  # no acceleration on the first step
    rel = np.asarray(state.goal - state.pos)
    assert rest[4] == pytest.approx(np.linalg.norm(rel), rel=1e-6)
    beta = (math.atan2(rel[1], rel[0]) - float(state.yaw) + math.pi) % (2 * math.pi) - math.pi
    assert rest[5] == pytest.approx(beta, abs=1e-5)
    assert np.all(np.abs(np.asarray(obs)) <= 1.0 + 1e-6)  # normalised


def test_deltas_and_accelerations_after_two_steps():
    env, params = navjax.make_env("train")
    _, s0 = reset(jax.random.key(5), params)
    _, s1, *_ = step(jax.random.key(0), s0, jnp.array([0.0, 0.5]), params)
    _, s2, *_ = step(jax.random.key(0), s1, jnp.array([1.0, -0.5]), params)
    np.testing.assert_allclose(s2.beam_delta, s2.beam_distances - s1.beam_distances, atol=1e-6)
    assert float(s2.yaw_delta) == pytest.approx(-0.05, abs=1e-6)
    assert float(s2.a_lin) == pytest.approx((0.5 - 0.25) / 0.1, rel=1e-5)
    assert float(s2.a_yaw) == pytest.approx(-10.0, rel=1e-5)
    np.testing.assert_allclose(s0.beam_delta, 0.0)


# Outcomes ---------------------------------------------------------------------------


def test_success():
    env, params, state = empty(goals=[[0.52, 0.0]])
    state, outcomes, infos = rollout(env, params, state, [FORWARD] * 5)
    assert outcomes == [RUNNING, RUNNING, SUCCESS]
    assert float(infos[-1]["r_arr"]) == 100.0
    assert float(state.path_length) == pytest.approx(0.15, rel=1e-5)


def test_collision_ahead():
    env, params, state = empty()
    state = with_cylinder(state, 0.51, 0.0)
    _, outcomes, infos = rollout(env, params, state, [FORWARD] * 5)
    assert outcomes == [RUNNING, RUNNING, COLLISION]  # clearance 0.36 - 0.05 k < 0.25
    assert float(infos[-1]["clearance"]) == pytest.approx(0.21, abs=1e-5)
    assert float(infos[-1]["r_cra"]) == pytest.approx(-100 * 0.5)  # eps2 = 0.5 at E = 0


def test_collision_from_behind_is_seen_by_clearance():
    env, params, state = empty()
    state = with_cylinder(state, -0.45, 0.0)  # behind: no beam covers +-180 deg
    back = jnp.array([-1.0, 0.0])  # v_lin = 0: the obstacle is 0.3 m away, fine
    _, outcomes, _ = rollout(env, params, state, [back] * 3)
    assert outcomes == [RUNNING] * 3
    moving = state.replace(
        obstacles=state.obstacles.replace(velocity=state.obstacles.velocity.at[0].set([1.0, 0]))
    )
    env2, params2, _ = empty(obstacle_speed=1.0)
    _, outcomes, infos = rollout(env2, params2, moving, [back] * 3)
    assert outcomes == [COLLISION]  # the obstacle moved 0.1 m closer: clearance 0.2
    assert float(infos[0]["r_cra"]) == pytest.approx(-50.0)


def test_collision_beats_success_on_the_same_step():
    env, params, state = empty(goals=[[0.52, 0.0]])
    state = with_cylinder(state, 0.52, 0.0)  # on the goal: reached at 0.37 m, clearance 0.22
    _, outcomes, infos = rollout(env, params, state, [FORWARD] * 5)
    assert outcomes == [RUNNING, RUNNING, COLLISION]
    assert float(infos[-1]["goal_distance"]) <= 0.4
    assert float(infos[-1]["r_arr"]) == 0.0


def test_leaving_the_field_is_a_collision():
    env, params, state = empty(start=[9.92, 0.0], goals=[[0.0, 0.0]])
    _, outcomes, infos = rollout(env, params, state, [FORWARD] * 5)
    assert outcomes == [RUNNING, COLLISION]
    assert float(infos[-1]["r_cra"]) == pytest.approx(-50.0)


def test_timeout_is_truncation():
    env, params, state = empty(max_steps=5)
    spin = jnp.array([-1.0, 1.0])
    _, outcomes, infos = rollout(env, params, state, [spin] * 8)
    assert outcomes == [RUNNING] * 4 + [TIMEOUT]
    assert [bool(i["truncated"]) for i in infos] == [False] * 4 + [True]


def test_info_terms_sum_to_reward():
    env, params = navjax.make_env("train")
    _, state = reset(jax.random.key(7), params)
    _, _, reward, _, info = step(jax.random.key(0), state, jnp.array([0.3, -0.2]), params)
    names = ["r_dis", "r_arr", "r_cra", "r_laser", "r_step", "r_lin", "r_yaw"]
    assert float(reward) == pytest.approx(sum(float(info[n]) for n in names), rel=1e-6)


# Determinism and robustness --------------------------------------------------------------


@pytest.fixture(scope="module")
def dynamic_rollout():
    env, params = navjax.make_env("dynamic-5")

    def run(key, actions):
        obs, state = env.reset(key, params)

        def body(state, a):
            obs, state, reward, done, info = env.step(key, state, a, params)
            return state, (obs, reward, state.pos, state.obstacles.center)

        return jax.lax.scan(body, state, actions)[1]

    return jax.jit(run)


def test_same_key_same_trajectory(dynamic_rollout):
    actions = jax.random.uniform(jax.random.key(1), (60, 2), minval=-1, maxval=1)
    a = dynamic_rollout(jax.random.key(3), actions)
    b = dynamic_rollout(jax.random.key(3), actions)
    c = dynamic_rollout(jax.random.key(4), actions)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[3], c[3])  # another key, another scene


finite = st.floats(allow_nan=True, allow_infinity=True, width=32)


@given(st.lists(st.tuples(finite, finite), min_size=60, max_size=60), st.integers(0, 1000))
def test_any_action_keeps_observations_finite(dynamic_rollout, actions, seed):
    obs, reward, pos, center = dynamic_rollout(jax.random.key(seed), jnp.asarray(actions))
    assert np.all(np.isfinite(np.asarray(obs)))
    assert np.all(np.isfinite(np.asarray(reward)))
    assert np.all(np.isfinite(np.asarray(pos)))
    assert np.all(np.abs(np.asarray(center)) <= 10.0)


# The NumPy twin ---------------------------------------------------------------------


@pytest.mark.parametrize("scenario", ["train", pytest.param("dynamic-5", marks=pytest.mark.slow)])
def test_step_matches_numpy_reference(scenario):
    env, params = navjax.make_env(scenario)
    twin = NumpyNavEnv(params)
    rng = np.random.default_rng(0)
    checked = 0
    for seed in range(3):
        obs, state = reset(jax.random.key(seed), params)
        np.testing.assert_allclose(twin.observe(NumpyState.from_jax(state)), obs, atol=1e-5)
        for _ in range(80):
            a = rng.uniform(-1, 1, 2)
            ref_obs, _, ref_reward, ref_done, ref_info = twin.step(NumpyState.from_jax(state), a)
            obs, state, reward, done, info = step(
                jax.random.key(0), state, jnp.asarray(a, jnp.float32), params
            )
            np.testing.assert_allclose(obs, ref_obs, atol=5e-5)
            assert float(reward) == pytest.approx(ref_reward, abs=2e-3)
            assert int(info["outcome"]) == ref_info["outcome"]
            checked += 1
            if done:
                break
    assert checked > 100


def test_obstacles_create_defaults():
    o = Obstacles.create(jnp.zeros((3, 2)), [0, 1, 1], [0.1, 0.2, 0.3], [0.0, 0.5, 1.0])
    np.testing.assert_allclose(o.velocity, 0.0)
    assert bool(o.active.all())
    np.testing.assert_allclose(o.axis[1], [math.cos(0.5), math.sin(0.5)], rtol=1e-6)


def test_ablated_parts_of_the_proposed_state_are_zero():
    env, params = navjax.make_env("train", ablate="beam_angles,deltas")
    _, s = reset(jax.random.key(1), params)
    _, s, *_ = step(jax.random.key(0), s, jnp.array([0.5, 0.7]), params)
    full = np.asarray(observation(s, params.replace(ablate="")))
    obs = np.asarray(observation(s, params))
    assert obs.shape == (83,)
    np.testing.assert_array_equal(obs[1:50:2], 0.0)  # beam angles
    np.testing.assert_array_equal(obs[51:77], 0.0)  # Dd and Dalpha
    keep = np.ones(83, bool)
    keep[1:50:2] = False
    keep[51:77] = False
    np.testing.assert_allclose(obs[keep], full[keep])
    assert np.abs(full[51:77]).max() > 0
    with pytest.raises(ValueError, match="'speed' is not one of"):
        navjax.make_env("train", ablate="speed")
    with pytest.raises(ValueError, match="applies to the proposed state"):
        navjax.make_env("train", ablate="yaw", state_space="baseline")
