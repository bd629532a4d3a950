"""Flax networks shared by the learners: MLP torsos, actors and twin critics.

Every network is the same MLP (hidden sizes from the config, ReLU, optionally a
LayerNorm before each ReLU: ``agent.critic_layer_norm`` puts it in the critics); actors
end in tanh so that their actions lie in [-1, 1]^2, which `navjax.env.dynamics` maps to
velocities.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from navjax import xla

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.Dense(h)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = nn.relu(x)
        return nn.Dense(self.out)(x)


class DeterministicActor(nn.Module):
    """a = tanh(MLP(o)) (TD3, DDPG)."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs):
        return jnp.tanh(MLP(self.hidden, self.action_size)(obs))


class GaussianActor(nn.Module):
    """Mean and log-std of a Gaussian that a tanh squashes (SAC)."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs):
        out = MLP(self.hidden, 2 * self.action_size)(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


def sample_tanh_gaussian(mean, log_std, key):
    """A reparameterised tanh-Gaussian action and its log-probability (per sample)."""
    std = jnp.exp(log_std)
    u = mean + std * xla.normal(key, mean.shape, mean.dtype)
    # log N(u; mean, std) - sum log(1 - tanh(u)^2), the last in a stable form.
    log_prob = -0.5 * (((u - mean) / std) ** 2 + 2 * log_std + jnp.log(2 * jnp.pi))
    log_prob -= 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), log_prob.sum(axis=-1)


class Critics(nn.Module):
    """``num`` independent Q(o, a) MLPs evaluated together: output (num, batch)."""

    hidden: Sequence[int]
    num: int = 2
    layer_norm: bool = False

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], axis=-1)
        ensemble = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=self.num,
        )
        return ensemble(self.hidden, 1, self.layer_norm)(x)[..., 0]
