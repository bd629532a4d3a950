"""Policies outside the training stack: the ONNX export agrees with JAX on real flight
observations, and the NumPy flight loop of examples/ builds navjax's observation and
flies the exported policy."""

import importlib.util
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax import export
from navjax.env import make_env

# Skipped without the `onnx` extra. Found, not imported: jax2onnx takes 0.6 s to import,
# which every pytest process would pay while it collects; the tests import it on use.
_MISSING = [m for m in ("jax2onnx", "onnxruntime") if importlib.util.find_spec(m) is None]
pytestmark = pytest.mark.skipif(bool(_MISSING), reason=f"needs {', '.join(_MISSING)}")

ROOT = Path(__file__).resolve().parents[2]
RUN = ROOT / "results" / "default-run"


def _example():
    spec = importlib.util.spec_from_file_location("fly_numpy", ROOT / "examples" / "fly_numpy.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The default run's policy exported by the command line (its own check skipped:
    the test below makes it)."""
    path = tmp_path_factory.mktemp("onnx") / "policy.onnx"
    assert export.main(["--run", str(RUN), "--onnx", str(path), "--check", "0"]) == 0
    return navjax.load_policy(RUN), path


def test_onnxruntime_matches_jax_on_flight_observations(exported):
    policy, path = exported
    obs = export.flight_observations(policy, 10_000)
    assert obs.shape == (10_000, 83)
    # Real flights: the observations vary (not one state repeated) and stay in bounds.
    assert np.unique(obs[:, 81]).size > 1_000 and np.abs(obs).max() <= 1.1
    got = export.onnx_actions(path, obs)
    want = np.asarray(policy(jnp.asarray(obs)))
    assert got.shape == (10_000, 2) and np.abs(want).max() <= 1.0
    assert np.max(np.abs(got - want)) <= 1e-5


def test_the_model_says_what_it_expects(exported):
    _, path = exported
    fly = _example()
    sess, meta = fly.load_policy(str(path))
    assert sess.get_inputs()[0].name == "observation"
    assert sess.get_inputs()[0].shape[1] == 83 and sess.get_outputs()[0].name == "action"
    _, params = make_env("train")
    assert meta["state_space"] == "proposed" and meta["num_beams"] == 25
    for k in ("fov", "range_min", "range_max", "max_speed", "max_yaw_rate", "dt"):
        assert meta[k] == pytest.approx(float(getattr(params, k)))


@pytest.mark.parametrize("space", ["proposed", "baseline", "memory"])
def test_the_numpy_observation_is_navjaxs(exported, space):
    """Fed the raw scan, pose, goal and commands of a real flight, the example's
    builder gives navjax's observation at every step."""
    policy, path = exported
    fly = _example()
    _, meta = fly.load_policy(str(path))
    meta = {**meta, "state_space": space}
    assert meta["memory_cells"] == 40 and meta["memory_decay"] == pytest.approx(0.995)
    env, params = make_env("density-1", state_space=space)
    run_params = params.replace(state_space="proposed")
    obs, state = jax.jit(env.reset)(jax.random.key(2), params)
    build = fly.ObservationBuilder(meta)
    step = jax.jit(env.step)
    observe = jax.jit(env.observation)
    act = jax.jit(lambda p, o: p(o[None])[0])
    for _ in range(60):
        mine = build(
            np.asarray(state.beam_distances),
            float(state.pos[0]),
            float(state.pos[1]),
            float(state.yaw),
            np.asarray(state.goal),
            float(state.v_lin),
            float(state.v_yaw),
        )
        np.testing.assert_allclose(mine, np.asarray(obs), atol=2e-6)
        flying = observe(state, run_params)  # the policy sees the proposed state
        action = act(policy, flying)
        v, w = fly.command(np.asarray(action), meta)
        assert v == pytest.approx(float(0.5 * params.max_speed * (action[0] + 1)), abs=1e-6)
        assert w == pytest.approx(float(params.max_yaw_rate * action[1]), abs=1e-6)
        obs, state, _, done, _ = step(jax.random.key(0), state, action, params)
        if bool(done):
            break


@pytest.mark.parametrize("space", ["plan", "carrot"])
def test_the_numpy_builder_refuses_the_states_of_the_plan(exported, space):
    fly = _example()
    _, meta = fly.load_policy(str(exported[1]))
    with pytest.raises(ValueError, match=f"state_space='{space}': this example builds"):
        fly.ObservationBuilder({**meta, "state_space": space})


def test_the_numpy_scan_is_navjaxs_lidar():
    fly = _example()
    rng = np.random.default_rng(0)
    centres = rng.uniform(-3, 3, (30, 2)).astype(np.float32)
    radii = np.full(30, 0.15, np.float32)
    env, params = make_env("train", num_cylinders=30, num_boxes=0)
    obstacles = navjax.Obstacles.create(jnp.asarray(centres), 30, radii, np.zeros(30))
    meta = {k: float(getattr(params, k)) for k in ("fov", "range_min", "range_max")}
    meta["num_beams"] = params.num_beams
    start = jax.jit(env.reset)(jax.random.key(0), params)[1]
    lidar = jax.jit(env.lidar)
    for x, y, yaw in [(0.0, 0.0, 0.3), (1.0, -2.0, -2.5), (-2.5, 2.5, math.pi - 0.1)]:
        state = start.replace(pos=jnp.array([x, y]), yaw=jnp.float32(yaw), obstacles=obstacles)
        want = np.asarray(lidar(state, params))
        got = fly.scan_cylinders(x, y, yaw, centres.astype(np.float64), radii, meta)
        np.testing.assert_allclose(got, want, atol=1e-4)


def test_the_numpy_loop_flies_the_exported_policy(exported):
    _, path = exported
    fly = _example()
    flights = [fly.fly(str(path), seed=s, verbose=False) for s in range(10)]
    outcomes = [f["outcome"] for f in flights]
    assert outcomes.count("success") >= 8, outcomes  # 9 of these 10 fields on the Xeon
    assert all(f["path_m"] >= 14 - 0.4 for f in flights if f["outcome"] == "success")


def test_export_errors_are_one_line(tmp_path, capsys):
    assert export.main(["--run", str(tmp_path / "none"), "--onnx", str(tmp_path / "p.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no such run") and err.count("\n") == 1
    assert not (tmp_path / "p.onnx").exists()


def test_a_policy_that_corrects_the_plan_follower_is_not_exported_to_onnx():
    from navjax.interop.onnx import ExportError, to_onnx_model
    from navjax.policy import make_policy

    policy = make_policy({}, None, "plan", "res", {"residual": 1.0})
    assert policy.env_overrides() == {"state_space": "plan", "residual": 1.0}
    with pytest.raises(ExportError, match="corrects the plan follower"):
        to_onnx_model(policy)
