"""Flights driven from the host: a policy outside JAX (PyTorch, ONNX, another
library's agent) on stored episodes, and one episode recorded frame by frame for
animations."""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from navjax.env import EnvParams, NavEnv
from navjax.evaluation.rollouts import _advance, _carry, _in_batches, _results, _start


@functools.lru_cache(maxsize=16)
def _host_programs(env: NavEnv):
    def start(scenes, params):
        return _carry(*_start(env, scenes, params, True, False), False, 0)

    start = jax.jit(start)
    advance = jax.jit(functools.partial(_advance, env))
    return start, advance


def run_scenes_host(
    predict: Callable[[np.ndarray], np.ndarray],
    env: NavEnv,
    params: EnvParams,
    scenes,
    batch: int = 1000,
) -> dict[str, np.ndarray]:
    """`run_scenes` for a policy outside JAX: ``predict`` maps a NumPy batch of
    observations (n, obs) float32 to actions (n, 2) in [-1, 1] (a PyTorch or ONNX
    policy, another library's agent). The environment steps stay compiled; the loop
    and the policy run on the host. For the same policy it agrees with `run_scenes`
    up to float rounding (computed outside the compiled loop, the policy may round
    differently, enough to move a marginal flight)."""
    start, advance = _host_programs(env)
    max_steps = int(params.max_steps)

    def run_batch(chunk):
        c = start(chunk, params)
        for _ in range(max_steps):
            if bool(jnp.all(c["done"])):
                break
            obs = np.asarray(c["obs"], np.float32)
            action = np.asarray(predict(obs), np.float32)
            if action.shape != (obs.shape[0], env.num_actions):
                raise ValueError(
                    f"the policy returned actions of shape {action.shape} for {obs.shape[0]} "
                    f"observations; expected ({obs.shape[0]}, {env.num_actions})"
                )
            c = advance(c, jnp.asarray(action), params)
        return _results(c)

    return _in_batches(scenes, batch, run_batch)


def record_episode(policy, env: NavEnv, params: EnvParams, key: jax.Array) -> dict:
    """One episode step by step, for animations: pos, yaw, beams, obstacle centres
    (T + 1 frames, up to the step where it ended) and its outcome."""

    steps = int(params.max_steps)

    @jax.jit
    def run(policy, key, params):
        obs, state = env.reset(key, params)

        def body(carry, _):
            obs, state, done, outcome = carry
            action = policy(obs[None])[0]
            obs2, state2, _, d, info = env.step(key, state, action, params)
            keep = lambda new, old: jnp.where(done, old, new)  # noqa: E731
            state2 = jax.tree.map(keep, state2, state)
            outcome = jnp.where(done, outcome, info["outcome"])
            frame = (state2.pos, state2.yaw, state2.beam_distances, state2.obstacles.center)
            return (keep(obs2, obs), state2, done | d, outcome), frame

        first = (state.pos, state.yaw, state.beam_distances, state.obstacles.center)
        carry = (obs, state, jnp.zeros((), bool), jnp.zeros((), jnp.int32))
        (_, _, _, outcome), frames = jax.lax.scan(body, carry, None, steps)
        frames = jax.tree.map(lambda f, x: jnp.concatenate([f[None], x]), first, frames)
        return frames, outcome, state.obstacles, state.goal

    frames, outcome, obstacles, goal = jax.device_get(run(policy, key, params))
    pos = np.asarray(frames[0])
    moved = np.flatnonzero(np.any(np.diff(pos, axis=0) != 0, axis=1))
    end = int(moved[-1]) + 2 if moved.size else 1
    names = ("pos", "yaw", "beams", "center")
    return {
        **{n: np.asarray(f)[:end] for n, f in zip(names, frames, strict=True)},
        "outcome": int(outcome),
        "obstacles": obstacles,
        "goal": np.asarray(goal),
    }
