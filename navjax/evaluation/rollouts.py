"""Rollouts: fresh episodes of a policy, or stored ones, flown vmapped in one compiled
program, and scored (`navjax.evaluation.metrics`).

An evaluation of n episodes flies those of `batch_keys`: keys drawn `BATCH` at a time
from ``eval_key(seed)``, so that the episodes are the same whatever the width of the
program that flies them. One program per environment and width serves every policy of
the same shapes, compiled once per process (ahead, where a run asks for it).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import navjax
from navjax import ahead as ahead_lib
from navjax.env import EnvParams, NavEnv
from navjax.evaluation.metrics import metrics
from navjax.policy import Policy
from navjax.xla import counted

# Episodes are drawn this many at a time (`batch_keys`): an evaluation of n episodes
# flies the same episodes whatever the width of the program that flies them.
BATCH = 1000


# Evaluation keys come from their own stream: jax.random.key(seed) folded with this
# constant, never a key that training derives from the same seed.
EVAL_STREAM = 0x5EED_E7A1


def eval_key(seed: int) -> jax.Array:
    return jax.random.fold_in(jax.random.key(seed), EVAL_STREAM)


def run_episodes(
    policy: Callable[[jnp.ndarray], jnp.ndarray],
    env: NavEnv,
    params: EnvParams,
    key: jax.Array,
    episodes: int,
    batch: int = BATCH,
    trajectories: bool = False,
    same_scene: bool = False,
    width: int | None = None,
) -> dict[str, np.ndarray]:
    """Run ``episodes`` fresh episodes of ``policy`` (obs (n, obs) -> actions (n, 2)).

    The episodes' keys are drawn ``batch`` at a time (fewer if fewer are asked for), and
    the episodes fly ``width`` at a time (default: as they are drawn), vmapped in one
    compiled loop that stops when every episode of the call has ended. The width
    changes how many programs a process compiles, not the episodes nor their results:
    an episode's flight does not depend on the others in its call. A `navjax.Policy`
    (or any pytree callable) is an argument of the compiled loop, so policies of one
    architecture share a program.

    Returns per-episode ``outcome`` (1 success, 2 collision, 3 timeout), ``length``
    (steps), ``path_length`` (m) and ``return``; with ``trajectories`` also ``path``,
    the positions (episodes, max_steps + 1, 2), and ``obstacles`` and ``goal``, the
    first episode's obstacles at reset and its goal. With ``same_scene`` every episode
    flies the first episode's scene and goal, from its own start heading (for
    trajectory figures).
    """
    policy = _program_arg(policy)
    run = _batch_runner(env, int(params.max_steps), trajectories, same_scene)
    batch = max(1, min(batch, episodes))
    width = batch if width is None else max(1, min(width, batch))
    out: dict[str, list] = {}
    first = None
    for i, start in enumerate(range(0, episodes, batch)):
        n = min(batch, episodes - start)
        keys = batch_keys(key, i, batch)[:n]
        for j in range(0, n, width):
            # The last call of a batch is padded to the width by repeating its last key.
            part = keys if width == n else keys[np.minimum(np.arange(j, j + width), n - 1)]
            res = jax.device_get(_call(run, policy, part, params))
            scene = (res.pop("obstacles", None), res.pop("goal", None))
            if first is None:
                first = scene
            for k, v in res.items():
                out.setdefault(k, []).append(np.asarray(v)[: min(width, n - j)])
    result = {k: np.concatenate(v) for k, v in out.items()}
    if trajectories:
        result["obstacles"], result["goal"] = first
    return result


def batch_keys(key: jax.Array, i: int, batch: int) -> jax.Array:
    """The episode keys of batch ``i`` of an evaluation from ``key`` (`run_episodes`
    and the suites drawn from a seed both take them from here)."""
    return jax.random.split(jax.random.fold_in(key, i), batch)


def _program_arg(policy):
    """A policy as a program argument: a pytree whose leaves are its numbers (a plain
    function, not a pytree, is wrapped). A policy with memory (``initial_carry`` and ``step``, such
    as `navjax.classical.Bug`) is one already."""
    if isinstance(policy, Policy) and policy.name:
        policy = policy.replace(name="")  # a label, not the architecture: one program for all
    if hasattr(policy, "initial_carry"):
        return policy
    if jax.tree_util.treedef_is_leaf(jax.tree_util.tree_structure(policy)):
        policy = jax.tree_util.Partial(policy)  # a plain callable; a pytree keeps its leaves
    return policy


# Programs compiled ahead of their first use (`precompile`), by runner and argument
# signature: a call waits for a compilation under way instead of starting a second one.
_AHEAD: dict[tuple, ahead_lib.Ahead] = {}


_AHEAD_LOCK = threading.Lock()


def _call(run, *args):
    """``run(*args)``, through the program compiled ahead for these args if there is one
    (waiting for it while it compiles; where it failed, the plain call compiles and
    reports what is wrong)."""
    with _AHEAD_LOCK:
        program = _AHEAD.get((run, ahead_lib.signature(*args)))
    return run(*args) if program is None else program(*args)


def _scene(scenario, overrides: dict) -> tuple[NavEnv, EnvParams]:
    """The environment of a scenario name, scene file, or `EnvParams` given whole (a
    training mix's: no overrides then)."""
    if isinstance(scenario, EnvParams):
        if overrides:
            raise ValueError("overrides apply to a scenario name, not to params given whole")
        return NavEnv(), scenario
    return navjax.make_env(scenario, **overrides)


def evaluation_program(policy, scenario, width: int, **overrides):
    """The jitted program that flies ``width`` episodes of ``scenario`` (a name, a
    scene file or `EnvParams`) with ``policy`` (whose parameters may be
    `jax.ShapeDtypeStruct`s), and example arguments for it."""
    env, params = _scene(scenario, overrides)
    run = _batch_runner(env, int(params.max_steps), False, False)
    keys = jax.random.split(jax.random.key(0), max(1, width))
    return run, (_program_arg(policy), keys, params)


def precompile(policy, scenario: str, width: int, **overrides) -> ahead_lib.Ahead:
    """Start compiling, in a compile thread (`navjax.ahead`), the program that
    ``evaluate(policy, scenario, key, episodes, width=width, **overrides)`` runs, without
    running it (for an evaluation to come). From now on that evaluation waits for this
    compilation instead of starting its own."""
    run, args = evaluation_program(policy, scenario, width, **overrides)
    key = (run, ahead_lib.signature(*args))
    with _AHEAD_LOCK:
        if key not in _AHEAD:
            _AHEAD[key] = ahead_lib.compile_ahead(run, *args)
        return _AHEAD[key]


def _start(env: NavEnv, source, params: EnvParams, from_scenes: bool, same_scene: bool):
    """Observations and states of a batch: drawn from keys (n,), or started from a
    batched `Scene`; with ``same_scene`` every episode gets the first one's scene."""
    if from_scenes:
        return jax.vmap(env.reset_to, in_axes=(0, None))(source, params)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(source, params)
    if same_scene:
        one = jax.tree.map(lambda x: x[0], state)
        state = jax.vmap(lambda s: s.replace(obstacles=one.obstacles, goal=one.goal))(state)
        beams = jax.vmap(env.lidar, in_axes=(0, None))(state, params)
        state = state.replace(beam_distances=beams)
        obs = jax.vmap(env.observation, in_axes=(0, None))(state, params)
    return obs, state


def _carry(obs, state, trajectories: bool, max_steps: int) -> dict:
    n = obs.shape[0]
    carry = dict(
        obs=obs,
        state=state,
        done=jnp.zeros(n, bool),
        outcome=jnp.zeros(n, jnp.int32),
        length=jnp.zeros(n, jnp.int32),
        ret=jnp.zeros(n),
        t=jnp.zeros((), jnp.int32),
    )
    if trajectories:
        carry["path"] = jnp.zeros((n, max_steps + 1, 2)).at[:, 0].set(state.pos)
    return carry


def _advance(env: NavEnv, c: dict, action, params: EnvParams) -> dict:
    """One step of every episode still flying; ended ones keep their last state."""
    obs, state, reward, done, info = jax.vmap(env.step, in_axes=(None, 0, 0, None))(
        jax.random.key(0),
        c["state"],
        action,
        params,  # the key is unused (deterministic)
    )
    live = ~c["done"]

    def keep(new, old):
        return jnp.where(live.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)

    new = dict(
        obs=keep(obs, c["obs"]),
        state=jax.tree.map(keep, state, c["state"]),
        done=c["done"] | done,
        outcome=jnp.where(live & done, info["outcome"], c["outcome"]),
        length=c["length"] + live,
        ret=c["ret"] + jnp.where(live, reward, 0.0),
        t=c["t"] + 1,
    )
    if "path" in c:
        new["path"] = c["path"].at[:, c["t"] + 1].set(new["state"].pos)
    return new


def _results(c: dict, first_state=None) -> dict:
    res = dict(
        outcome=c["outcome"],
        length=c["length"],
        path_length=c["state"].path_length,
        ret=c["ret"],
    )
    if "path" in c:
        res["path"] = c["path"]
        res["obstacles"] = jax.tree.map(lambda x: x[0], first_state.obstacles)
        res["goal"] = first_state.goal[0]
    return res


@functools.lru_cache(maxsize=64)
def _batch_runner(
    env: NavEnv, max_steps: int, trajectories: bool, same_scene: bool, from_scenes: bool = False
):
    @counted("run_episodes")
    def run(policy, source, params):
        obs, state = _start(env, source, params, from_scenes, same_scene)
        carry0 = _carry(obs, state, trajectories, max_steps)
        remembers = hasattr(policy, "initial_carry")
        if remembers:
            carry0["memory"] = policy.initial_carry(obs.shape[0])

        def cond(c):
            return ~jnp.all(c["done"]) & (c["t"] < max_steps)

        def body(c):
            if not remembers:
                return _advance(env, c, policy(c["obs"]), params)
            action, memory = policy.step(c["memory"], c["obs"])
            return {**_advance(env, c, action, params), "memory": memory}

        return _results(jax.lax.while_loop(cond, body, carry0), state)

    return jax.jit(run)


def scene_batches(scenes, batch: int):
    """``(start, n)`` and the batch of ``scenes`` from ``start``, padded to ``batch``
    episodes by repeating the last (so that every batch runs one program)."""
    total = int(np.shape(scenes.heading)[0])
    for start in range(0, total, batch):
        n = min(batch, total - start)
        idx = np.minimum(np.arange(start, start + batch), total - 1)
        yield start, n, jax.tree.map(lambda x, i=idx: jnp.asarray(np.asarray(x)[i]), scenes)


def run_scenes(
    policy: Callable[[jnp.ndarray], jnp.ndarray],
    env: NavEnv,
    params: EnvParams,
    scenes,
    batch: int = 1000,
) -> dict[str, np.ndarray]:
    """`run_episodes` on given episodes: ``scenes`` is a batched `Scene` (a suite's),
    each episode starting from its own layout exactly as given."""
    policy = _program_arg(policy)
    run = _batch_runner(env, int(params.max_steps), False, False, True)
    return _in_batches(scenes, batch, lambda chunk: _call(run, policy, chunk, params))


def _in_batches(scenes, batch: int, run_batch) -> dict[str, np.ndarray]:
    """``run_batch`` on the batches of ``scenes`` (`scene_batches`), its per-episode
    results joined, the padding dropped."""
    total = int(np.shape(scenes.heading)[0])
    out: dict[str, list] = {}
    for _, n, chunk in scene_batches(scenes, max(1, min(batch, total))):
        for k, v in jax.device_get(run_batch(chunk)).items():
            out.setdefault(k, []).append(np.asarray(v)[:n])
    return {k: np.concatenate(v) for k, v in out.items()}


def evaluate(
    policy: Callable[[jnp.ndarray], jnp.ndarray],
    scenario: str | EnvParams,
    key: jax.Array,
    episodes: int = 1000,
    width: int | None = None,
    **overrides,
) -> dict:
    """Metrics of ``policy`` over ``episodes`` fresh episodes of ``scenario`` (a name, a
    scene file, or `EnvParams` such as a training mix's), flown ``width`` at a time
    (`run_episodes`)."""
    env, params = _scene(scenario, overrides)
    res = run_episodes(policy, env, params, key, episodes, width=width)
    out = metrics(res["outcome"], res["length"], res["path_length"])
    out["scenario"] = scenario if isinstance(scenario, str) else "mix"
    return out
