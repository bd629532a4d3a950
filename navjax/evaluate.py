"""Evaluation: run fresh episodes of a policy, vmapped, and score them (SPEC 7).

Rs, Rc, Rl are the success, collision and loss (timeout) rates in %, with Wilson
95% intervals; L_dis (m) and N_step are the mean path length and step count of the
successful episodes, with Student-t 95% intervals.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import navjax
from navjax.env import COLLISION, SUCCESS, TIMEOUT, EnvParams, NavEnv

Z95 = 1.959963984540054


def run_episodes(
    policy: Callable[[jnp.ndarray], jnp.ndarray],
    env: NavEnv,
    params: EnvParams,
    key: jax.Array,
    episodes: int,
    batch: int = 1000,
    trajectories: bool = False,
) -> dict[str, np.ndarray]:
    """Run ``episodes`` fresh episodes of ``policy`` (obs (n, obs) -> actions (n, 2)).

    Episodes run ``batch`` at a time, all of a batch vmapped in one compiled loop that
    stops when every episode has ended. Returns per-episode ``outcome`` (1 success,
    2 collision, 3 timeout), ``length`` (steps), ``path_length`` (m), ``return``, and
    with ``trajectories`` the positions (episodes, max_steps + 1, 2).
    """
    run = _compiled_batch(policy, env, params.max_steps, trajectories)
    out: dict[str, list] = {}
    for i, start in enumerate(range(0, episodes, batch)):
        n = min(batch, episodes - start)
        keys = jax.random.split(jax.random.fold_in(key, i), batch)
        res = jax.device_get(run(keys, params))
        for k, v in res.items():
            out.setdefault(k, []).append(np.asarray(v)[:n])
    return {k: np.concatenate(v) for k, v in out.items()}


_CACHE: dict = {}


def _compiled_batch(policy, env, max_steps, trajectories):
    cache_key = (policy, id(env), int(max_steps), trajectories)
    if cache_key in _CACHE:
        return _CACHE[cache_key]

    def run(keys, params):
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
        n = keys.shape[0]
        zeros = jnp.zeros(n)
        carry0 = dict(
            obs=obs,
            state=state,
            done=jnp.zeros(n, bool),
            outcome=jnp.zeros(n, jnp.int32),
            length=jnp.zeros(n, jnp.int32),
            ret=zeros,
            t=jnp.zeros((), jnp.int32),
        )
        if trajectories:
            carry0["path"] = jnp.zeros((n, max_steps + 1, 2)).at[:, 0].set(state.pos)

        def cond(c):
            return ~jnp.all(c["done"]) & (c["t"] < max_steps)

        def body(c):
            action = policy(c["obs"])
            obs, state, reward, done, info = jax.vmap(env.step, in_axes=(None, 0, 0, None))(
                keys[0], c["state"], action, params
            )
            live = ~c["done"]
            keep = lambda new, old: jnp.where(  # noqa: E731
                live.reshape((-1,) + (1,) * (new.ndim - 1)), new, old
            )
            new = dict(
                obs=keep(obs, c["obs"]),
                state=jax.tree.map(keep, state, c["state"]),
                done=c["done"] | done,
                outcome=jnp.where(live & done, info["outcome"], c["outcome"]),
                length=c["length"] + live,
                ret=c["ret"] + jnp.where(live, reward, 0.0),
                t=c["t"] + 1,
            )
            if trajectories:
                new["path"] = c["path"].at[:, c["t"] + 1].set(new["state"].pos)
            return new

        c = jax.lax.while_loop(cond, body, carry0)
        res = dict(
            outcome=c["outcome"],
            length=c["length"],
            path_length=c["state"].path_length,
            ret=c["ret"],
        )
        if trajectories:
            res["path"] = c["path"]
        return res

    fn = jax.jit(run)
    _CACHE[cache_key] = fn
    return fn


def wilson(successes: int, n: int) -> tuple[float, float]:
    """Wilson score 95% interval of a proportion, in [0, 1]."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + Z95**2 / n
    centre = (p + Z95**2 / (2 * n)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_ci(values: np.ndarray) -> tuple[float, tuple[float, float]]:
    """Mean and its Student-t 95% interval (NaNs when empty)."""
    values = np.asarray(values, float)
    n = values.size
    if n == 0:
        return float("nan"), (float("nan"), float("nan"))
    mean = float(values.mean())
    if n == 1:
        return mean, (mean, mean)
    from scipy import stats

    half = float(stats.t.ppf(0.975, n - 1) * values.std(ddof=1) / math.sqrt(n))
    return mean, (mean - half, mean + half)


def metrics(outcome: np.ndarray, length: np.ndarray, path_length: np.ndarray) -> dict:
    """Rs, Rc, Rl (%), L_dis (m), N_step, each {"value", "ci95"}, plus ``episodes``."""
    outcome = np.asarray(outcome)
    n = int(outcome.size)
    out: dict = {"episodes": n}
    for name, code in (("Rs", SUCCESS), ("Rc", COLLISION), ("Rl", TIMEOUT)):
        k = int(np.sum(outcome == code))
        lo, hi = wilson(k, n)
        out[name] = {"value": 100.0 * k / max(n, 1), "ci95": [100.0 * lo, 100.0 * hi]}
    ok = outcome == SUCCESS
    for name, values in (("L_dis", path_length), ("N_step", length)):
        mean, (lo, hi) = mean_ci(np.asarray(values)[ok])
        out[name] = {"value": mean, "ci95": [lo, hi]}
    return out


def evaluate(
    policy: Callable[[jnp.ndarray], jnp.ndarray],
    scenario: str,
    key: jax.Array,
    episodes: int = 1000,
    **overrides,
) -> dict:
    """Metrics of ``policy`` over ``episodes`` fresh episodes of ``scenario``."""
    env, params = navjax.make_env(scenario, **overrides)
    res = run_episodes(policy, env, params, key, episodes)
    out = metrics(res["outcome"], res["length"], res["path_length"])
    out["scenario"] = scenario
    return out
