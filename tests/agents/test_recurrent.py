"""The recurrent SAC (``agent.gru``): its n-step targets, resets inside an unroll, its
updates, and a run of it: the replay's stored hidden states, resume, export, refusals."""

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax import config, training
from navjax.agents.recurrent import RecurrentSAC, Step
from navjax.policy import RecurrentPolicy

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
OBS = 6
GRU = ["agent.gru=8", "agent.seq_len=4", "agent.burn_in=2", "agent.n_step=2"]


def test_n_step_targets_stop_at_an_episodes_end():
    agent = RecurrentSAC(units=4, seq_len=3, burn_in=0, n_step=2, gamma=0.5)
    reward = jnp.array([1.0, 2.0, 3.0, 4.0])[:, None]
    value = jnp.array([10.0, 20.0, 30.0, 40.0])[:, None]
    done = jnp.array([0.0, 1.0, 0.0, 0.0])[:, None]
    # A timeout at position 1: the targets bootstrap from its next observation's value.
    targets = jax.jit(agent._targets)
    timeout = targets(reward, jnp.zeros_like(done), done, value)[:, 0]
    np.testing.assert_allclose(
        timeout, [1 + 0.5 * 2 + 0.25 * 20, 2 + 0.5 * 20, 3 + 0.5 * 4 + 0.25 * 40]
    )
    # A collision there: no bootstrap past it.
    crash = targets(reward, done, done, value)[:, 0]
    np.testing.assert_allclose(crash, [1 + 0.5 * 2, 2, 3 + 0.5 * 4 + 0.25 * 40])


def test_an_episode_start_forgets_what_came_before():
    agent = RecurrentSAC(units=8, seq_len=4, burn_in=0)
    state = jax.jit(agent.init, static_argnums=1)(jax.random.key(0), OBS)
    enc = state.critic["encoder"]
    obs = jax.random.normal(jax.random.key(1), (5, 2, OBS))
    carries = jax.random.normal(jax.random.key(2), (2, 2, 8))
    first = jnp.zeros((5, 2)).at[2].set(1.0)
    unroll = jax.jit(agent._unroll)
    a, b = (unroll(enc, c, obs, first) for c in carries)
    # Before the episode's start the states differ with where they came from; from it on
    # they do not.
    assert np.abs(a[:2] - b[:2]).min() > 0
    np.testing.assert_array_equal(a[2:], b[2:])
    # The policy remembers: the same observation after other ones acts otherwise.
    params = agent.actor_params(state)
    step = jax.jit(agent.policy_step)
    c0 = agent.initial_carry(2)
    _, c1 = step(params, c0, obs[0])
    fresh, _ = step(params, c0, obs[1])
    later, _ = step(params, c1, obs[1])
    assert np.abs(np.asarray(fresh - later)).max() > 1e-4


def sequence_batch(agent, n=8, seed=0):
    k = jax.random.split(jax.random.key(seed), 5)
    shape = (n, agent.sequence_length)
    done = (jax.random.uniform(k[3], shape) < 0.1).astype(jnp.float32)
    return Step(
        obs=jax.random.normal(k[0], (*shape, OBS)),
        action=jax.random.uniform(k[1], (*shape, 2), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], shape),
        next_obs=jax.random.normal(k[4], (*shape, OBS)),
        terminal=done * (jnp.arange(shape[1]) % 2 == 0),
        done=done,
        first=jnp.concatenate([jnp.ones((n, 1)), done[:, :-1]], axis=1),
        carry=jnp.zeros((*shape, agent.units)),
    )


def test_updates_fit_a_fixed_batch_of_sequences():
    agent = RecurrentSAC(units=8, seq_len=4, burn_in=2, n_step=2, hidden=(32, 32), critic_lr=1e-3)
    state = jax.jit(agent.init, static_argnums=1)(jax.random.key(0), OBS)
    batch = jax.jit(sequence_batch, static_argnums=0)(agent)

    @jax.jit
    def run(state):
        def one(s, k):
            return agent.update(s, batch, k)

        return jax.lax.scan(one, state, jax.random.split(jax.random.key(1), 300))

    new, metrics = run(state)
    loss = np.asarray(metrics["critic_loss"])
    assert np.isfinite(loss).all() and all(
        np.isfinite(np.asarray(v)).all() for v in metrics.values()
    )
    assert loss[-20:].mean() < 0.5 * loss[:20].mean()
    # The torso learns (from the critics) and its target copy follows it.
    moved = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), new.critic, state.critic)
    assert min(jax.tree.leaves(moved["encoder"])) > 0
    lag = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), new.target_critic, new.critic)
    assert max(jax.tree.leaves(lag)) > 0
    assert int(new.steps) == 300


def smoke(tmp_path, *overrides, chunks=4):
    return config.load(
        CONFIGS / "smoke.yaml",
        [
            f"run_dir={tmp_path}",
            f"train.total_env_steps={400 * chunks}",
            "train.checkpoint_every=1",
            "train.eval_episodes=10",
            *GRU,
            *overrides,
        ],
    )


def quiet(**kw):
    return dict(progress=False, say=lambda m: None, **kw)


class StopAt(training.Sink):
    def __init__(self, chunk):
        self.at = chunk

    def chunk(self, run, recs):
        if recs[0]["chunk"] == self.at:
            raise KeyboardInterrupt


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return training.train(smoke(tmp_path_factory.mktemp("gru")), **quiet())


def test_the_replay_holds_each_steps_hidden_state(reference):
    """What the trainer stores: before each step the torso's state after the step
    before, reset where an episode began; the episode's first flag; the true next
    observation. The hidden states are checked before the first update (the torso is
    still the initial one then), in the run's own compiled program."""
    from navjax.training import compiled

    trainer, init, chunk, pool = compiled.programs(smoke(reference.run_dir.parent))
    rs = jax.device_put(init(jnp.asarray([0])), compiled.home(trainer))
    encoder = jax.tree.map(lambda x: np.asarray(x[0]), rs.agent.critic["encoder"])
    fresh = pool(rs.key)
    rs = compiled.compiled_ahead(chunk, rs, fresh)(rs, fresh)[0]
    rs = jax.tree.map(lambda x: np.asarray(x[0]), rs)
    exp, agent = rs.buffer.experience, trainer.agent
    n = 200 // 8 + 1  # the steps acted before the first update (learning_starts 200)
    after = agent._read(encoder, exp.carry[:, : n - 1], exp.obs[:, : n - 1], exp.first[:, : n - 1])
    np.testing.assert_allclose(after, exp.carry[:, 1:n], rtol=1e-5, atol=1e-6)
    assert np.abs(exp.carry[:, n + 1] - exp.carry[:, 1]).max() > 0
    # The flags, over the whole run.
    full = jax.tree.map(lambda x: np.asarray(x[0]), reference.state)
    exp, n = full.buffer.experience, int(full.buffer.current_index)
    first, done = exp.first[:, :n], exp.done[:, :n]
    assert n == 200 and done.sum() > 0
    np.testing.assert_array_equal(first[:, 0], 1.0)
    np.testing.assert_array_equal(first[:, 1:], done[:, :-1])
    np.testing.assert_array_equal(full.memory["first"], done[:, -1])
    cont = done[:, :-1] == 0
    np.testing.assert_array_equal(exp.next_obs[:, : n - 1][cont], exp.obs[:, 1:n][cont])


def test_the_run_exports_a_policy_that_remembers(reference):
    policy = navjax.load_policy(reference.run_dir)
    assert isinstance(policy, RecurrentPolicy) and policy.state_space == "proposed"
    carry = policy.initial_carry(3)
    action, carry2 = policy.step(carry, jnp.zeros((3, 83)))
    assert action.shape == (3, 2) and carry2.shape == (3, 8)
    with pytest.raises(TypeError, match="recurrent policy remembers"):
        policy(jnp.zeros(83))
    # Loaded, it flies the run's own final evaluation (through the rollouts' memory).
    import json

    from navjax.evaluate import eval_key, evaluate

    cfg = smoke(reference.run_dir.parent)
    again = evaluate(policy, "train", eval_key(1_000_003), 10, **config.env_overrides(cfg))
    summary = json.loads((reference.run_dir / "summary.json").read_text())
    assert [again[k] for k in ("Rs", "Rc", "Rl")] == [
        summary["eval"][k] for k in ("Rs", "Rc", "Rl")
    ]
    assert again["episodes"] == 10


def test_an_interrupted_recurrent_run_resumes_bit_for_bit(reference, tmp_path):
    with pytest.raises(training.Interrupted):
        training.train(smoke(tmp_path), sinks=[StopAt(2)], **quiet())
    resumed = training.train(smoke(tmp_path), run_dir=tmp_path / "smoke", resume=True, **quiet())
    for x, y in zip(jax.tree.leaves(resumed.state), jax.tree.leaves(reference.state), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_onnx_refuses_a_recurrent_policy(reference):
    from navjax.interop.onnx import ExportError, to_onnx_model

    with pytest.raises(ExportError, match="recurrent .agent.gru=8.: ONNX export takes feed"):
        to_onnx_model(navjax.load_policy(reference.run_dir))


@pytest.mark.parametrize(
    "override, message",
    [
        ("agent.algo=td3", "agent.gru=8 is for agent.algo=sac, not 'td3'"),
        ("agent.crossq=true", "set agent.crossq=false"),
        ("agent.critic_bins=11", "set agent.critic_bins=0"),
        ("agent.buffer_size=32", "holds 4 steps per environment, fewer than a sampled"),
        ("agent.batch_size=2", "agent.batch_size=2 must be >= agent.seq_len=4"),
        ("agent.gru=-1", "agent.gru=-1 must be >= 0"),
        ("agent.burn_in=-1", "agent.burn_in=-1 must be >= 0"),
    ],
)
def test_bad_recurrent_settings_are_one_line(tmp_path, override, message):
    from navjax.spec import resolve

    with pytest.raises(config.ConfigError, match=message):
        resolve(smoke(tmp_path, override))


def test_the_torsos_init_is_orthogonal_without_a_lapack_call():
    """The GRU's recurrent kernels are orthogonal, made by matrix products alone: a QR
    (flax's orthogonal initialiser, a LAPACK call on the CPU) deadlocked XLA's CPU
    runtime inside the generalist's vmapped init."""
    import flax.linen as nn

    from navjax.agents.networks import orthogonal

    for shape in [(16, 16), (12, 4), (4, 12)]:
        q = np.asarray(jax.jit(orthogonal, static_argnums=1)(jax.random.key(3), shape))
        gram = q.T @ q if shape[0] >= shape[1] else q @ q.T
        np.testing.assert_allclose(gram, np.eye(min(shape)), atol=1e-5)
    agent = RecurrentSAC(units=8)
    state = jax.jit(agent.init, static_argnums=1)(jax.random.key(0), OBS)
    kernel = np.asarray(state.critic["encoder"]["params"]["cell"]["hn"]["kernel"])
    np.testing.assert_allclose(kernel.T @ kernel, np.eye(8), atol=1e-5)

    def lapack_calls(f, *args):
        text = jax.jit(f, static_argnums=1).lower(*args).compile().as_text()
        return re.findall(r'custom_call_target="[^"]*lapack[^"]*"', text)

    assert lapack_calls(agent.init, jax.random.key(0), OBS) == []
    # The check can see one: flax's initialiser compiles to a LAPACK call here.
    assert lapack_calls(nn.initializers.orthogonal(), jax.random.key(0), (8, 8))


ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "folder, label",
    [
        ("generalist-gru-seed0", "`agent.gru=64`"),
        ("generalist-gru-seed1", "`agent.gru=64`"),
        ("generalist-gru8-seed0", "`agent.gru=64 agent.seq_len=8`"),
        ("generalist-gru8-seed1", "`agent.gru=64 agent.seq_len=8`"),
    ],
)
def test_the_shipped_recurrent_generalists_are_the_docs_table(folder, label):
    """results/policies/generalist-gru*: recurrent policies whose final evaluation
    and held-out figures (results/generalise-gru.json) are the rows of
    docs/generalisation.md."""
    import json

    run = ROOT / "results" / "policies" / folder
    seed = int(folder[-1])
    policy = navjax.load_policy(run)
    assert isinstance(policy, RecurrentPolicy) and policy.agent.units == 64
    ev = json.loads((run / "summary.json").read_text())["eval"]
    rows = json.loads((ROOT / "results" / "generalise-gru.json").read_text())["rows"]
    name = run.name

    def mean(held_out):
        rs = [
            r["policies"][name]["Rs"] for r in rows if r["suite"].startswith("heldout/") == held_out
        ]
        return sum(rs) / len(rs)

    cup = next(r for r in rows if r["suite"] == "heldout/cup-wide")["policies"][name]["Rs"]
    lo, hi = ev["Rs"]["ci95"]
    row = (
        f"| {label} | {seed} | {ev['Rs']['value']:.1f} [{lo:.1f}, {hi:.1f}] | "
        f"{ev['Rc']['value']:.1f} | {ev['Rl']['value']:.1f} | {mean(True):.1f} | {cup:.1f} | "
        f"{mean(False):.1f} |"
    )
    assert row in (ROOT / "docs" / "generalisation.md").read_text()
