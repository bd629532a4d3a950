"""n-step returns from a window of each environment's last n transitions."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from navjax.agents import Transition


def push(window: dict, step: Transition, done: jnp.ndarray, n: int, gamma: float):
    """Push this iteration's transitions into the window (leading axis ``n``, oldest
    first) and return it with the n-step transition of its oldest entry: the discounted
    rewards up to n steps or to the end of its episode (a success, collision or
    timeout), whichever comes first, bootstrapping from the observation after the last
    of them."""
    new = {**step._asdict(), "done": done.astype(jnp.float32)}
    del new["discount"]
    window = jax.tree.map(lambda w, x: jnp.concatenate([w[1:], x[None]]), window, new)
    ended = window["done"]  # (n, num_envs)
    # Entry k counts while no earlier entry ended its episode.
    counts = jnp.concatenate([jnp.ones_like(ended[:1]), jnp.cumprod(1.0 - ended, 0)[:-1]])
    powers = gamma ** jnp.arange(n, dtype=jnp.float32)
    reward = (counts * powers[:, None] * window["reward"]).sum(0)
    m = counts.sum(0)
    last = (m - 1).astype(jnp.int32)
    envs = jnp.arange(ended.shape[1])
    out = Transition(
        obs=window["obs"][0],
        action=window["action"][0],
        reward=reward,
        next_obs=window["next_obs"][last, envs],
        terminal=window["terminal"][last, envs],
        discount=jnp.power(jnp.float32(gamma), m),
        demo=None if window["demo"] is None else window["demo"][0],
    )
    return window, out
