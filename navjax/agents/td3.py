"""TD3 (Fujimoto et al. 2018): twin critics, target policy smoothing and a delayed actor
(SPEC 6: delay 2, target noise 0.2 clipped at 0.5, exploration noise 0.1).

`navjax.agents.ddpg.DDPG` is the same update with one critic, no target noise and no
delay, as in the TD3 paper's own DDPG.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from navjax import xla
from navjax.agents.common import Transition, adam, polyak, td_target
from navjax.agents.networks import Critics, DeterministicActor


@struct.dataclass
class TD3State:
    actor: dict
    critic: dict
    target_actor: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    steps: jnp.ndarray


@dataclass(frozen=True)
class TD3:
    hidden: Sequence[int] = (256, 256)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    policy_delay: int = 2
    target_noise: float = 0.2
    noise_clip: float = 0.5
    explore_noise: float = 0.1
    num_critics: int = 2
    reward_scale: float = 1.0
    critic_layer_norm: bool = False
    # Data-parallel training: the mapped axis the gradients are averaged over.
    axis_name: str | None = None
    action_size: int = 2

    @property
    def actor_net(self):
        return DeterministicActor(tuple(self.hidden), self.action_size)

    @property
    def critic_net(self):
        norm = "layer" if self.critic_layer_norm else None
        return Critics(tuple(self.hidden), self.num_critics, norm)

    def init(self, key: jax.Array, obs_size: int, action_size: int | None = None) -> TD3State:
        k_actor, k_critic = jax.random.split(key)
        obs = jnp.zeros((1, obs_size))
        actor = self.actor_net.init(k_actor, obs)
        critic = self.critic_net.init(k_critic, obs, jnp.zeros((1, self.action_size)))
        return TD3State(
            actor=actor,
            critic=critic,
            target_actor=actor,
            target_critic=critic,
            actor_opt=adam(self.actor_lr, self.axis_name).init(actor),
            critic_opt=adam(self.critic_lr, self.axis_name).init(critic),
            steps=jnp.zeros((), jnp.int32),
        )

    def policy(self, actor_params, obs):
        return self.actor_net.apply(actor_params, obs)

    def actor_params(self, state: TD3State):
        return state.actor

    def act(self, state: TD3State, obs, key):
        a = self.policy(state.actor, obs)
        noise = self.explore_noise * xla.normal(key, a.shape, a.dtype)
        return jnp.clip(a + noise, -1.0, 1.0)

    def update(self, state: TD3State, batch: Transition, key: jax.Array):
        next_action = self.policy(state.target_actor, batch.next_obs)
        if self.target_noise > 0:
            noise = self.target_noise * xla.normal(key, next_action.shape)
            noise = jnp.clip(noise, -self.noise_clip, self.noise_clip)
            next_action = jnp.clip(next_action + noise, -1.0, 1.0)
        next_q = self.critic_net.apply(state.target_critic, batch.next_obs, next_action).min(0)
        target = td_target(
            self.reward_scale * batch.reward, batch.terminal, self.gamma, next_q, batch.discount
        )
        target = jax.lax.stop_gradient(target)

        def critic_loss(params):
            q = self.critic_net.apply(params, batch.obs, batch.action)
            return 0.5 * ((q - target) ** 2).mean(axis=1).sum(), q

        (c_loss, q), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        updates, critic_opt = adam(self.critic_lr, self.axis_name).update(grads, state.critic_opt)
        critic = optax.apply_updates(state.critic, updates)

        def actor_step(_):
            def actor_loss(params):
                action = self.policy(params, batch.obs)
                return -self.critic_net.apply(critic, batch.obs, action)[0].mean()

            a_loss, grads = jax.value_and_grad(actor_loss)(state.actor)
            updates, actor_opt = adam(self.actor_lr, self.axis_name).update(grads, state.actor_opt)
            actor = optax.apply_updates(state.actor, updates)
            return (
                actor,
                actor_opt,
                polyak(state.target_actor, actor, self.tau),
                polyak(state.target_critic, critic, self.tau),
                a_loss,
            )

        def skip(_):
            return state.actor, state.actor_opt, state.target_actor, state.target_critic, 0.0

        actor, actor_opt, target_actor, target_critic, a_loss = jax.lax.cond(
            state.steps % self.policy_delay == 0, actor_step, skip, None
        )
        new = state.replace(
            actor=actor,
            critic=critic,
            target_actor=target_actor,
            target_critic=target_critic,
            actor_opt=actor_opt,
            critic_opt=critic_opt,
            steps=state.steps + 1,
        )
        return new, {"critic_loss": c_loss, "actor_loss": a_loss, "q": q.mean()}
