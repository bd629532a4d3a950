"""Scenes from files and evaluation suites: a file loads as a scenario and starts every
episode exactly as written; a suite holds fixed episodes that evaluate exactly as
the scenario's drawn episodes of the same seed, and survives a round trip; bad files
get one line naming what is wrong."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax import suite as suite_lib
from navjax.env import SceneError, make_env, read_scene, write_scene
from navjax.env.scenarios import PAPER_SCENES
from navjax.evaluate import eval_key, run_episodes, run_scenes_host
from navjax.evaluation import suites
from navjax.spec import resolve

ROOT = Path(__file__).resolve().parents[2]
SCENE = """\
base: train
params: {max_steps: 300}
start: [0.0, -7.0]
heading: 1.5
goal: [0.0, 7.0]
obstacles:
  - {kind: box, center: [-1.0, 2.0], size: 0.2, angle: 0.4, velocity: [0.1, 0.0]}
  - {kind: cylinder, center: [0.5, 0.0]}
  - {kind: cylinder, center: [2.0, -3.0], size: 0.3}
"""


@pytest.fixture(scope="module")
def policy():
    return navjax.load_policy(ROOT / "results" / "default-run")


def test_a_scene_file_is_a_scenario_that_starts_as_written(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SCENE)
    env, params = make_env(str(path))
    assert (params.num_cylinders, params.num_boxes, params.max_steps) == (2, 1, 300)
    for key in (0, 1):  # the key changes nothing
        obs, state = jax.jit(env.reset)(jax.random.key(key), params)
        np.testing.assert_array_equal(state.pos, [0.0, -7.0])
        np.testing.assert_allclose(state.yaw, 1.5)
        np.testing.assert_array_equal(state.goal, [0.0, 7.0])
        ob = state.obstacles
        # Cylinders first, then boxes; sizes default to the base scenario's.
        np.testing.assert_allclose(ob.center, [[0.5, 0.0], [2.0, -3.0], [-1.0, 2.0]])
        np.testing.assert_allclose(ob.size, [params.cylinder_radius, 0.3, 0.2])
        np.testing.assert_allclose(ob.angle, [0.0, 0.0, 0.4])
        assert np.asarray(ob.kind).tolist() == [0, 0, 1] and bool(np.all(ob.active))
    _, moved, *_ = jax.jit(env.step)(jax.random.key(0), state, jnp.zeros(2), params)
    np.testing.assert_allclose(moved.obstacles.center[2], [-1.0 + 0.1 * params.dt, 2.0])
    # Written back, it loads to the same float32 values.
    write_scene(tmp_path / "back.yaml", params.scene)
    back = make_env(str(tmp_path / "back.yaml"))[1].scene
    for a, b in zip(jax.tree.leaves(params.scene), jax.tree.leaves(back), strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_drawn_layout_goes_to_a_scene_file_and_back_as_rectangles(tmp_path):
    """A wall's rectangles (half_length beside size) survive a scene file and a suite."""
    suite = suites.draw("wall-clutter", seed=0, episodes=2)
    scene = suite.scene(0)
    write_scene(tmp_path / "wall.yaml", scene)
    assert "half_length" in (tmp_path / "wall.yaml").read_text()
    back = make_env(str(tmp_path / "wall.yaml"))[1].scene
    on = np.asarray(scene.obstacles.active)
    for name in ("center", "size", "half_length", "angle"):  # the same values, cylinders first
        want = np.asarray(getattr(scene.obstacles, name))[on].ravel()
        got = np.asarray(getattr(back.obstacles, name)).ravel()
        assert sorted(want.tolist()) == sorted(got.tolist()), name
    suites.save(suite, tmp_path / "wall.npz")
    loaded = suites.load(tmp_path / "wall.npz")
    np.testing.assert_array_equal(
        loaded.scenes.obstacles.half_length, suite.scenes.obstacles.half_length
    )
    assert loaded.params.layout_slots == suite.params.layout_slots == 10


def test_a_scene_file_serves_gymnasium(tmp_path):
    gymnasium = pytest.importorskip("gymnasium")
    import navjax.gym  # noqa: F401

    path = tmp_path / "s.yaml"
    path.write_text(SCENE)
    e = gymnasium.make("navjax/nav-v0", scenario=str(path))
    obs, _ = e.reset(seed=0)
    obs2, _ = e.reset(seed=5)
    np.testing.assert_array_equal(obs, obs2)


BAD = [
    ("start: [0, 0]\n", "missing field 'goal'"),
    ("start: [0, 0]\ngoal: [1]\n", r"goal: expected \[x, y\]"),
    ("start: [0, 0]\ngoal: [1, 2]\ncolour: red\n", "unknown field 'colour'"),
    ("start: [0, 0]\ngoal: [1, 2]\nobstacles: [{kind: cone, center: [1, 1]}]\n", "kind: expected"),
    ("start: [0, 0]\ngoal: [1, 2]\nobstacles: [{kind: box}]\n", r"obstacles\[0\]: missing field"),
    (
        "start: [0, 0]\ngoal: [1, 2]\nobstacles: [{kind: box, center: [1, 1], size: -1}]\n",
        r"obstacles\[0\]\.size: must be > 0",
    ),
    (
        "start: [0, 0]\ngoal: [1, 2]\nobstacles: [{kind: cylinder, center: [3, 3], angle: 1}]\n",
        "a cylinder has no angle",
    ),
    (
        "start: [0, 0]\ngoal: [1, 2]\nobstacles: [{kind: box, center: [0.1, 0], size: 0.1}]\n",
        "within the collision clearance",
    ),
    (
        "start: [0, 0]\ngoal: [1, 2]\nobstacles: [{kind: box, center: [12, 0]}]\n",
        "outside the field",
    ),
    ("start: [0, 0]\ngoal: [1, 2]\nparams: {num_cylinders: 3}\n", "the scene itself sets this"),
    ("start: [0, 0]\ngoal: [1, 2]\nparams: {max_stepz: 3}\n", "max_stepz"),
    ("start: [0, 0]\ngoal: [1, 2]\nbase: nowhere\n", "unknown scenario 'nowhere'"),
    ("start: [0, 0\n", "not valid YAML at line"),
    ("- 1\n- 2\n", "expected a mapping"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_bad_scene_files_get_one_line_naming_the_field(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(SceneError, match=message) as err:
        make_env(str(path))
    assert "\n" not in str(err.value)
    with pytest.raises(SceneError, match="no such scene file"):
        read_scene(tmp_path / "missing.yaml")


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    """60 episodes of dynamic-1 (moving boxes and cylinders), saved and loaded back."""
    suite = suite_lib.draw("dynamic-1", seed=4, episodes=60)
    path = suite_lib.save(suite, tmp_path_factory.mktemp("suite") / "d1.npz")
    return suite, path


@pytest.mark.slow
@pytest.mark.bits
def test_a_suite_evaluates_as_the_drawn_episodes_of_its_seed(drawn, policy, tmp_path):
    suite, path = drawn
    loaded = suite_lib.load(path)
    assert len(loaded) == 60 and loaded.meta == suite.meta
    for a, b in zip(jax.tree.leaves(suite.scenes), jax.tree.leaves(loaded.scenes), strict=True):
        np.testing.assert_array_equal(a, b)
    env, params = make_env("dynamic-1", state_space=policy.state_space)
    want = run_episodes(policy, env, params, eval_key(4), 60)
    got = suite_lib.run(policy, loaded)
    # On the host, in batches of 32 (the last padded to the same program); the policy
    # compiled on its own.
    act = jax.jit(lambda p, obs: p(obs))
    host = run_scenes_host(
        lambda obs: np.asarray(act(policy, obs)),
        env,
        loaded.params_for(policy.state_space),
        loaded.scenes,
        batch=32,
    )
    assert set(np.unique(want["outcome"])) <= {1, 2, 3}
    for k in ("outcome", "length", "path_length", "ret"):
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    # The host loop computes the policy outside the compiled loop, where XLA rounds it
    # differently: a marginal flight may end a step apart, nothing more.
    assert np.sum(host["outcome"] != want["outcome"]) <= 1
    assert np.sum(host["length"] != want["length"]) <= 3
    assert np.abs(host["length"] - want["length"]).max() <= 5
    # The command line reports the same figures.
    from navjax.evaluate import main, metrics

    out = tmp_path / "m.json"
    run = str(ROOT / "results" / "default-run")
    assert main(["--run", run, "--suite", str(path), "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    expect = metrics(want["outcome"], want["length"], want["path_length"])
    assert figures["Rs"] == expect["Rs"] and figures["episodes"] == 60


def test_an_episode_of_a_suite_is_a_scene_file(drawn, tmp_path):
    suite, path = drawn
    out = tmp_path / "e3.yaml"
    assert suite_lib.main(["show", str(path), "--episode", "3", "--yaml", str(out)]) == 0
    env, params = make_env(str(out))
    _, state = jax.jit(env.reset)(jax.random.key(0), params)
    ob = suite.scenes.obstacles
    active = np.asarray(ob.active[3])
    np.testing.assert_array_equal(np.asarray(state.obstacles.center), ob.center[3][active])
    np.testing.assert_array_equal(np.asarray(state.obstacles.velocity), ob.velocity[3][active])
    np.testing.assert_array_equal(np.asarray(state.goal), suite.scenes.goal[3])
    assert float(state.yaw) == float(suite.scenes.heading[3])
    assert params.max_steps == suite.params.max_steps


def test_torn_and_foreign_suite_files_get_one_line(drawn, tmp_path, capsys):
    _, path = drawn
    torn = tmp_path / "torn.npz"
    torn.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, x=np.zeros(3))
    cases = [
        (torn, "not a readable suite file"),
        (foreign, "not a navjax suite"),
        (tmp_path / "none.npz", "no such suite file"),
    ]
    for bad, message in cases:
        with pytest.raises(suite_lib.SuiteError, match=message):
            suite_lib.load(bad)
        assert suite_lib.main(["show", str(bad)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1 and message in err
    arrays = dict(np.load(path))
    meta = arrays.pop("meta")
    arrays["center"] = arrays["center"][:, :5]
    with pytest.raises(suite_lib.SuiteError, match="array 'center' has shape"):
        suite_lib.from_arrays(arrays, json.loads(str(meta)))


@pytest.mark.slow
@pytest.mark.bits
def test_the_committed_suites_are_the_paper_scenes():
    suites = {s: suite_lib.load(ROOT / "suites" / f"{s}.npz") for s in PAPER_SCENES}
    for scene, suite in suites.items():
        assert suite.meta["scenario"] == scene and len(suite) == 1000
        _, params = make_env(scene)
        active = np.asarray(suite.scenes.obstacles.active)
        assert active.shape[1] == params.max_obstacles
        assert active.sum(1).max() == params.num_cylinders + params.num_boxes
    # Today's generator draws the stored episodes of a seed again, bit for bit.
    stored = suites["dynamic-5"]
    again = suite_lib.draw("dynamic-5", seed=stored.meta["seed"], episodes=1000)
    for a, b in zip(jax.tree.leaves(again.scenes), jax.tree.leaves(stored.scenes), strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_config_takes_a_scene_file_and_names_a_bad_one(tmp_path):
    from navjax import config as config_lib

    path = tmp_path / "s.yaml"
    path.write_text(SCENE)
    cfg = config_lib.load(None, [f"env.scenario={path}"])
    assert resolve(cfg).params.scene is not None
    with pytest.raises(config_lib.ConfigError, match=r"env.scenario: .*no such scene file"):
        config_lib.load(None, [f"env.scenario={tmp_path / 'none.yaml'}"])
