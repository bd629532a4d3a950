"""A recurrent SAC (ours, ``agent.gru`` > 0): the actor and the twin critics read a GRU
that sees every observation of an episode, so a policy can remember where it has been.

The design, and where it comes from:

- **One recurrent torso, trained by the critics.** A `GRUEncoder` (Dense + GRU cell)
  turns the observations into features; the twin Q heads read them with the action, and
  the actor's head reads them with the gradient stopped (as SAC-AE and DrQ share a
  critic-trained encoder with the actor). So one hidden state per environment is
  carried while acting and stored in the replay, and the actor's loss does not pull
  the features towards what flatters the critics. The target critics hold a Polyak copy
  of the torso too.
- **Sequences with stored states and a burn-in** (R2D2, Kapturowski et al. 2019): the
  replay keeps each environment's steps in order (a flashbax trajectory buffer) with
  the hidden state the torso had before each step. An update samples sequences of
  ``burn_in + seq_len + n_step - 1`` steps, unrolls the first ``burn_in`` from the
  stored state without gradient (the stored state is stale: it came from older
  parameters), trains on the next ``seq_len`` positions, and reads the rest for their
  n-step targets. A step that begins an episode resets the hidden state to zero inside
  the unroll, so a sequence may cross episodes.
- **n-step targets inside the sequence**, as the feed-forward learners build them in
  the trainer's window: the rewards of up to ``n_step`` steps or to the episode's end,
  bootstrapping from the true next observation of the last of them (a timeout
  bootstraps, a success or a collision does not).

The batch is ``batch_size // seq_len`` sequences, so an update trains on about as
many positions as the feed-forward learner's batch of transitions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from navjax.agents.common import adam, polyak, sac_metrics, temperature_step
from navjax.agents.networks import Critics, GaussianActor, GRUEncoder, sample_tanh_gaussian


class Step(NamedTuple):
    """One environment step as the recurrent replay stores it (in sequences: every
    field gains leading (batch, time) axes).

    ``carry`` is the torso's hidden state before ``obs`` was read (not yet reset);
    ``first`` is 1.0 where ``obs`` begins an episode (the unroll resets the state
    there); ``done`` is 1.0 where the step ended its episode (a timeout included) and
    ``terminal`` where it ended it without a bootstrap (a success or a collision).
    """

    obs: jnp.ndarray
    action: jnp.ndarray
    reward: jnp.ndarray
    next_obs: jnp.ndarray
    terminal: jnp.ndarray
    done: jnp.ndarray
    first: jnp.ndarray
    carry: jnp.ndarray


@struct.dataclass
class RecurrentSACState:
    actor: dict  # the actor's head, on the torso's features
    critic: dict  # {"encoder": torso variables, "q": twin Q heads' variables}
    target_critic: dict
    log_alpha: jnp.ndarray
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    alpha_opt: optax.OptState
    steps: jnp.ndarray


@dataclass(frozen=True)
class RecurrentSAC:
    units: int = 64
    seq_len: int = 16
    burn_in: int = 8
    n_step: int = 1
    hidden: Sequence[int] = (64, 64)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    init_alpha: float = 1.0
    target_entropy: float = -2.0
    reward_scale: float = 1.0
    critic_layer_norm: bool = False
    axis_name: str | None = None
    action_size: int = 2
    recurrent = True

    def __post_init__(self):
        if self.units < 1 or self.seq_len < 1 or self.burn_in < 0 or self.n_step < 1:
            raise ValueError(
                f"units={self.units}, seq_len={self.seq_len} and n_step={self.n_step} must be"
                f" >= 1 and burn_in={self.burn_in} >= 0"
            )

    @property
    def sequence_length(self) -> int:
        """The steps of one sampled sequence: burn-in, trained positions, look-ahead."""
        return self.burn_in + self.seq_len + self.n_step - 1

    @property
    def encoder(self):
        return GRUEncoder(self.units)

    @property
    def actor_net(self):
        return GaussianActor(tuple(self.hidden), self.action_size)

    @property
    def q_net(self):
        return Critics(tuple(self.hidden), 2, "layer" if self.critic_layer_norm else None)

    def _opts(self):
        lrs = (self.actor_lr, self.critic_lr, self.alpha_lr)
        return tuple(adam(lr, self.axis_name) for lr in lrs)

    def init(self, key: jax.Array, obs_size: int, action_size: int | None = None):
        k_enc, k_q, k_actor = jax.random.split(key, 3)
        carry, feat = self.initial_carry(1), jnp.zeros((1, self.units))
        critic = {
            "encoder": self.encoder.init(k_enc, carry, jnp.zeros((1, obs_size))),
            "q": self.q_net.init(k_q, feat, jnp.zeros((1, self.action_size))),
        }
        actor = self.actor_net.init(k_actor, feat)
        log_alpha = jnp.log(jnp.asarray(self.init_alpha, jnp.float32))
        a_opt, c_opt, t_opt = self._opts()
        return RecurrentSACState(
            actor=actor,
            critic=critic,
            target_critic=critic,
            log_alpha=log_alpha,
            actor_opt=a_opt.init(actor),
            critic_opt=c_opt.init(critic),
            alpha_opt=t_opt.init(log_alpha),
            steps=jnp.zeros((), jnp.int32),
        )

    # Acting ---------------------------------------------------------------------------
    def initial_carry(self, n: int) -> jnp.ndarray:
        """The hidden state of ``n`` episodes that have seen nothing yet, (n, units)."""
        return jnp.zeros((n, self.units))

    def _read(self, encoder, carry, obs, first=None):
        """The torso's next hidden state (= its features) after ``obs``; ``first``
        (1.0 where an episode begins) zeroes the state before."""
        if first is not None:
            carry = carry * (1.0 - first)[..., None]
        return self.encoder.apply(encoder, carry, obs)[0]

    def act(self, state: RecurrentSACState, carry, obs, first, key):
        """Exploration actions (n, 2) and the hidden state after ``obs``."""
        feat = self._read(state.critic["encoder"], carry, obs, first)
        mean, log_std = self.actor_net.apply(state.actor, feat)
        return sample_tanh_gaussian(mean, log_std, key)[0], feat

    def policy_step(self, actor_params, carry, obs):
        """The deterministic action and the next hidden state, for an episode's steps
        in order from `initial_carry`."""
        feat = self._read(actor_params["encoder"], carry, obs)
        return jnp.tanh(self.actor_net.apply(actor_params["actor"], feat)[0]), feat

    def actor_params(self, state: RecurrentSACState) -> dict:
        """What a policy needs: the torso and the actor's head."""
        return {"encoder": state.critic["encoder"], "actor": state.actor}

    # Learning -------------------------------------------------------------------------
    def _unroll(self, encoder, carry, obs, first):
        """The hidden states (time, batch, units) after each step of time-major ``obs``
        (time, batch, obs) from ``carry`` (batch, units)."""

        def step(h, x):
            h = self._read(encoder, h, *x)
            return h, h

        return jax.lax.scan(step, carry, (obs, first))[1]

    def _targets(self, reward, terminal, done, value):
        """The n-step targets (seq_len, batch) of the trained positions from the
        time-major reward, terminal, done and bootstrap value of every position after
        the burn-in, (seq_len + n_step - 1, batch)."""
        n, gamma = self.n_step, self.gamma
        idx = jnp.arange(self.seq_len)[:, None] + jnp.arange(n)[None]  # (seq_len, n)
        ended = done[idx]  # (seq_len, n, batch)
        counts = jnp.concatenate(
            [jnp.ones_like(ended[:, :1]), jnp.cumprod(1.0 - ended, axis=1)[:, :-1]], axis=1
        )
        powers = gamma ** jnp.arange(n, dtype=jnp.float32)
        summed = (counts * powers[None, :, None] * reward[idx]).sum(1)
        m = counts.sum(1)  # (seq_len, batch)
        last = jnp.arange(self.seq_len)[:, None] + (m - 1).astype(jnp.int32)
        cols = jnp.arange(reward.shape[1])[None]
        tail = (1.0 - terminal[last, cols]) * value[last, cols]
        return summed + jnp.power(jnp.float32(gamma), m) * tail

    def update(self, state: RecurrentSACState, batch: Step, key: jax.Array):
        k_next, k_new = jax.random.split(key)
        c_opt = self._opts()[1]
        alpha = jnp.exp(state.log_alpha)
        seq = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), batch)  # time-major
        b, t = self.burn_in, self.seq_len
        carry0 = seq.carry[0]

        def burned(encoder):
            if not b:
                return carry0
            h = self._unroll(encoder, carry0, seq.obs[:b], seq.first[:b])[-1]
            return jax.lax.stop_gradient(h)

        # The targets' torso, over the whole sequence from the stored state.
        target_h = self._unroll(state.target_critic["encoder"], carry0, seq.obs, seq.first)[b:]
        target_next = self._read(state.target_critic["encoder"], target_h, seq.next_obs[b:])
        start = burned(state.critic["encoder"])

        def critic_loss(critic):
            h = self._unroll(critic["encoder"], start, seq.obs[b:], seq.first[b:])
            # The actor's next action reads the online torso after the true next obs.
            next_feat = jax.lax.stop_gradient(self._read(critic["encoder"], h, seq.next_obs[b:]))
            mean, log_std = self.actor_net.apply(state.actor, next_feat)
            next_action, next_logp = sample_tanh_gaussian(mean, log_std, k_next)
            next_q = self.q_net.apply(state.target_critic["q"], target_next, next_action).min(0)
            value = next_q - alpha * next_logp
            target = self._targets(
                self.reward_scale * seq.reward[b:], seq.terminal[b:], seq.done[b:], value
            )
            target = jax.lax.stop_gradient(target)
            q = self.q_net.apply(critic["q"], h[:t], seq.action[b : b + t])  # (2, t, batch)
            loss = 0.5 * ((q - target) ** 2).mean(axis=(1, 2)).sum()
            return loss, (q, jax.lax.stop_gradient(h[:t]))

        (c_loss, (q, feat)), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        updates, critic_opt = c_opt.update(grads, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, updates)

        a_loss, logp, actor, actor_opt = self._actor_step(state, critic, feat, alpha, k_new)
        t_loss, log_alpha, alpha_opt = temperature_step(
            self._opts()[2], state.log_alpha, state.alpha_opt, logp, self.target_entropy
        )
        new = state.replace(
            actor=actor,
            critic=critic,
            target_critic=polyak(state.target_critic, critic, self.tau),
            log_alpha=log_alpha,
            actor_opt=actor_opt,
            critic_opt=critic_opt,
            alpha_opt=alpha_opt,
            steps=state.steps + 1,
        )
        return new, sac_metrics(c_loss, a_loss, t_loss, alpha, q, logp)

    def _actor_step(self, state, critic, feat, alpha, key):
        """The actor's update on the (gradient-stopped) features, against the updated
        critics: its loss, the log-probabilities, the actor and its optimiser state."""
        a_opt = self._opts()[0]

        def actor_loss(params):
            mean, log_std = self.actor_net.apply(params, feat)
            action, logp = sample_tanh_gaussian(mean, log_std, key)
            q_new = self.q_net.apply(critic["q"], feat, action).min(0)
            return (alpha * logp - q_new).mean(), logp

        (a_loss, logp), grads = jax.value_and_grad(actor_loss, has_aux=True)(state.actor)
        updates, actor_opt = a_opt.update(grads, state.actor_opt, state.actor)
        return (
            a_loss,
            jax.lax.stop_gradient(logp),
            optax.apply_updates(state.actor, updates),
            actor_opt,
        )
