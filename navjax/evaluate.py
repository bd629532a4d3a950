"""Evaluation: run fresh episodes of a policy, vmapped, and score them (SPEC 7).

Rs, Rc, Rl are the success, collision and loss (timeout) rates in %, with Wilson
95% intervals; L_dis (m) and N_step are the mean path length and step count of the
successful episodes, with Student-t 95% intervals.
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import navjax
from navjax import ahead as ahead_lib
from navjax.env import COLLISION, SUCCESS, TIMEOUT, EnvParams, NavEnv
from navjax.policy import Policy
from navjax.xla import counted

Z95 = 1.959963984540054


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
    if not isinstance(policy, jax.tree_util.Partial) and not hasattr(policy, "params"):
        policy = jax.tree_util.Partial(policy)
    if isinstance(policy, Policy) and policy.name:
        policy = policy.replace(name="")  # a label, not the architecture: one program for all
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


def evaluation_program(policy, scenario: str, width: int, **overrides):
    """The jitted program that flies ``width`` episodes of ``scenario`` with ``policy``
    (whose parameters may be `jax.ShapeDtypeStruct`s), and example arguments for it."""
    env, params = navjax.make_env(scenario, **overrides)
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

        def cond(c):
            return ~jnp.all(c["done"]) & (c["t"] < max_steps)

        def body(c):
            return _advance(env, c, policy(c["obs"]), params)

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
    width: int | None = None,
    **overrides,
) -> dict:
    """Metrics of ``policy`` over ``episodes`` fresh episodes of ``scenario``, flown
    ``width`` at a time (`run_episodes`)."""
    env, params = navjax.make_env(scenario, **overrides)
    res = run_episodes(policy, env, params, key, episodes, width=width)
    out = metrics(res["outcome"], res["length"], res["path_length"])
    out["scenario"] = scenario
    return out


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


def _table(result: dict) -> str:
    rows = [f"{result['scenario']}: {result['episodes']} episodes"]
    for name, unit in (("Rs", "%"), ("Rc", "%"), ("Rl", "%"), ("L_dis", " m"), ("N_step", "")):
        m = result[name]
        rows.append(
            f"  {name:<7}{m['value']:9.2f}{unit:<3} 95% CI [{m['ci95'][0]:.2f}, {m['ci95'][1]:.2f}]"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json
    import sys
    from pathlib import Path

    from navjax.policy import PolicyError, load_policy

    ap = argparse.ArgumentParser(
        prog="python -m navjax.evaluate", description="Evaluate a trained policy on a scenario."
    )
    ap.add_argument("--run", required=True, help="run directory (or policy directory)")
    ap.add_argument("--scenario", default="train", help="a scenario name, or a scene file (.yaml)")
    ap.add_argument(
        "--suite", help="a suite file (.npz, python -m navjax.suite): its stored episodes"
    )
    ap.add_argument("--episodes", type=int, default=1000, help="fresh episodes (not with --suite)")
    ap.add_argument("--seed", type=int, default=0, help="their eval_key seed")
    ap.add_argument(
        "--dynamics",
        choices=("kinematic", "mjx"),
        default="kinematic",
        help="how the UAV executes its commands: exactly, or as an MJX quadrotor",
    )
    ap.add_argument("--json", help="write the metrics here")
    ap.add_argument("--gif", help="write an animation of one episode here")
    ap.add_argument("--trajectories", help="write a trajectory figure (PNG) here")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes={args.episodes} must be >= 1", file=sys.stderr)
        return 2
    if args.suite and (args.gif or args.trajectories):
        print("error: --gif and --trajectories take a --scenario, not a --suite", file=sys.stderr)
        return 2
    try:
        policy = load_policy(args.run)
        if args.suite:
            from navjax import suite as suite_lib

            suite = suite_lib.load(args.suite)
        else:
            env, params = navjax.make_env(
                args.scenario, state_space=policy.state_space, dynamics=args.dynamics
            )
    except (PolicyError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.suite:
        result = suite_lib.evaluate(policy, suite, dynamics=args.dynamics)
        result.update(suite=str(args.suite), run=str(args.run), dynamics=args.dynamics)
        result["scenario"] = f"{args.suite} ({suite.name}, seed {suite.meta.get('seed')})"
    else:
        key = eval_key(args.seed)
        res = run_episodes(policy, env, params, key, args.episodes)
        result = metrics(res["outcome"], res["length"], res["path_length"])
        result.update(
            scenario=args.scenario, seed=args.seed, run=str(args.run), dynamics=args.dynamics
        )
    print(_table(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2))
    if args.trajectories:
        from navjax import plots

        n = min(args.episodes, 100)
        tr = run_episodes(policy, env, params, key, n, trajectories=True, same_scene=True)
        plots.trajectories(
            tr["obstacles"],
            tr["path"],
            tr["outcome"],
            tr["length"],
            args.trajectories,
            start=params.start,
            goals=tr["goal"],
            title=f"{policy.name or args.run} on {args.scenario}, {n} flights",
        )
    if args.gif:
        from navjax import plots
        from navjax.env.lidar import beam_angles

        ep = record_episode(policy, env, params, key)
        plots.episode_gif(
            ep, ep["obstacles"], np.asarray(beam_angles(params)), args.gif, goal=ep["goal"]
        )
        print(
            f"wrote {args.gif} ({len(ep['pos'])} frames, outcome "
            f"{('running', 'success', 'collision', 'timeout')[ep['outcome']]})"
        )
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
