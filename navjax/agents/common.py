"""What the learners share: the transition, targets, Polyak averaging, the agent API."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import optax

from navjax import xla


class Transition(NamedTuple):
    """One environment step as stored in the replay buffer.

    ``next_obs`` is the true next observation, never the first observation of the
    episode an auto-reset started. ``terminal`` is 1.0 for a success or a collision
    and 0.0 otherwise, a timeout included: targets bootstrap through timeouts.

    With n-step returns (``agent.n_step`` > 1) ``reward`` is the discounted sum of up to
    n rewards, ``next_obs`` the observation after the last of them, and ``discount``
    gamma to the power of their number; it is None (no array) for one-step transitions,
    whose discount is the learner's gamma.

    ``demo`` is 1.0 where the action was a guide's (the plan follower's, ``train.guide``)
    and 0.0 where the policy's; it is None unless the learner imitates the guide
    (``agent.imitation``).
    """

    obs: jnp.ndarray
    action: jnp.ndarray
    reward: jnp.ndarray
    next_obs: jnp.ndarray
    terminal: jnp.ndarray
    discount: jnp.ndarray | None = None
    demo: jnp.ndarray | None = None


def td_target(reward, terminal, gamma, next_value, discount=None):
    """r + gamma (1 - terminal) V(s'), with ``discount`` (gamma^n of n-step
    transitions) in place of gamma where given."""
    gamma = gamma if discount is None else discount
    return reward + gamma * (1.0 - terminal) * next_value


def polyak(target, online, tau):
    """target <- (1 - tau) target + tau online."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


def adam(lr: float, axis_name: str | None = None) -> optax.GradientTransformation:
    """Adam; with ``axis_name`` the gradients are first averaged over that mapped axis
    (data-parallel training: every device then takes the same step)."""
    if axis_name is None:
        return optax.adam(lr)

    def average(grads, state, params=None):
        del params
        return xla.pmean(grads, axis_name), state

    mean = optax.GradientTransformation(lambda _: optax.EmptyState(), average)
    return optax.chain(mean, optax.adam(lr))


def temperature_step(opt, log_alpha, opt_state, logp, target_entropy):
    """SAC's temperature update towards ``target_entropy`` from the (gradient-stopped)
    log-probabilities of the actor's new actions: loss, log_alpha, optimiser state."""

    def alpha_loss(log_alpha):
        return -(jnp.exp(log_alpha) * (logp + target_entropy)).mean()

    loss, grad = jax.value_and_grad(alpha_loss)(log_alpha)
    updates, opt_state = opt.update(grad, opt_state, log_alpha)
    return loss, optax.apply_updates(log_alpha, updates), opt_state


def sac_metrics(critic_loss, actor_loss, alpha_loss, alpha, q, logp) -> dict:
    """What a SAC update reports."""
    return {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "alpha_loss": alpha_loss,
        "alpha": alpha,
        "q": q.mean(),
        "entropy": -logp.mean(),
    }


class Agent(Protocol):
    """The interface every learner implements; states are flax struct dataclasses."""

    def init(self, key: jax.Array, obs_size: int, action_size: int) -> Any: ...

    def act(self, state: Any, obs: jnp.ndarray, key: jax.Array) -> jnp.ndarray:
        """Exploration actions in [-1, 1], (batch, action_size)."""

    def policy(self, actor_params: Any, obs: jnp.ndarray) -> jnp.ndarray:
        """The deterministic (mean) action, (..., action_size)."""

    def update(self, state: Any, batch: Transition, key: jax.Array) -> tuple[Any, dict]: ...

    def actor_params(self, state: Any) -> Any: ...
