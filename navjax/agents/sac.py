"""Soft Actor-Critic (Haarnoja et al. 2018) with twin critics, Polyak targets and a
learned temperature (SPEC 6): pure ``init``, ``act``, ``update`` over `SACState`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from navjax.agents.common import Transition, adam, polyak, td_target
from navjax.agents.networks import Critics, GaussianActor, sample_tanh_gaussian


@struct.dataclass
class SACState:
    actor: dict
    critic: dict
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
    # Data-parallel training: the mapped axis the gradients are averaged over.
    axis_name: str | None = None
    action_size: int = 2

    @property
    def actor_net(self):
        return GaussianActor(tuple(self.hidden), self.action_size)

    @property
    def critic_net(self):
        return Critics(tuple(self.hidden), 2, self.critic_layer_norm)

    def _opts(self):
        lrs = (self.actor_lr, self.critic_lr, self.alpha_lr)
        return tuple(adam(lr, self.axis_name) for lr in lrs)

    def init(self, key: jax.Array, obs_size: int, action_size: int | None = None) -> SACState:
        k_actor, k_critic = jax.random.split(key)
        obs = jnp.zeros((1, obs_size))
        act = jnp.zeros((1, self.action_size))
        actor = self.actor_net.init(k_actor, obs)
        critic = self.critic_net.init(k_critic, obs, act)
        log_alpha = jnp.log(jnp.asarray(self.init_alpha, jnp.float32))
        a_opt, c_opt, t_opt = self._opts()
        return SACState(
            actor=actor,
            critic=critic,
            target_critic=critic,
            log_alpha=log_alpha,
            actor_opt=a_opt.init(actor),
            critic_opt=c_opt.init(critic),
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

        mean, log_std = self.actor_net.apply(state.actor, batch.next_obs)
        next_action, next_logp = sample_tanh_gaussian(mean, log_std, k_next)
        next_q = self.critic_net.apply(state.target_critic, batch.next_obs, next_action).min(0)
        target = td_target(
            self.reward_scale * batch.reward,
            batch.terminal,
            self.gamma,
            next_q - alpha * next_logp,
            batch.discount,
        )
        target = jax.lax.stop_gradient(target)

        def critic_loss(params):
            q = self.critic_net.apply(params, batch.obs, batch.action)
            return 0.5 * ((q - target) ** 2).mean(axis=1).sum(), q

        (c_loss, q), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        updates, critic_opt = c_opt.update(grads, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, updates)

        def actor_loss(params):
            mean, log_std = self.actor_net.apply(params, batch.obs)
            action, logp = sample_tanh_gaussian(mean, log_std, k_new)
            q_new = self.critic_net.apply(critic, batch.obs, action).min(0)
            return (alpha * logp - q_new).mean(), logp

        (a_loss, logp), grads = jax.value_and_grad(actor_loss, has_aux=True)(state.actor)
        updates, actor_opt = a_opt.update(grads, state.actor_opt, state.actor)
        actor = optax.apply_updates(state.actor, updates)

        logp = jax.lax.stop_gradient(logp)

        def alpha_loss(log_alpha):
            return -(jnp.exp(log_alpha) * (logp + self.target_entropy)).mean()

        t_loss, grad = jax.value_and_grad(alpha_loss)(state.log_alpha)
        updates, alpha_opt = t_opt.update(grad, state.alpha_opt, state.log_alpha)
        log_alpha = optax.apply_updates(state.log_alpha, updates)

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
        metrics = {
            "critic_loss": c_loss,
            "actor_loss": a_loss,
            "alpha_loss": t_loss,
            "alpha": alpha,
            "q": q.mean(),
            "entropy": -logp.mean(),
        }
        return new, metrics
