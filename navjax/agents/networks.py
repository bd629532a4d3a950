"""Flax networks shared by the learners: MLP torsos, actors, twin critics and a GRU.

Every network is the same MLP (hidden sizes from the config, ReLU, optionally a
LayerNorm before each ReLU, ``agent.critic_layer_norm``, or a batch renormalisation, which
``agent.crossq`` puts in the critics); actors end in tanh so that their actions lie in
[-1, 1]^2, which `navjax.env.dynamics` maps to velocities. A critic's output is one value,
or with ``agent.critic_bins`` the logits of a histogram over values (`hl_gauss`).
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from navjax import xla

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class BatchRenorm(nn.Module):
    """Batch renormalisation (Ioffe 2017), as CrossQ's critics use it: in training the
    batch's statistics, corrected towards the running ones by r = sigma_B / sigma and
    d = (mu_B - mu) / sigma (clipped to [1/r_max, r_max] and [-d_max, d_max], and 1 and 0
    for the first ``warmup`` updates), so that training and the running statistics that
    inference uses normalise alike. Statistics are averaged over ``axis_name`` where
    given (data parallel)."""

    train: bool = False
    momentum: float = 0.99
    epsilon: float = 1e-3
    r_max: float = 3.0
    d_max: float = 5.0
    warmup: int = 1000
    axis_name: str | None = None

    @nn.compact
    def __call__(self, x):
        features = x.shape[-1]
        ra_mean = self.variable("batch_stats", "mean", jnp.zeros, (features,), x.dtype)
        ra_var = self.variable("batch_stats", "var", jnp.ones, (features,), x.dtype)
        steps = self.variable("batch_stats", "steps", jnp.zeros, (), jnp.int32)
        scale = self.param("scale", nn.initializers.ones, (features,), x.dtype)
        bias = self.param("bias", nn.initializers.zeros, (features,), x.dtype)
        if not self.train or self.is_initializing():
            mean, std = ra_mean.value, jnp.sqrt(ra_var.value + self.epsilon)
            return (x - mean) / std * scale + bias
        axes = tuple(range(x.ndim - 1))
        mean, mean2 = x.mean(axes), (x * x).mean(axes)
        if self.axis_name is not None:
            mean, mean2 = xla.pmean((mean, mean2), self.axis_name)
        var = jnp.maximum(mean2 - mean * mean, 0.0)
        std = jnp.sqrt(var + self.epsilon)
        ra_std = jnp.sqrt(ra_var.value + self.epsilon)
        warm = steps.value >= self.warmup
        r = jnp.where(warm, jnp.clip(std / ra_std, 1 / self.r_max, self.r_max), 1.0)
        d = jnp.where(warm, jnp.clip((mean - ra_mean.value) / ra_std, -self.d_max, self.d_max), 0.0)
        r, d = jax.lax.stop_gradient(r), jax.lax.stop_gradient(d)
        y = (x - mean) / std * r + d
        m = self.momentum
        ra_mean.value = m * ra_mean.value + (1 - m) * jax.lax.stop_gradient(mean)
        ra_var.value = m * ra_var.value + (1 - m) * jax.lax.stop_gradient(var)
        steps.value = steps.value + 1
        return y * scale + bias


class MLP(nn.Module):
    """Dense layers with ReLU; ``norm``: None, "layer" or "batch" (`BatchRenorm`) before
    each ReLU (and, for "batch", on the input too, as CrossQ does). ``train`` selects the
    batch's statistics (and updates the running ones) over the running ones."""

    hidden: Sequence[int]
    out: int
    norm: str | None = None
    axis_name: str | None = None
    train: bool = False

    @nn.compact
    def __call__(self, x):
        def batch_norm(x):
            return BatchRenorm(self.train, axis_name=self.axis_name)(x)

        if self.norm == "batch":
            x = batch_norm(x)
        for h in self.hidden:
            x = nn.Dense(h)(x)
            if self.norm == "layer":
                x = nn.LayerNorm()(x)
            elif self.norm == "batch":
                x = batch_norm(x)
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


class GRUEncoder(nn.Module):
    """One step of a recurrent torso: a Dense layer with ReLU, then a GRU cell of
    ``units``; returns (carry, features), the two the same array (..., units)."""

    units: int

    @nn.compact
    def __call__(self, carry, obs):
        x = nn.relu(nn.Dense(self.units, name="embed")(obs))
        cell = nn.GRUCell(self.units, name="cell", recurrent_kernel_init=orthogonal)
        return cell(carry, x)


def orthogonal(key, shape, dtype=jnp.float32):
    """An orthogonal matrix (semi-orthogonal if not square) drawn uniformly: the polar
    factor of a Gaussian one, by Newton-Schulz iterations. Flax's own orthogonal
    initialiser takes a QR decomposition, a LAPACK call on the CPU, which deadlocked
    XLA's CPU runtime inside the large vmapped init of the generalist's mix (jax 0.10.2:
    the init never finished, using no CPU); matrix products alone do not."""
    x = jax.random.normal(key, shape, jnp.float32)
    tall = shape[-2] >= shape[-1]
    y = x if tall else x.T
    # Singular values in (0, 1] after this scaling; each step maps s -> 1.5 s - 0.5 s^3,
    # which takes them to 1 (a small one grows by half a step, so 80 steps reach 1e-13).
    y = y / jnp.linalg.norm(y)

    def step(_, y):
        return 1.5 * y - 0.5 * y @ (y.T @ y)

    y = jax.lax.fori_loop(0, 80, step, y)
    return (y if tall else y.T).astype(dtype)


class Critics(nn.Module):
    """``num`` independent Q(o, a) MLPs evaluated together: output (num, batch), or
    (num, batch, bins) histogram logits where ``bins`` > 0."""

    hidden: Sequence[int]
    num: int = 2
    norm: str | None = None
    bins: int = 0
    axis_name: str | None = None

    @nn.compact
    def __call__(self, obs, action, train: bool = False):
        x = jnp.concatenate([obs, action], axis=-1)
        ensemble = nn.vmap(
            MLP,
            variable_axes={"params": 0, "batch_stats": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=self.num,
        )
        out = ensemble(self.hidden, max(self.bins, 1), self.norm, self.axis_name, train)(x)
        return out if self.bins else out[..., 0]


def hl_gauss(target, low: float, high: float, bins: int, sigma: float):
    """The histogram of N(target, sigma^2) clipped to [low, high] over ``bins`` equal
    bins of that interval, (..., bins): the target of a distributional critic trained by
    cross-entropy (the "HL-Gauss" loss of Farebrother et al., 2024)."""
    edges = jnp.linspace(low, high, bins + 1, dtype=target.dtype)
    target = jnp.clip(target, low, high)[..., None]
    cdf = jax.scipy.special.erf((edges - target) / (jnp.sqrt(2.0) * sigma))
    mass = cdf[..., 1:] - cdf[..., :-1]
    return mass / jnp.maximum(cdf[..., -1:] - cdf[..., :1], 1e-6)


def bin_centres(low: float, high: float, bins: int):
    """The centre value of each histogram bin, (bins,)."""
    width = (high - low) / bins
    return low + width * (jnp.arange(bins) + 0.5)
