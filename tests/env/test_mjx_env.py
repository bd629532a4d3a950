"""The environment with ``dynamics="mjx"``: the rigid-body quadrotor inside `NavEnv`.

The state carries the body; the planar pose, LiDAR, reward and observation follow it;
`VecEnv` vmaps and auto-resets it; evaluation runs it; the kinematic environment is as
before (no body). Programs are compiled once per module: one single-environment step
per backend, one batched step, one evaluation."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax import config
from navjax.env import VecEnv
from navjax.evaluate import eval_key, run_episodes
from navjax.mjx import quadrotor as Q
from navjax.spec import resolve

SCENE = "dynamic-2"  # 30 obstacles: small programs


@pytest.fixture(scope="module")
def envs():
    out = {}
    for dyn in ("kinematic", "mjx"):
        env, params = navjax.make_env(SCENE, dynamics=dyn, max_steps=60)
        out[dyn] = (env, params, jax.jit(env.reset), jax.jit(env.step))
    return out


def fly(envs, dyn, actions, key=0):
    env, params, reset, step = envs[dyn]
    obs, state = reset(jax.random.key(key), params)
    states, rewards = [state], []
    for a in actions:
        obs, state, r, done, info = step(jax.random.key(1), state, jnp.asarray(a), params)
        states.append(state)
        rewards.append(float(r))
    return states, rewards, obs


def test_reset_puts_the_body_at_rest_at_the_start(envs):
    (state,), _, _ = fly(envs, "mjx", [])
    assert state.body.shape == (13,)
    np.testing.assert_allclose(state.body[:2], state.pos, atol=1e-6)
    assert float(state.body[2]) == pytest.approx(Q.ALTITUDE)
    np.testing.assert_allclose(Q.body_pose(state.body)[1], state.yaw, atol=1e-6)
    np.testing.assert_array_equal(state.body[7:], np.zeros(6))
    (kin,), _, _ = fly(envs, "kinematic", [])
    assert kin.body is None
    # The same episode: the body changes how it flies, not what is drawn.
    np.testing.assert_array_equal(kin.pos, state.pos)
    np.testing.assert_array_equal(kin.obstacles.center, state.obstacles.center)


def test_a_straight_command_flies_close_to_the_kinematic_path_and_lags(envs):
    actions = [(1.0, 0.0)] * 50  # 0.5 m/s for 5 s
    kin, _, obs_k = fly(envs, "kinematic", actions)
    mjx, _, obs_m = fly(envs, "mjx", actions)
    start = np.asarray(kin[0].pos)
    flown_k = np.linalg.norm(np.asarray(kin[-1].pos) - start)
    flown_m = np.linalg.norm(np.asarray(mjx[-1].pos) - start)
    assert flown_k == pytest.approx(2.5, abs=1e-4)
    assert 2.5 - 0.3 < flown_m < 2.5  # it tilts to accelerate, then holds the speed
    assert abs(float(mjx[-1].yaw - kin[-1].yaw)) < 0.01
    assert abs(float(mjx[-1].body[2]) - Q.ALTITUDE) < 0.03
    # The pose the LiDAR sees is the body's, and the path length is what it flew.
    np.testing.assert_allclose(mjx[-1].pos, mjx[-1].body[:2])
    assert float(mjx[-1].path_length) == pytest.approx(flown_m, rel=1e-3)
    assert obs_k.shape == obs_m.shape == (envs["mjx"][1].observation_size,)


def test_a_turn_rate_is_tracked(envs):
    states, _, _ = fly(envs, "mjx", [(-1.0, 0.5)] * 20)  # 0 m/s, 0.5 rad/s
    turned = float(jnp.unwrap(jnp.array([s.yaw for s in states]))[-1] - states[0].yaw)
    assert turned == pytest.approx(0.5 * 2.0, abs=0.1)
    assert np.linalg.norm(np.asarray(states[-1].pos - states[0].pos)) < 0.05


@pytest.mark.slow
def test_vecenv_vmaps_and_resets_the_body():
    env, params = navjax.make_env(SCENE, dynamics="mjx", max_steps=5)
    venv = VecEnv(env, 4)
    obs, state = jax.jit(venv.reset)(jax.random.key(0), params)
    assert state.body.shape == (4, 13)
    step = jax.jit(venv.step)
    action = jnp.tile(jnp.array([[1.0, 0.5]]), (4, 1))
    for t in range(5):
        obs, state, reward, done, info = step(jax.random.key(t), state, action, params)
        assert np.all(np.isfinite(np.asarray(state.body)))
    # The fifth step timed out every episode: each starts anew, its body at rest.
    assert np.all(np.asarray(done)) and np.all(np.asarray(state.t) == 0)
    np.testing.assert_array_equal(np.asarray(state.body[:, 7:]), np.zeros((4, 6)))
    np.testing.assert_allclose(np.asarray(state.body[:, :2]), np.asarray(state.pos))
    one = state.env(2)
    assert one.body.shape == (13,)
    np.testing.assert_array_equal(one.body, state.body[2])


@pytest.mark.slow
def test_evaluation_flies_the_quadrotor(envs):
    env, params, _, _ = envs["mjx"]

    def straight(obs):
        return jnp.tile(jnp.array([1.0, 0.0]), (*obs.shape[:-1], 1))

    res = run_episodes(straight, env, params, eval_key(0), 4)
    kin = run_episodes(straight, *envs["kinematic"][:2], eval_key(0), 4)
    assert res["outcome"].shape == kin["outcome"].shape == (4,)
    # The command is 0.5 m/s throughout: the kinematic UAV flies exactly that, the
    # quadrotor, which starts at rest and tilts to accelerate, less on average.
    dt = float(params.dt)
    speed_kin = kin["path_length"] / (kin["length"] * dt)
    speed_mjx = res["path_length"] / (res["length"] * dt)
    np.testing.assert_allclose(speed_kin, 0.5, rtol=1e-4)
    assert np.all(speed_mjx < 0.5) and np.all(speed_mjx > 0.3)


@pytest.mark.parametrize(
    "overrides,match",
    [({"dynamics": "rigid"}, "dynamics='rigid'"), ({"substeps": 0}, "substeps=0")],
)
def test_bad_dynamics_are_named(overrides, match):
    with pytest.raises(ValueError, match=match):
        navjax.make_env(SCENE, **overrides)


@pytest.mark.parametrize(
    "overrides,match",
    [
        (["env.dynamics=rigid"], "env.dynamics='rigid' must be one of"),
        (["env.params.dynamics=mjx"], "env.params.dynamics: set env.dynamics instead"),
    ],
)
def test_bad_dynamics_in_a_config_are_one_line(overrides, match):
    with pytest.raises(config.ConfigError, match=match):
        config.load(None, overrides)


def test_the_config_passes_its_dynamics_to_the_environment():
    cfg = config.load(None, ["env.dynamics=mjx"])
    params = resolve(cfg).params
    assert params.dynamics == "mjx"
    assert config.env_overrides(cfg)["dynamics"] == "mjx"


@pytest.mark.slow
def test_sim2sim_flies_a_policy_with_both_backends_and_merges(load_benchmark, tmp_path, capsys):
    sim2sim = load_benchmark("sim2sim")
    policy = Path(__file__).resolve().parents[2] / "results" / "policies" / "sac-seed0"
    out = tmp_path / "s2s"
    args = ["--episodes", "3", "--scenes", "dynamic-2", "--out", str(out)]
    assert sim2sim.main([*args, "--policy", f"a={policy}"]) == 0
    assert sim2sim.main([*args, "--policy", f"b={policy}", "--merge"]) == 0
    report = json.loads(out.with_suffix(".json").read_text())
    rows = {(r["policy"], r["dynamics"]): r for r in report["rows"]}
    assert set(rows) == {(p, d) for p in "ab" for d in ("kinematic", "mjx")}
    # The same policy on the same stored episodes: the same results, whoever flies it.
    for d in ("kinematic", "mjx"):
        assert rows[("a", d)]["Rs"] == rows[("b", d)]["Rs"]
        assert rows[("a", d)]["episodes"] == 3
    assert set(report["env_steps_per_s"]) == {"kinematic", "mjx"}
    assert report["earlier"][0]["command"].endswith(f"a={policy}")
    md = out.with_suffix(".md").read_text()
    assert "| a | dynamic-2 |" in md and "| b | dynamic-2 |" in md
    with pytest.raises(SystemExit, match="expected NAME=PATH"):
        sim2sim.main([*args, "--policy", str(policy)])
