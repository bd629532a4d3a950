"""The learners on fixed batches: losses, targets, temperature, policy delay."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from navjax.agents import DDPG, SAC, TD3, Transition
from navjax.agents.common import td_target

OBS = 12


@functools.partial(jax.jit, static_argnums=0)
def _init(agent, key):
    return agent.init(key, OBS, 2)


def init(agent, seed=0):
    """The learner's state, its init compiled as one program per learner config (op by
    op, each init compiles some 60 programs of one operation)."""
    return _init(agent, jax.random.key(seed))


@jax.jit
def _batch(key, terminal):
    k = jax.random.split(key, 4)
    n = terminal.shape[0]
    return Transition(
        obs=jax.random.normal(k[0], (n, OBS)),
        action=jax.random.uniform(k[1], (n, 2), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], (n,)),
        next_obs=jax.random.normal(k[3], (n, OBS)),
        terminal=terminal,
    )


def gap(a, b) -> float:
    """The largest difference of two arrays, in NumPy (no program to compile)."""
    return float(np.abs(np.asarray(a) - np.asarray(b)).max())


def fixed_batch(n=64, seed=0):
    return _batch(jax.random.key(seed), (np.arange(n) % 5 == 0).astype(np.float32))


AGENTS = {
    "sac": SAC(hidden=(32, 32)),
    "td3": TD3(hidden=(32, 32)),
    "ddpg": DDPG(hidden=(32, 32)),
}


# Every other transition of the batch flown by a guide (`Transition.demo`).
DEMO = (np.arange(64) % 2 == 0).astype(np.float32)
# SAC imitating the guide's transitions, unfiltered (the batch's Q are small, so the
# weight, in units of their mean |Q|, is large).
IMITATING = SAC(hidden=(32, 32), imitation=10.0, imitation_filter=False)


@pytest.fixture(scope="module")
def trained():
    """Each learner after 300 updates on one fixed batch, with its metric history; and
    `IMITATING` as "imitating", on the batch with `DEMO`."""
    out = {}
    for name, agent in {**AGENTS, "imitating": IMITATING}.items():
        batch = fixed_batch()
        if name == "imitating":
            batch = batch._replace(demo=jnp.asarray(DEMO))
        state0 = init(agent, 1)

        def run(state, agent=agent, batch=batch):
            def body(s, k):
                return agent.update(s, batch, k)

            return jax.lax.scan(body, state, jax.random.split(jax.random.key(2), 300))

        state, history = jax.jit(run)(state0)
        out[name] = (agent, state0, state, history)
    return out


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_critic_loss_decreases_on_a_fixed_batch(trained, name):
    _, _, _, history = trained[name]
    loss = np.asarray(history["critic_loss"])
    assert loss[-20:].mean() < 0.5 * loss[:5].mean(), (loss[:5], loss[-20:])


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_actions_in_range(trained, name):
    agent, _, state, _ = trained[name]
    obs = fixed_batch().obs
    for a in (
        agent.act(state, obs, jax.random.key(3)),
        agent.policy(agent.actor_params(state), obs),
    ):
        assert a.shape == (64, 2)
        assert float(np.abs(np.asarray(a)).max()) <= 1.0


def test_imitation_pulls_the_actors_mean_to_the_guides_actions_where_it_flew(trained):
    batch = fixed_batch()

    def distance(name):
        agent, _, state, _ = trained[name]
        mean = agent.policy(state.actor, batch.obs)
        return ((np.asarray(mean) - np.asarray(batch.action)) ** 2).sum(-1)

    plain, imitating = distance("sac"), distance("imitating")
    guided = DEMO == 1
    assert imitating[guided].mean() < 0.25 * plain[guided].mean()
    assert imitating[guided].mean() < 0.25 * imitating[~guided].mean()
    history = trained["imitating"][3]
    assert np.all(np.asarray(history["imitated"]) == 1.0)  # unfiltered: every one counts
    assert "imitated" not in trained["sac"][3]


def test_the_filter_counts_a_guides_action_where_the_critics_value_it_above_the_actors():
    agent = SAC(hidden=(32, 32), imitation=0.5)
    state = init(agent, 3)
    batch = fixed_batch()._replace(demo=jnp.asarray(DEMO))

    @jax.jit
    def parts(state):
        own = agent.policy(state.actor, batch.obs)
        q_guide = agent._q(state.critic, batch.obs, batch.action)[0].min(0)
        q_own = agent._q(state.critic, batch.obs, own)[0].min(0)
        return own, q_guide, q_own, agent._imitation(state.critic, batch, own, q_own)

    own, q_guide, q_own, (loss, kept) = jax.tree.map(np.asarray, parts(state))
    counted = (DEMO == 1) & (q_guide > q_own)
    assert 0 < counted.sum() < DEMO.sum()  # at its start the filter splits the guide's
    assert kept == pytest.approx(counted.sum() / DEMO.sum())
    error = ((own - np.asarray(batch.action)) ** 2).sum(-1)
    want = 0.5 * np.abs(q_own).mean() * (counted * error).mean()
    assert loss == pytest.approx(want, rel=1e-5)


def test_sac_target_moves_by_tau():
    agent = AGENTS["sac"]
    s0 = init(agent)
    s1, _ = jax.jit(agent.update)(s0, fixed_batch(), jax.random.key(1))
    expected = jax.tree.map(
        lambda t, o: (1 - agent.tau) * np.asarray(t) + agent.tau * np.asarray(o),
        s0.target_critic,
        s1.critic,
    )
    for got, want in zip(jax.tree.leaves(s1.target_critic), jax.tree.leaves(expected), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    moved = [
        gap(a, b)
        for a, b in zip(
            jax.tree.leaves(s1.target_critic), jax.tree.leaves(s0.target_critic), strict=True
        )
    ]
    assert max(moved) > 0


@pytest.mark.parametrize("target_entropy,direction", [(-2.0, -1), (10.0, +1)])
def test_sac_temperature_moves_toward_the_entropy_target(target_entropy, direction):
    # A fresh tanh-Gaussian policy has entropy above -2 (alpha falls) and below 10
    # (alpha rises).
    agent = SAC(hidden=(32, 32), target_entropy=target_entropy, alpha_lr=1e-2)
    s = init(agent)
    step = jax.jit(agent.update)
    for i in range(20):
        s, m = step(s, fixed_batch(seed=i), jax.random.key(i))
    assert direction * (float(np.exp(np.asarray(s.log_alpha))) - 1.0) > 0.05


def test_td3_updates_its_actor_every_second_step():
    agent = AGENTS["td3"]
    s = init(agent)
    step = jax.jit(agent.update)
    changed = []
    for i in range(6):
        new, _ = step(s, fixed_batch(seed=i), jax.random.key(i))
        diff = max(
            gap(a, b)
            for a, b in zip(jax.tree.leaves(new.actor), jax.tree.leaves(s.actor), strict=True)
        )
        tdiff = max(
            gap(a, b)
            for a, b in zip(
                jax.tree.leaves(new.target_actor), jax.tree.leaves(s.target_actor), strict=True
            )
        )
        changed.append((diff > 0, tdiff > 0))
        s = new
    assert changed == [(True, True), (False, False)] * 3


def test_ddpg_updates_its_actor_every_step_with_one_critic():
    agent = AGENTS["ddpg"]
    s = init(agent)
    q = jax.jit(agent.critic_net.apply)(s.critic, fixed_batch().obs, fixed_batch().action)
    assert q.shape == (1, 64)
    step = jax.jit(agent.update)
    for i in range(3):
        new, _ = step(s, fixed_batch(seed=i), jax.random.key(i))
        assert any(
            gap(a, b) > 0
            for a, b in zip(jax.tree.leaves(new.actor), jax.tree.leaves(s.actor), strict=True)
        )
        s = new


def test_timeouts_bootstrap_and_terminals_do_not():
    reward, value, gamma = jnp.array([1.0, 1.0]), jnp.array([10.0, 10.0]), 0.99
    timeout, collision = 0.0, 1.0
    y = td_target(reward, jnp.array([timeout, collision]), gamma, value)
    np.testing.assert_allclose(y, [1.0 + 0.99 * 10.0, 1.0])


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_terminal_transitions_do_not_bootstrap_in_the_update(name):
    # Same batch, but one with all transitions terminal: the critic then regresses to
    # the bare reward, so its loss against r alone is smaller.
    agent = AGENTS[name]
    s = init(agent)
    batch = fixed_batch()
    big = batch._replace(next_obs=batch.next_obs * 0 + 5.0)  # would give large V(s')
    term = big._replace(terminal=jnp.ones(64))
    boot = big._replace(terminal=jnp.zeros(64))

    @jax.jit  # one program for both batches
    def fit(b):
        def body(st, k):
            return agent.update(st, b, k)

        st, _ = jax.lax.scan(body, s, jax.random.split(jax.random.key(1), 200))
        q = agent.critic_net.apply(st.critic, b.obs, b.action)[0]
        return jnp.abs(q - b.reward).mean()

    assert float(fit(term)) < float(fit(boot))


def test_n_step_discount_replaces_gamma_in_the_target():
    reward, value, terminal = jnp.array([1.0, 1.0]), jnp.array([10.0, 10.0]), jnp.zeros(2)
    y = td_target(reward, terminal, 0.99, value, discount=jnp.array([0.99**3, 0.99]))
    np.testing.assert_allclose(y, [1.0 + 0.99**3 * 10.0, 1.0 + 0.99 * 10.0], rtol=1e-6)
    # In the learners: a batch whose discount is 0 regresses the critic to the reward.
    for agent in (SAC(hidden=(32, 32)), TD3(hidden=(32, 32))):
        s = init(agent)
        batch = fixed_batch()._replace(terminal=jnp.zeros(64), discount=jnp.zeros(64))

        def body(st, k, agent=agent, batch=batch):
            return agent.update(st, batch, k)

        st, _ = jax.jit(
            lambda s, a=agent, b=body: jax.lax.scan(b, s, jax.random.split(jax.random.key(1), 300))
        )(s)
        q = jax.jit(agent.critic_net.apply)(st.critic, batch.obs, batch.action)[0]
        assert float(np.abs(np.asarray(q) - np.asarray(batch.reward)).mean()) < 0.3


def test_critic_layer_norm():
    plain, normed = SAC(hidden=(32, 32)), SAC(hidden=(32, 32), critic_layer_norm=True)
    p = init(normed).critic["params"]
    assert (
        "LayerNorm_0" in p["VmapMLP_0"]
        and "LayerNorm_0" not in (init(plain).critic["params"]["VmapMLP_0"])
    )
    s = init(normed)
    s2, m = jax.jit(normed.update)(s, fixed_batch(), jax.random.key(1))
    assert np.isfinite(float(m["critic_loss"])) and int(s2.steps) == 1


def test_hl_gauss_histogram():
    from math import erf, sqrt

    from navjax.agents.networks import bin_centres, hl_gauss

    low, high, bins, sigma = -2.0, 2.0, 8, 0.3
    probs = np.asarray(hl_gauss(jnp.array([0.1, -5.0, 1.95]), low, high, bins, sigma))
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-5)
    # The mass of each bin is the Gaussian's, renormalised to the interval.
    edges = np.linspace(low, high, bins + 1)
    cdf = np.array([0.5 * (1 + erf((e - 0.1) / (sqrt(2) * sigma))) for e in edges])
    np.testing.assert_allclose(probs[0], np.diff(cdf) / (cdf[-1] - cdf[0]), atol=1e-5)
    centres = np.asarray(bin_centres(low, high, bins))
    assert abs((probs[0] * centres).sum() - 0.1) < 0.02
    # A target outside the range is clipped to its edge: all mass in the end bins.
    assert probs[1, :2].sum() > 0.99 and probs[2, -2:].sum() > 0.99


def fit_to_reward(agent, updates=300):
    """The agent's critics after ``updates`` updates on a batch that never bootstraps,
    and their mean distance to the reward."""
    batch = fixed_batch()._replace(terminal=jnp.ones(64))
    s = init(agent)

    def run(s):
        keys = jax.random.split(jax.random.key(1), updates)
        return jax.lax.scan(lambda st, k: agent.update(st, batch, k), s, keys)

    st, history = jax.jit(run)(s)
    q = jax.jit(agent._q)(st.critic, batch.obs, batch.action)[0]
    return st, history, float(np.abs(np.asarray(q) - np.asarray(batch.reward)).mean())


def test_distributional_critics_fit_the_target():
    agent = SAC(hidden=(32, 32), critic_lr=1e-3, critic_bins=51, value_min=-4.0, value_max=4.0)
    st, history, error = fit_to_reward(agent)
    assert st.critic["params"]["VmapMLP_0"]["Dense_2"]["kernel"].shape[-1] == 51
    loss = np.asarray(history["critic_loss"])
    assert loss[-20:].mean() < loss[:5].mean()
    assert error < 0.3, error


def test_crossq_has_no_target_network_and_normalises_its_batches():
    agent = SAC(hidden=(32, 32), crossq=True)
    s = init(agent)
    assert s.target_critic == {} and "BatchRenorm_0" in s.critic["params"]["VmapMLP_0"]
    stats0 = s.critic["batch_stats"]
    batch = fixed_batch()
    s1, m = jax.jit(agent.update)(s, batch, jax.random.key(3))
    # The critic loss is over both critics in training mode, (s, a) and (s', a') in one
    # batch, against their own stop-gradient values at (s', a').
    from navjax.agents.networks import sample_tanh_gaussian

    @jax.jit  # one program, not one per operation
    def loss(s, batch):
        mean, log_std = agent.actor_net.apply(s.actor, batch.next_obs)
        key = jax.random.split(jax.random.key(3))[0]
        next_a, next_logp = sample_tanh_gaussian(mean, log_std, key)
        q_all, _ = agent.critic_net.apply(
            s.critic,
            jnp.concatenate([batch.obs, batch.next_obs]),
            jnp.concatenate([batch.action, next_a]),
            train=True,
            mutable=["batch_stats"],
        )
        q, next_q = q_all[:, :64], q_all[:, 64:].min(0)
        target = batch.reward + 0.99 * (1 - batch.terminal) * (next_q - 1.0 * next_logp)
        return 0.5 * ((q - target) ** 2).mean(axis=1).sum()

    np.testing.assert_allclose(float(m["critic_loss"]), float(loss(s, batch)), rtol=1e-5)
    # The running statistics moved, towards the batch's.
    moved = jax.tree.map(gap, stats0, s1.critic["batch_stats"])
    assert min(jax.tree.leaves(moved)) > 0


def test_crossq_batch_statistics_are_averaged_over_devices():
    """Data parallel, the critics of two devices with half a batch each normalise with
    the statistics of the whole batch, as one device does."""
    from navjax.agents.networks import Critics

    batch = fixed_batch()
    one, two = Critics((32, 32), 2, "batch"), Critics((32, 32), 2, "batch", axis_name="data")
    variables = jax.jit(one.init)(jax.random.key(0), batch.obs, batch.action)

    def apply(net, obs, action):
        return net.apply(variables, obs, action, train=True, mutable=["batch_stats"])

    q, new = jax.jit(apply, static_argnums=0)(one, batch.obs, batch.action)
    mesh = jax.make_mesh((2,), ("data",), devices=jax.devices()[:2])
    spec, rep = jax.sharding.PartitionSpec("data"), jax.sharding.PartitionSpec()
    split = jax.sharding.NamedSharding(mesh, spec)
    q2, new2 = jax.jit(
        jax.shard_map(
            lambda o, a: apply(two, o, a),
            mesh=mesh,
            in_specs=(spec, spec),
            out_specs=(jax.sharding.PartitionSpec(None, "data"), rep),
            check_vma=False,
        )
    )(jax.device_put(batch.obs, split), jax.device_put(batch.action, split))
    np.testing.assert_allclose(np.asarray(q2), np.asarray(q), rtol=1e-4, atol=1e-5)
    for a, b in zip(jax.tree.leaves(new2), jax.tree.leaves(new), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
