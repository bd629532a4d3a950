"""The fused training program and the command: schedule, terminals, smoke run,
learning, bit-exact resume, seeds, and bad configs."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from navjax import checkpoint, config
from navjax import train as train_lib

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def smoke(**over):
    overrides = [f"{k}={v}" for k, v in over.items()]
    return config.load(CONFIGS / "smoke.yaml", overrides)


@pytest.fixture(scope="module")
def trainer():
    t = train_lib.make_train(smoke())
    return t, jax.jit(t.init), jax.jit(t.chunk)


def leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_schedule_inside_the_compiled_program(trainer):
    t, init, _ = trainer
    rs = init(jax.random.key(0))
    e_max = t.params.episode_budget

    @jax.jit
    def coefficients(rs, episode):
        # The training step with a traced episode counter: the schedule lives in the graph.
        params = t.params.replace(episode=episode)
        action = jnp.zeros((t.cfg.env.num_envs, 2))  # 0.25 m/s straight on
        _, _, _, _, info = t.venv.step(jax.random.key(1), rs.env_state, action, params)
        before = jnp.linalg.norm(rs.env_state.goal - rs.env_state.pos, axis=-1)
        eps1 = info["r_dis"] / (before - info["goal_distance"])
        return eps1[0], -info["r_step"][0]

    # (eps1, eps3) at E = 0, E_max/4, E_max/2, E_max (SPEC 5, dynamic schedule).
    expected = {0.0: (200, 1.0), e_max / 4: (250, 0.75), e_max / 2: (300, 0.5), e_max: (300, 0.5)}
    for episode, (eps1, eps3) in expected.items():
        got1, got3 = coefficients(rs, jnp.float32(episode))
        assert float(got1) == pytest.approx(eps1, rel=1e-3)
        assert float(got3) == pytest.approx(eps3, rel=1e-6)


def test_chunk_summary_reports_the_schedule_and_counts(trainer):
    t, init, chunk = trainer
    rs, m = chunk(init(jax.random.key(0)))
    m = jax.device_get(m)
    assert int(m["env_steps"]) == 8 * 50
    e = float(m["episode"])
    q = min(2 * e / t.params.episode_budget, 1.0)
    assert float(m["eps1"]) == pytest.approx(200 + 100 * q, rel=1e-5)
    assert float(m["eps2"]) == pytest.approx(0.5 + 0.5 * q, rel=1e-5)
    assert int(m["episodes"]) == int(m["successes"] + m["collisions"] + m["timeouts"])
    assert int(m["updates"]) == 50 - 200 // 8 + 1  # one per iteration once learning starts


def stored(rs):
    """The transitions in the buffer so far (flashbax keeps them on a time axis)."""
    n = int(rs.env_steps)
    return jax.tree.map(lambda x: np.asarray(x[0, :n]), rs.buffer.experience)


def test_terminal_flags_in_the_buffer():
    # Every episode times out after one step: nothing is terminal, all bootstrap.
    t = train_lib.make_train(smoke(**{"env.params.max_steps": 1}))
    rs, m = jax.jit(t.chunk)(jax.jit(t.init)(jax.random.key(0)))
    exp = stored(rs)
    assert int(m["timeouts"]) == 400 and exp.terminal.max() == 0.0
    # The stored next observation is the true one, not the next episode's first.
    assert np.abs(exp.next_obs - exp.obs).max() > 0
    # A cylinder 0.15 m from the start: every episode collides at once, all terminal.
    t = train_lib.make_train(
        smoke(
            **{
                "env.params.obstacle_region": "[0.3,0.31,-0.01,0.01]",
                "env.params.start_clearance": 0.0,
                "env.params.num_boxes": 0,
            }
        )
    )
    rs, m = jax.jit(t.chunk)(jax.jit(t.init)(jax.random.key(0)))
    exp = stored(rs)
    assert int(m["collisions"]) == 400 and exp.terminal.min() == 1.0


def test_smoke_run_writes_everything(tmp_path):
    cfg = smoke(run_dir=str(tmp_path))
    assert train_lib.run(cfg, progress=False) == 0
    run = tmp_path / "smoke"
    assert config.to_dict(config.load(run / "config.yaml")) == config.to_dict(cfg)
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["chunk"] for m in lines] == [1, 2, 3, 4]
    assert lines[-1]["env_steps"] == 1600
    assert list((run / "tb").iterdir())
    assert checkpoint.latest_step(run) == 4
    assert (run / "policy" / "actor" / "_CHECKPOINT_METADATA").is_file()
    assert (run / "policy" / "config.yaml").is_file()
    summary = json.loads((run / "summary.json").read_text())
    ev = summary["eval"]
    assert ev["episodes"] == 20
    assert ev["Rs"]["value"] + ev["Rc"]["value"] + ev["Rl"]["value"] == pytest.approx(100)
    # A second run of the same name never overwrites the first.
    assert train_lib.run(cfg, progress=False) == 0
    assert (tmp_path / "smoke-1" / "metrics.jsonl").is_file()


def test_resume_is_bit_exact(tmp_path, trainer):
    t, init, chunk = trainer
    straight = init(jax.random.key(0))
    for _ in range(4):
        straight, _ = chunk(straight)

    rs = init(jax.random.key(0))
    for _ in range(2):
        rs, _ = chunk(rs)
    mgr = checkpoint.manager(tmp_path)
    checkpoint.save(mgr, 2, rs)
    del rs
    step, resumed = checkpoint.restore(tmp_path, jax.eval_shape(init, jax.random.key(0)))
    assert step == 2
    for _ in range(2):
        resumed, _ = chunk(resumed)
    leaves_equal(resumed.agent, straight.agent)
    leaves_equal(resumed.buffer, straight.buffer)
    leaves_equal(resumed.key, straight.key)


def test_command_resume(tmp_path):
    cfg = smoke(
        run_dir=str(tmp_path), **{"train.total_env_steps": 800, "train.checkpoint_every": 1}
    )
    assert train_lib.run(cfg, progress=False) == 0
    run = tmp_path / "smoke"
    # Ask for more steps by editing the saved config, then resume: two more chunks.
    text = (
        (run / "config.yaml").read_text().replace("total_env_steps: 800", "total_env_steps: 1600")
    )
    (run / "config.yaml").write_text(text)
    assert train_lib.main(["--resume", str(run), "--no-progress"]) == 0
    chunks = [json.loads(x)["chunk"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert chunks == [1, 2, 3, 4]
    # Records past the checkpoint resumed from are dropped, not duplicated.
    with (run / "metrics.jsonl").open("a") as f:
        f.write(json.dumps({"chunk": 5}) + "\n")
    text = (
        (run / "config.yaml").read_text().replace("total_env_steps: 1600", "total_env_steps: 2000")
    )
    (run / "config.yaml").write_text(text)
    assert train_lib.main(["--resume", str(run), "--no-progress"]) == 0
    chunks = [json.loads(x)["chunk"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert chunks == [1, 2, 3, 4, 5]


def test_resume_errors(tmp_path, capsys):
    assert train_lib.main(["--resume", str(tmp_path / "nothing")]) == 2
    assert "no config.yaml" in capsys.readouterr().err
    cfg = smoke(run_dir=str(tmp_path))
    run = tmp_path / "smoke"
    run.mkdir()
    (run / "config.yaml").write_text(config.to_yaml(cfg))
    assert train_lib.main(["--resume", str(run), "--no-progress"]) == 2
    assert "no checkpoints" in capsys.readouterr().err


def test_seeds_vmap_in_one_program():
    t = train_lib.make_train(smoke(**{"train.total_env_steps": 800}))
    rs, metrics = jax.jit(jax.vmap(t))(jax.random.split(jax.random.key(0), 2))
    assert metrics["env_steps"].shape == (2, t.num_chunks)
    w = jax.tree.leaves(rs.agent.actor)[0]
    assert w.shape[0] == 2 and not np.allclose(w[0], w[1])


@pytest.mark.parametrize(
    "args,match",
    [
        (["agent.batchsize=3"], "agent.batchsize"),
        (["agent.batch_size=x"], "agent.batch_size"),
        (["agent.buffer_size=-1"], "agent.buffer_size=-1 must be >= 1"),
        (["agent.batch_size=9000"], "agent.batch_size=9000 exceeds agent.buffer_size=4096"),
        (["env.num_envs=0"], "env.num_envs=0 must be >= 1"),
        (["env.reward_schedule=nope"], "env.reward_schedule='nope' must be one of"),
        (["--config", "missing.yaml"], "does not exist"),
    ],
)
def test_bad_configs_exit_cleanly_and_write_nothing(tmp_path, capsys, args, match):
    if "--config" not in args:
        args = ["--config", str(CONFIGS / "smoke.yaml"), f"run_dir={tmp_path}", *args]
    assert train_lib.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and match in err and "\n" not in err
    assert list(tmp_path.iterdir()) == []


def test_short_training_on_an_easy_scene_learns():
    """Ten obstacles, 32k steps (about 20 s): the policy must beat the untrained one."""
    from navjax.evaluate import evaluate

    cfg = smoke(
        **{
            "env.num_envs": 16,
            "env.params.num_cylinders": 5,
            "env.params.num_boxes": 5,
            "env.episode_budget": 200,
            "agent.hidden": "[64,64]",
            "agent.batch_size": 128,
            "agent.buffer_size": 100000,
            "train.total_env_steps": 32000,
            "train.learning_starts": 2000,
            "train.updates_per_iter": 2,
            "train.iters_per_chunk": 250,
        }
    )
    t = train_lib.make_train(cfg)
    rs, metrics = jax.jit(t)(jax.random.key(0))
    scene = dict(num_cylinders=5, num_boxes=5)

    def rate(actor):
        policy = jax.tree_util.Partial(t.agent.policy, actor)
        return evaluate(policy, "train", jax.random.key(7), 200, **scene)["Rs"]["value"]

    untrained = rate(t.agent.actor_params(t.init(jax.random.key(0)).agent))
    trained = rate(t.agent.actor_params(rs.agent))
    assert trained >= 50.0 and trained >= untrained + 30.0, (untrained, trained)
    rates = np.asarray(metrics["successes"]) / np.maximum(np.asarray(metrics["episodes"]), 1)
    assert rates[-1] > rates[0]
