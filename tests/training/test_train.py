"""The fused training program: schedule, terminals, learning, seeds, and the chunk's
report of non-finite values. (Resume and checkpoints: test_runner, test_faults.)"""

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from navjax import classical, config, training
from navjax import train as train_lib
from navjax.training import n_step

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def smoke(**over):
    overrides = [f"{k}={v}" for k, v in over.items()]
    return config.load(CONFIGS / "smoke.yaml", overrides)


@pytest.fixture(scope="module")
def trainer():
    """The smoke config's compiled programs (vmapped over seeds), as the runner has them:
    shared with every other test of the session that trains the smoke config."""
    return training.programs(smoke())


def test_schedule_inside_the_compiled_program(trainer):
    t = trainer.trainer
    rs = trainer.init(jnp.asarray([0]))  # the runner's programs: its environments start
    pool = training.seed_state(trainer.pool(rs.key), 0)  # in the first chunk, from its pool
    rs, _ = t.start(training.seed_state(rs, 0), pool)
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
    t, init = trainer.trainer, trainer.init
    rs, m = trainer.next_chunk(init(jnp.asarray([0])))
    m = training.seed_state(jax.device_get(m), 0)
    # Nothing was NaN or infinite: every quantity checked reports -1.
    first = m.pop("first_nonfinite")
    assert {"critic_loss", "actor_loss", "alpha", "actor", "critic", "log_alpha"} <= set(first)
    assert all(int(v) == -1 for v in first.values())
    assert int(m["env_steps"]) == 8 * 50
    e = float(m["episode"])
    q = min(2 * e / t.params.episode_budget, 1.0)
    assert float(m["eps1"]) == pytest.approx(200 + 100 * q, rel=1e-5)
    assert float(m["eps2"]) == pytest.approx(0.5 + 0.5 * q, rel=1e-5)
    assert int(m["episodes"]) == int(m["successes"] + m["collisions"] + m["timeouts"])
    assert int(m["updates"]) == 50 - 200 // 8 + 1  # one per iteration once learning starts


def test_the_pools_shapes_are_read_off_the_state(trainer):
    """What the runner compiles the chunk for, before the pool's program has traced."""
    for seeds in ([0], [0, 1]):
        state = jax.eval_shape(trainer.init, jnp.asarray(seeds))
        drawn = jax.eval_shape(trainer.pool, state.key)
        read = trainer.trainer.pool_shapes(state)
        assert jax.tree.structure(read) == jax.tree.structure(drawn)
        for a, b in zip(jax.tree.leaves(read), jax.tree.leaves(drawn), strict=True):
            assert (a.shape, a.dtype) == (b.shape, b.dtype)


def test_the_chunks_own_xla_level(monkeypatch):
    from navjax.training import compiled
    from navjax.training.errors import BadInput

    monkeypatch.setenv("NAVJAX_CHUNK_XLA_LEVEL", "1")
    assert compiled.chunk_compiler_options() == {"xla_backend_optimization_level": 1}
    monkeypatch.delenv("NAVJAX_CHUNK_XLA_LEVEL")
    assert compiled.chunk_compiler_options() is None
    monkeypatch.setenv("NAVJAX_CHUNK_XLA_LEVEL", "fast")
    with pytest.raises(BadInput, match=r"NAVJAX_CHUNK_XLA_LEVEL='fast': expected an XLA level"):
        compiled.chunk_compiler_options()


def test_without_a_pool_the_chunk_takes_none():
    t = train_lib.make_train(smoke(**{"train.reset_pool": 0}))
    assert t.pool_size == 0 and t.pool(jnp.zeros(2, jnp.uint32)) is None
    assert t.pool_shapes(jax.eval_shape(t.init, jax.random.key(0))) is None
    with pytest.raises(ValueError, match="train.reset_pool=0 draws each reset in the chunk"):
        t.chunk(None, object())
    # The pool is at most the resets a chunk can have: one per environment and iteration.
    assert train_lib.make_train(smoke()).pool_size == 8 * (50 + 1)


def stored(rs):
    """The transitions in the buffer so far (flashbax keeps them on a time axis)."""
    n = int(rs.env_steps)
    return jax.tree.map(lambda x: np.asarray(x[0, :n]), rs.buffer.experience)


@pytest.mark.slow
def test_terminal_flags_in_the_buffer():
    # Every episode times out after one step: nothing is terminal, all bootstrap.
    # No updates: the buffer is what is tested, and the programs compile in half the time.
    t = train_lib.make_train(smoke(**{"env.params.max_steps": 1, "train.updates_per_iter": 0}))
    rs0 = jax.jit(t.init)(jax.random.key(0))
    pool = jax.jit(t.pool)(rs0.key)
    rs, m = jax.jit(t.chunk)(rs0, pool)
    exp = stored(rs)
    assert int(m["timeouts"]) == 400 and exp.terminal.max() == 0.0
    # The 8 first episodes and 400 resets (8 environments x 50 iterations) from a pool
    # of 408, in order: the last iteration's 8 are its last 8 entries.
    assert t.pool_size == 408
    np.testing.assert_array_equal(
        rs.env_state.obstacles.center, pool.state.obstacles.center[:, 400:]
    )
    # The stored next observation is the true one, not the next episode's first.
    assert np.abs(exp.next_obs - exp.obs).max() > 0
    # A cylinder 0.15 m from the start: every episode collides at once, all terminal.
    t = train_lib.make_train(
        smoke(
            **{
                "env.params.obstacle_region": "[0.3,0.31,-0.01,0.01]",
                "env.params.start_clearance": 0.0,
                "env.params.num_boxes": 0,
                "train.updates_per_iter": 0,
            }
        )
    )
    rs, m = jax.jit(t.chunk)(jax.jit(t.init)(jax.random.key(0)))
    exp = stored(rs)
    assert int(m["collisions"]) == 400 and exp.terminal.min() == 1.0


def test_the_pure_train_function_vmaps_over_seeds():
    """``jax.vmap(make_train(cfg))`` is one program over seeds (traced, not run: the
    runner trains seeds this way, and its tests run it)."""
    t = train_lib.make_train(smoke(**{"train.total_env_steps": 800}))
    rs, metrics = jax.eval_shape(jax.vmap(t), jax.random.split(jax.random.key(0), 3))
    assert metrics["env_steps"].shape == (3, t.num_chunks)
    assert all(x.shape[0] == 3 for x in jax.tree.leaves(rs))


@pytest.mark.slow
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

    untrained = rate(t.agent.actor_params(t.agent.init(jax.random.key(0), t.obs_size)))
    trained = rate(t.agent.actor_params(rs.agent))
    assert trained >= 50.0 and trained >= untrained + 30.0, (untrained, trained)
    rates = np.asarray(metrics["successes"]) / np.maximum(np.asarray(metrics["episodes"]), 1)
    assert rates[-1] > rates[0]


@pytest.mark.slow
def test_n_step_transitions_stop_at_episode_ends():
    """The window's oldest entry becomes r_0 + g r_1 + ... up to n rewards or its
    episode's end, bootstrapping from the observation after the last of them."""
    n, gamma, envs, iters = 3, 0.9, 2, 9
    t = train_lib.make_train(
        smoke(**{"agent.n_step": n, "agent.gamma": gamma, "env.num_envs": envs})
    )
    rng = np.random.default_rng(0)
    rewards = rng.normal(size=(iters, envs)).astype(np.float32)
    done = np.zeros((iters, envs), bool)
    done[2, 0] = done[3, 0] = done[5, 1] = True  # env 0: a one-step episode at 3
    terminal = done & np.array([[True, False]])  # env 1's end is a timeout
    obs = rng.normal(size=(iters, envs, t.obs_size)).astype(np.float32)
    next_obs = rng.normal(size=(iters, envs, t.obs_size)).astype(np.float32)
    window = t.init(jax.random.key(0)).window
    step = jax.jit(functools.partial(n_step.push, n=n, gamma=gamma))
    for i in range(iters):
        tr = train_lib.Transition(
            obs[i], np.zeros((envs, 2), np.float32), rewards[i], next_obs[i], terminal[i] * 1.0
        )
        window, out = step(window, tr, done[i])
        first = i - n + 1
        if first < 0:
            continue
        for e in range(envs):
            ret, k = 0.0, 0
            while True:
                ret += gamma**k * rewards[first + k, e]
                if done[first + k, e] or k == n - 1:
                    break
                k += 1
            np.testing.assert_allclose(out.reward[e], ret, rtol=1e-6)
            np.testing.assert_allclose(out.discount[e], gamma ** (k + 1), rtol=1e-6)
            np.testing.assert_array_equal(out.obs[e], obs[first, e])
            np.testing.assert_array_equal(out.next_obs[e], next_obs[first + k, e])
            assert out.terminal[e] == terminal[first + k, e]


def test_one_step_runs_carry_no_window_and_store_no_discount():
    t = train_lib.make_train(smoke())
    rs = jax.eval_shape(t.init, jax.random.key(0))
    assert rs.window is None
    assert "discount" not in str(jax.tree_util.tree_structure(rs.buffer))


def test_n_step_writes_count_once_the_window_is_full():
    n = 3
    cfg = smoke(**{"agent.n_step": n, "train.updates_per_iter": 0})
    t = train_lib.make_train(cfg)
    rs, _ = jax.jit(t.chunk)(jax.jit(t.init)(jax.random.key(0)))
    iters, envs = cfg.train.iters_per_chunk, cfg.env.num_envs
    count = (iters - (n - 1)) * envs
    assert int(rs.buffer.current_index) == count
    discount = np.asarray(rs.buffer.experience.discount[0, :count])
    assert discount.min() > 0  # every counted write is a real n-step transition


@pytest.mark.slow
def test_guided_environments_fly_the_plan_follower():
    """With train.guide the first share of the environments fly the plan follower: their
    stored actions are its command at the stored observation, the others' are not, and
    the share falls linearly to none over the run's first guide_steps env steps. With
    agent.imitation the replay marks their transitions."""
    over = {"env.state_space": "plan", "train.guide": 0.5, "train.guide_steps": 3200}
    over["agent.imitation"] = 0.4
    t = train_lib.make_train(smoke(**over, **{"train.updates_per_iter": 0}))
    n = t.local_envs
    chunk, rs = jax.jit(t.chunk), jax.jit(t.init)(jax.random.key(0))
    for _ in range(2):
        rs, _ = chunk(rs)
    added = int(rs.buffer.current_index)
    assert added == 2 * t.cfg.train.iters_per_chunk * n == int(rs.env_steps)
    obs = np.asarray(rs.buffer.experience.obs.reshape(-1, t.obs_size)[:added])
    action = np.asarray(rs.buffer.experience.action.reshape(-1, 2)[:added])
    obs, action = obs.reshape(-1, n, t.obs_size), action.reshape(-1, n, 2)
    follower = np.asarray(jax.jit(lambda f, o: f(o))(classical.plan_follower(t.params), obs))
    # Env 3 is guided only at the first iteration (3 < 4 (1 - steps / 3200)).
    np.testing.assert_allclose(action[:, :3], follower[:, :3], atol=1e-4)
    same = np.isclose(action[:, 4:], follower[:, 4:], atol=1e-4).all(axis=-1)
    assert same.mean() < 0.01
    demo = np.asarray(rs.buffer.experience.demo.reshape(-1)[:added]).reshape(-1, n)
    share = 0.5 * n * np.clip(1 - np.arange(len(demo)) * n / 3200, 0, 1)
    np.testing.assert_array_equal(demo, np.arange(n)[None] < share[:, None])
    guided = jax.jit(t._guided)
    marker = jnp.full((n, 2), 7.0)  # not a command: the follower's lie in [-1, 1]
    for steps, count in ((0, 4), (1600, 2), (3200, 0), (9600, 0)):
        out, mask = guided(rs.replace(env_steps=jnp.int32(steps)), marker)
        first = [True] * count + [False] * (n - count)
        assert (np.asarray(out) != 7.0).all(axis=1).tolist() == first == mask.tolist()


def test_with_guide_movers_off_the_policy_flies_the_moving_scenes():
    over = {"env.state_space": "plan", "train.guide": 1.0, "train.guide_movers": False}
    t = train_lib.make_train(smoke(**over))
    rs = jax.jit(t.first)(jax.random.key(0))
    obstacles = rs.env_state.obstacles
    assert not np.any(obstacles.velocity)  # the smoke scene stands still
    moving = np.arange(t.local_envs) % 2 == 1
    velocity = obstacles.velocity.at[0, moving].set(0.1)  # slot-major: slot 0 moves
    env_state = rs.env_state.replace(obstacles=obstacles.replace(velocity=velocity))
    marker = jnp.full((t.local_envs, 2), 7.0)
    out = np.asarray(jax.jit(t._guided)(rs.replace(env_state=env_state), marker)[0])
    assert (out != 7.0).all(axis=1).tolist() == (~moving).tolist()


def test_the_penalty_curriculum_rises_from_its_share_to_the_penalties():
    from navjax.training import curriculum

    t = smoke(**{"train.penalty_from": 0.1, "train.penalty_steps": 1000}).train
    params = train_lib.make_train(smoke()).params
    for steps, scale in ((0, 0.1), (500, 0.55), (1000, 1.0), (5000, 1.0)):
        p = curriculum.penalties(t, params, jnp.int32(steps))
        np.testing.assert_allclose(p.near_penalty, scale * params.near_penalty, rtol=1e-6)
        np.testing.assert_allclose(p.warn_penalty, scale * params.warn_penalty, rtol=1e-6)
        assert p.collision_penalty == params.collision_penalty
    assert curriculum.penalties(smoke().train, params, jnp.int32(0)) is params


@pytest.mark.slow
def test_the_training_reward_pays_the_curriculums_penalties():
    """A chunk trained at the start of a curriculum from none stores the rewards of the
    same chunk with no proximity penalties, and not those with them; the trajectories
    are the same. (The penalties reach out to 3.4 m here, so that they pay often.)"""
    near = {"env.params.near_distance": 3.0, "env.params.warn_distance": 3.4}
    stored = {}
    for name, over in (
        ("curriculum", {"train.penalty_from": 0.0, "train.penalty_steps": 10**9}),
        ("none", {"env.params.near_penalty": 0.0, "env.params.warn_penalty": 0.0}),
        ("full", {}),
    ):
        t = train_lib.make_train(smoke(**near, **over, **{"train.updates_per_iter": 0}))
        rs, _ = jax.jit(t.chunk)(jax.jit(t.init)(jax.random.key(0)))
        added = int(rs.buffer.current_index)
        e = rs.buffer.experience
        stored[name] = [np.asarray(x.reshape(-1, *x.shape[2:])[:added]) for x in (e.obs, e.reward)]
    (obs_c, reward_c), (obs_n, reward_n), (obs_f, reward_f) = stored.values()
    np.testing.assert_array_equal(obs_c, obs_n)
    np.testing.assert_array_equal(obs_c, obs_f)
    np.testing.assert_allclose(reward_c, reward_n, atol=1e-3)
    assert (reward_f < reward_n - 0.1).mean() > 0.1
