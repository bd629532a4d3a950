"""Soft Actor-Critic (Haarnoja et al. 2018) with twin critics, Polyak targets and a
learned temperature (SPEC 6): pure ``init``, ``act``, ``update`` over `SACState`.

Two critic variants of ours, both off by default:

- ``crossq`` (CrossQ, Bhatt et al. 2024): batch-normalised critics and no target
  network; the critics see (s, a) and (s', a') as one batch, so that both are normalised
  with the same statistics, and the target is their own stop-gradient value at (s', a').
  The actor's loss reads the critics with their running statistics.
- ``critic_bins`` > 0: distributional critics, each a histogram over ``critic_bins``
  equal bins of [value_min, value_max] (in reward-scaled units), trained by cross-entropy
  to a Gaussian smear of the scalar target (HL-Gauss, Farebrother et al. 2024); Q is the
  histogram's mean.

And, off by default, ``imitation`` > 0: a behaviour-cloning term on the transitions a
guide flew (``Transition.demo``), the squared distance of the actor's mean action to the
guide's, weighted in units of the batch's mean |Q| so that the weight does not depend on
the reward's scale; with ``imitation_filter`` only where the critics value the guide's
action above the actor's mean action (the Q-filter of Nair et al. 2018), so that the
actor keeps what it does better than the guide.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from navjax.agents.common import (
    Transition,
    adam,
    polyak,
    sac_metrics,
    td_target,
    temperature_step,
)
from navjax.agents.networks import (
    Critics,
    GaussianActor,
    bin_centres,
    hl_gauss,
    sample_tanh_gaussian,
)


@struct.dataclass
class SACState:
    actor: dict
    # The critics' variables: {"params"} and, with CrossQ, {"batch_stats"}.
    critic: dict
    # Polyak-averaged critics; with CrossQ, which has none, an empty dict.
    target_critic: dict
    log_alpha: jnp.ndarray
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    alpha_opt: optax.OptState
    steps: jnp.ndarray


@dataclass(frozen=True)
class SAC:
    hidden: Sequence[int] = (256, 256)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    init_alpha: float = 1.0
    target_entropy: float = -2.0
    reward_scale: float = 1.0
    critic_layer_norm: bool = False
    crossq: bool = False
    critic_bins: int = 0
    value_min: float = -500.0
    value_max: float = 1500.0
    imitation: float = 0.0
    imitation_filter: bool = True
    # Data-parallel training: the mapped axis the gradients are averaged over.
    axis_name: str | None = None
    action_size: int = 2

    @property
    def actor_net(self):
        return GaussianActor(tuple(self.hidden), self.action_size)

    def __post_init__(self):
        if self.crossq and self.critic_layer_norm:
            raise ValueError("crossq batch-renormalises the critics: drop critic_layer_norm")
        if self.critic_bins == 1 or self.critic_bins < 0:
            raise ValueError(f"critic_bins={self.critic_bins} must be 0 (scalar) or >= 2")
        if self.critic_bins and not self.value_min < self.value_max:
            raise ValueError(f"value_min={self.value_min} must be < value_max={self.value_max}")

    @property
    def critic_net(self):
        norm = "batch" if self.crossq else ("layer" if self.critic_layer_norm else None)
        return Critics(tuple(self.hidden), 2, norm, self.critic_bins, self.axis_name)

    def _q(self, variables, obs, action, train: bool = False):
        """Q of both critics (2, batch), their logits (2, batch, bins) or None, and the
        updated batch statistics (CrossQ in training mode) or None."""
        if train and self.crossq:
            out, new = self.critic_net.apply(
                variables, obs, action, train=True, mutable=["batch_stats"]
            )
            stats = new["batch_stats"]
        else:
            out, stats = self.critic_net.apply(variables, obs, action), None
        if not self.critic_bins:
            return out, None, stats
        centres = bin_centres(self.value_min, self.value_max, self.critic_bins)
        return (jax.nn.softmax(out) * centres).sum(-1), out, stats

    def _critic_error(self, q, logits, target):
        """The critics' loss, summed over both, against a (batch,) target."""
        if not self.critic_bins:
            return 0.5 * ((q - target) ** 2).mean(axis=1).sum()
        sigma = 0.75 * (self.value_max - self.value_min) / self.critic_bins
        probs = hl_gauss(target, self.value_min, self.value_max, self.critic_bins, sigma)
        return -(probs * jax.nn.log_softmax(logits)).sum(-1).mean(axis=1).sum()

    def _opts(self):
        lrs = (self.actor_lr, self.critic_lr, self.alpha_lr)
        return tuple(adam(lr, self.axis_name) for lr in lrs)

    def init(self, key: jax.Array, obs_size: int, action_size: int | None = None) -> SACState:
        k_actor, k_critic = jax.random.split(key)
        obs = jnp.zeros((1, obs_size))
        act = jnp.zeros((1, self.action_size))
        actor = self.actor_net.init(k_actor, obs)
        critic = dict(self.critic_net.init(k_critic, obs, act))
        log_alpha = jnp.log(jnp.asarray(self.init_alpha, jnp.float32))
        a_opt, c_opt, t_opt = self._opts()
        return SACState(
            actor=actor,
            critic=critic,
            target_critic={} if self.crossq else critic,
            log_alpha=log_alpha,
            actor_opt=a_opt.init(actor),
            critic_opt=c_opt.init({"params": critic["params"]}),
            alpha_opt=t_opt.init(log_alpha),
            steps=jnp.zeros((), jnp.int32),
        )

    def act(self, state: SACState, obs, key):
        mean, log_std = self.actor_net.apply(state.actor, obs)
        return sample_tanh_gaussian(mean, log_std, key)[0]

    def policy(self, actor_params, obs):
        return jnp.tanh(self.actor_net.apply(actor_params, obs)[0])

    def actor_params(self, state: SACState):
        return state.actor

    def update(self, state: SACState, batch: Transition, key: jax.Array):
        k_next, k_new = jax.random.split(key)
        a_opt, c_opt, t_opt = self._opts()
        alpha = jnp.exp(state.log_alpha)
        critic, critic_opt, c_loss, q = self._critic_step(state, batch, alpha, k_next, c_opt)

        def actor_loss(params):
            mean, log_std = self.actor_net.apply(params, batch.obs)
            action, logp = sample_tanh_gaussian(mean, log_std, k_new)
            q_new = self._q(critic, batch.obs, action)[0].min(0)
            loss, kept = (alpha * logp - q_new).mean(), None
            if self.imitation:
                bc, kept = self._imitation(critic, batch, jnp.tanh(mean), q_new)
                loss += bc
            return loss, (logp, kept)

        (a_loss, (logp, kept)), grads = jax.value_and_grad(actor_loss, has_aux=True)(state.actor)
        updates, actor_opt = a_opt.update(grads, state.actor_opt, state.actor)
        actor = optax.apply_updates(state.actor, updates)

        logp = jax.lax.stop_gradient(logp)
        t_loss, log_alpha, alpha_opt = temperature_step(
            t_opt, state.log_alpha, state.alpha_opt, logp, self.target_entropy
        )

        new = state.replace(
            actor=actor,
            critic=critic,
            target_critic=({} if self.crossq else polyak(state.target_critic, critic, self.tau)),
            log_alpha=log_alpha,
            actor_opt=actor_opt,
            critic_opt=critic_opt,
            alpha_opt=alpha_opt,
            steps=state.steps + 1,
        )
        metrics = sac_metrics(c_loss, a_loss, t_loss, alpha, q, logp)
        return new, metrics if kept is None else {**metrics, "imitated": kept}

    def _imitation(self, critic, batch: Transition, mean_action, q_new):
        """The behaviour-cloning term: ``imitation`` times the batch's mean |Q| times the
        mean over the batch of the squared distance of the actor's mean action to the
        guide's, counted where the guide flew (and, with the filter, where the critics
        value its action above the actor's); and the share of the guide's transitions in
        the batch that it counts."""
        keep = batch.demo
        if self.imitation_filter:
            own = jax.lax.stop_gradient(mean_action)
            q_guide = self._q(critic, batch.obs, batch.action)[0].min(0)
            q_own = self._q(critic, batch.obs, own)[0].min(0)
            keep = keep * (q_guide > q_own)
        scale = jax.lax.stop_gradient(jnp.abs(q_new).mean())
        error = ((mean_action - batch.action) ** 2).sum(-1)
        kept = keep.sum() / jnp.maximum(batch.demo.sum(), 1.0)
        return self.imitation * scale * (keep * error).mean(), jax.lax.stop_gradient(kept)

    def _critic_step(self, state: SACState, batch: Transition, alpha, key: jax.Array, c_opt):
        """One gradient step of the critics on ``batch`` with the optimiser ``c_opt``,
        their targets from actions drawn with ``key`` at the next observations: (critic,
        its optimiser state, the loss, Q)."""
        mean, log_std = self.actor_net.apply(state.actor, batch.next_obs)
        next_action, next_logp = sample_tanh_gaussian(mean, log_std, key)

        def target_from(next_q):
            target = td_target(
                self.reward_scale * batch.reward,
                batch.terminal,
                self.gamma,
                next_q - alpha * next_logp,
                batch.discount,
            )
            return jax.lax.stop_gradient(target)

        if self.crossq:
            n = batch.obs.shape[0]
            joint_obs = jnp.concatenate([batch.obs, batch.next_obs])
            joint_action = jnp.concatenate([batch.action, next_action])

            def critic_loss(trainable):
                variables = {**trainable, "batch_stats": state.critic["batch_stats"]}
                q_all, logits, stats = self._q(variables, joint_obs, joint_action, train=True)
                target = target_from(q_all[:, n:].min(0))
                logits = None if logits is None else logits[:, :n]
                return self._critic_error(q_all[:, :n], logits, target), (q_all[:, :n], stats)

        else:
            next_q = self._q(state.target_critic, batch.next_obs, next_action)[0].min(0)
            target = target_from(next_q)

            def critic_loss(trainable):
                q, logits, _ = self._q(trainable, batch.obs, batch.action)
                return self._critic_error(q, logits, target), (q, None)

        trainable = {"params": state.critic["params"]}
        (c_loss, (q, stats)), grads = jax.value_and_grad(critic_loss, has_aux=True)(trainable)
        updates, critic_opt = c_opt.update(grads, state.critic_opt, trainable)
        critic = {**state.critic, **optax.apply_updates(trainable, updates)}
        if stats is not None:
            critic["batch_stats"] = stats
        return critic, critic_opt, c_loss, q
