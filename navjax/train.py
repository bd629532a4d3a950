"""Training: one fused, jitted program of environments, replay buffer and updates.

``make_train(config)`` returns a `Trainer`, callable as a pure ``train(key)`` that
``jax.jit`` compiles whole and ``jax.vmap`` runs for several seeds at once. Inside, a
``lax.scan`` over iterations of

    act with the current policy in num_envs vmapped environments (auto-reset)
    -> add the transitions to the replay buffer (flashbax, in device memory)
    -> updates_per_iter gradient updates on sampled batches,

with the episode counter E carried in the state and passed to the environment, whose
traced schedule functions turn it into the reward coefficients. The host sees the run
in chunks (``Trainer.chunk``: a scan of ``iters_per_chunk`` iterations per call) for
progress, logging and checkpoints.

    python -m navjax.train                               # configs/ours.yaml defaults
    python -m navjax.train --config configs/td3.yaml seed=3 env.num_envs=64
    python -m navjax.train --resume runs/ours
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

from navjax.xla import configure_cpu

if __name__ == "__main__":
    configure_cpu()

import flashbax as fbx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from flax import struct  # noqa: E402

from navjax import config as config_lib  # noqa: E402
from navjax.agents import Transition, make_agent  # noqa: E402
from navjax.env import COLLISION, SUCCESS, TIMEOUT, EnvState, VecEnv  # noqa: E402
from navjax.env.reward import reward_coefficients  # noqa: E402

COUNTS = ("episodes", "successes", "collisions", "timeouts", "return_sum", "length_sum")


@struct.dataclass
class RunnerState:
    """Everything a training run carries from one iteration to the next."""

    agent: Any
    buffer: Any
    env_state: EnvState
    obs: jnp.ndarray  # (num_envs, obs_size)
    key: jnp.ndarray  # raw key data (uint32), so that checkpoints hold plain arrays
    episode: jnp.ndarray  # E: episodes ended so far, over all environments
    env_steps: jnp.ndarray
    iteration: jnp.ndarray
    ep_return: jnp.ndarray  # (num_envs,) return of the running episodes
    ep_length: jnp.ndarray  # (num_envs,)


class Trainer:
    """The compiled pieces of a training run for one `Config`."""

    def __init__(self, cfg: config_lib.Config):
        config_lib.validate(cfg)
        self.cfg = cfg
        a, t = cfg.agent, cfg.train
        self.env, self.params = config_lib.make_train_env(cfg)
        self.venv = VecEnv(self.env, cfg.env.num_envs)
        self.agent = make_agent(a)
        self.obs_size = self.params.observation_size
        self.buffer = fbx.make_item_buffer(
            max_length=a.buffer_size,
            min_length=a.batch_size,
            sample_batch_size=a.batch_size,
            add_batches=True,
        )
        self.num_iters = math.ceil(t.total_env_steps / cfg.env.num_envs)
        self.num_chunks = math.ceil(self.num_iters / t.iters_per_chunk)

    # State ---------------------------------------------------------------------------
    def init(self, key: jax.Array) -> RunnerState:
        k_agent, k_env, key = jax.random.split(key, 3)
        agent = self.agent.init(k_agent, self.obs_size, 2)
        obs, env_state = self.venv.reset(k_env, self.params)
        n = self.cfg.env.num_envs
        example = Transition(
            obs=jnp.zeros(self.obs_size),
            action=jnp.zeros(2),
            reward=jnp.zeros(()),
            next_obs=jnp.zeros(self.obs_size),
            terminal=jnp.zeros(()),
        )
        return RunnerState(
            agent=agent,
            buffer=self.buffer.init(example),
            env_state=env_state,
            obs=obs,
            key=jax.random.key_data(key),
            episode=jnp.zeros((), jnp.float32),
            env_steps=jnp.zeros((), jnp.int32),
            iteration=jnp.zeros((), jnp.int32),
            ep_return=jnp.zeros(n),
            ep_length=jnp.zeros(n, jnp.int32),
        )

    # One iteration ------------------------------------------------------------------
    def _updates(self, agent, buffer, key):
        def one(agent, k):
            k_sample, k_update = jax.random.split(k)
            batch = self.buffer.sample(buffer, k_sample).experience
            return self.agent.update(agent, batch, k_update)

        keys = jax.random.split(key, self.cfg.train.updates_per_iter)
        agent, metrics = jax.lax.scan(one, agent, keys)
        return agent, jax.tree.map(jnp.mean, metrics)

    def _no_updates(self, agent, buffer, key):
        shapes = jax.eval_shape(self._updates, agent, buffer, key)[1]
        return agent, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

    def _iteration(self, rs: RunnerState, _):
        t = self.cfg.train
        key, k_act, k_random, k_step, k_update = jax.random.split(
            jax.random.wrap_key_data(rs.key), 5
        )
        explore = self.agent.act(rs.agent, rs.obs, k_act)
        random = jax.random.uniform(k_random, explore.shape, minval=-1.0, maxval=1.0)
        action = jnp.where(rs.env_steps < t.learning_starts, random, explore)
        params = self.params.replace(episode=rs.episode)
        obs, env_state, reward, done, info = self.venv.step(k_step, rs.env_state, action, params)
        terminal = (done & ~info["truncated"]).astype(jnp.float32)
        buffer = self.buffer.add(
            rs.buffer, Transition(rs.obs, action, reward, info["next_obs"], terminal)
        )
        ep_return = rs.ep_return + reward
        ep_length = rs.ep_length + 1
        outcome = info["outcome"]
        stats = {
            "episodes": done.sum(),
            "successes": (outcome == SUCCESS).sum(),
            "collisions": (outcome == COLLISION).sum(),
            "timeouts": (outcome == TIMEOUT).sum(),
            "return_sum": jnp.where(done, ep_return, 0.0).sum(),
            "length_sum": jnp.where(done, ep_length, 0).sum(),
        }
        env_steps = rs.env_steps + self.cfg.env.num_envs
        ready = (env_steps >= t.learning_starts) & self.buffer.can_sample(buffer)
        if t.updates_per_iter:
            agent, upd = jax.lax.cond(
                ready, self._updates, self._no_updates, rs.agent, buffer, k_update
            )
        else:
            agent, upd, ready = rs.agent, {}, jnp.zeros((), bool)
        rs = RunnerState(
            agent=agent,
            buffer=buffer,
            env_state=env_state,
            obs=obs,
            key=jax.random.key_data(key),
            episode=rs.episode + done.sum(),
            env_steps=env_steps,
            iteration=rs.iteration + 1,
            ep_return=jnp.where(done, 0.0, ep_return),
            ep_length=jnp.where(done, 0, ep_length),
        )
        return rs, {**stats, **upd, "updated": ready}

    # A chunk and the whole run -------------------------------------------------------
    def chunk(self, rs: RunnerState) -> tuple[RunnerState, dict]:
        """``iters_per_chunk`` iterations; returns the state and the chunk's summary."""
        rs, per_iter = jax.lax.scan(self._iteration, rs, None, self.cfg.train.iters_per_chunk)
        updated = per_iter.pop("updated")
        n_upd = updated.sum()
        summary = {k: per_iter.pop(k).sum() for k in COUNTS}
        weight = updated / jnp.maximum(n_upd, 1)
        summary.update({k: (v * weight).sum() for k, v in per_iter.items()})
        summary["updates"] = n_upd * self.cfg.train.updates_per_iter
        eps = reward_coefficients(rs.episode, self.params)
        summary.update(eps1=eps[0], eps2=eps[1], eps3=eps[2])
        summary.update(env_steps=rs.env_steps, episode=rs.episode)
        return rs, summary

    def __call__(self, key: jax.Array) -> tuple[RunnerState, dict]:
        """The whole run as one pure function: the final state and per-chunk summaries
        stacked (num_chunks, ...). ``max_episodes`` is applied by the command only."""
        rs = self.init(key)
        return jax.lax.scan(lambda rs, _: self.chunk(rs), rs, None, self.num_chunks)


def make_train(cfg: config_lib.Config) -> Trainer:
    """``train = make_train(cfg)``; ``jax.jit(train)(key)`` runs the whole training."""
    return Trainer(cfg)


# The command -------------------------------------------------------------------------


def summarise_chunk(raw: dict, chunk_index: int, seconds: float, recent) -> dict:
    """One metrics record from a chunk's raw sums; ``recent`` collects (episodes,
    successes) of the chunks so far for the success rate over the last >= 200 episodes."""
    m = {k: float(np.asarray(v)) for k, v in raw.items()}
    n = m["episodes"]
    out = {
        "chunk": chunk_index,
        "env_steps": int(m.pop("env_steps")),
        "episodes": int(m.pop("episode")),
        "time_s": seconds,
        "episodes_in_chunk": int(n),
        "success_rate": m["successes"] / n if n else None,
        "collision_rate": m["collisions"] / n if n else None,
        "timeout_rate": m["timeouts"] / n if n else None,
        "episode_return": m["return_sum"] / n if n else None,
        "episode_length": m["length_sum"] / n if n else None,
    }
    recent.append((n, m["successes"]))
    window = [0, 0]
    for e, s in reversed(recent):
        window[0] += e
        window[1] += s
        if window[0] >= 200:
            break
    out["recent_success_rate"] = window[1] / window[0] if window[0] else None
    for k in COUNTS:
        m.pop(k)
    out.update(m)
    return out


def _unique_run_dir(root: Path, name: str) -> Path:
    path = root / name
    k = 1
    while path.exists():
        path = root / f"{name}-{k}"
        k += 1
    return path


def export_policy(run_dir: Path, trainer: Trainer, rs: RunnerState) -> Path:
    """Write the trained actor and the run's config as ``run_dir/policy``."""
    from navjax.policy import save_policy

    return save_policy(run_dir / "policy", trainer.cfg, trainer.agent.actor_params(rs.agent))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m navjax.train",
        description="Train a navjax agent. Overrides are key=value, e.g. agent.batch_size=256.",
    )
    ap.add_argument("--config", help="YAML config (default: the shipped ours config)")
    ap.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("overrides", nargs="*", help="key=value overrides")
    args = ap.parse_args(argv)

    try:
        if args.resume:
            run_dir = Path(args.resume)
            saved = run_dir / "config.yaml"
            if not saved.is_file():
                raise config_lib.ConfigError(f"--resume {args.resume!r}: no config.yaml in it")
            if args.config or args.overrides:
                raise config_lib.ConfigError("--resume takes the run's own config: no overrides")
            cfg = config_lib.load(saved)
        else:
            cfg = config_lib.load(args.config, args.overrides)
    except config_lib.ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return run(cfg, run_dir if args.resume else None, progress=not args.no_progress)


def run(cfg: config_lib.Config, resume_dir: Path | None = None, progress: bool = True) -> int:
    """Train ``cfg`` (or continue ``resume_dir``) with progress, logs and checkpoints."""
    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    from navjax import checkpoint
    from navjax.evaluate import evaluate

    trainer = make_train(cfg)
    if resume_dir is None:
        run_dir = _unique_run_dir(Path(cfg.run_dir), cfg.name)
        run_dir.mkdir(parents=True)
        (run_dir / "config.yaml").write_text(config_lib.to_yaml(cfg))
    else:
        run_dir = resume_dir
    print(
        f"run: {run_dir}  ({cfg.agent.algo}, {cfg.env.state_space} state, "
        f"{cfg.env.reward_schedule} reward, {cfg.env.num_envs} envs, "
        f"{trainer.num_chunks} chunks of {cfg.train.iters_per_chunk} iterations)",
        flush=True,
    )

    t_start = time.perf_counter()
    key = jax.random.key(cfg.seed)
    init = jax.jit(trainer.init)
    chunk = jax.jit(trainer.chunk, donate_argnums=0)
    done_chunks = 0
    if resume_dir is not None:
        try:
            done_chunks, rs = checkpoint.restore(run_dir, jax.eval_shape(init, key))
        except checkpoint.CheckpointError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        print(f"resuming after chunk {done_chunks} of {trainer.num_chunks}", flush=True)
    else:
        rs = init(key)
    mgr = checkpoint.manager(run_dir)

    metrics_path = run_dir / "metrics.jsonl"
    if resume_dir is not None and metrics_path.is_file():
        # Chunks after the checkpoint will run again: drop their old records.
        kept = [
            line
            for line in metrics_path.read_text().splitlines()
            if line.strip() and json.loads(line)["chunk"] <= done_chunks
        ]
        metrics_path.write_text("".join(line + "\n" for line in kept))
    metrics_file = metrics_path.open("a")
    writer = SummaryWriter(str(run_dir / "tb"))
    recent: deque = deque(maxlen=64)
    per_chunk = cfg.env.num_envs * cfg.train.iters_per_chunk
    bar = tqdm(
        total=trainer.num_chunks * per_chunk,
        initial=done_chunks * per_chunk,
        unit="step",
        unit_scale=True,
        disable=not progress,
        dynamic_ncols=True,
    )
    last = None
    compile_s = None
    saved_at = done_chunks

    def save(k):
        nonlocal saved_at
        if k != saved_at:
            checkpoint.save(mgr, k, rs)
            saved_at = k

    try:
        k = done_chunks
        while k < trainer.num_chunks:
            t0 = time.perf_counter()
            rs, raw = chunk(rs)
            k += 1  # rs is chunk k's result from here on, even if interrupted below
            raw = jax.device_get(raw)
            dt = time.perf_counter() - t0
            if compile_s is None:
                compile_s = dt
            m = summarise_chunk(raw, k, time.perf_counter() - t_start, recent)
            m["env_steps_per_s"] = per_chunk / dt
            m["updates_per_s"] = m["updates"] / dt
            metrics_file.write(json.dumps(m) + "\n")
            metrics_file.flush()
            for name, value in m.items():
                if isinstance(value, (int, float)) and name != "chunk":
                    writer.add_scalar(name, value, m["env_steps"])
            bar.update(per_chunk)
            rate = m["recent_success_rate"]
            bar.set_postfix(
                episodes=m["episodes"],
                success=f"{100 * rate:.0f}%" if rate is not None else "-",
                ret=f"{m['episode_return']:.0f}" if m["episode_return"] is not None else "-",
                sps=f"{m['env_steps_per_s']:.0f}",
            )
            last = m
            if cfg.train.checkpoint_every and k % cfg.train.checkpoint_every == 0:
                save(k)
            if cfg.train.max_episodes and m["episodes"] >= cfg.train.max_episodes:
                break
        save(k)
    except KeyboardInterrupt:
        bar.close()
        try:
            save(k)
        except RuntimeError:  # interrupted inside a dispatch: its donated input is gone
            k = saved_at
        print(
            f"\ninterrupted; checkpoint at chunk {k}; continue with: python -m navjax.train "
            f"--resume {run_dir}",
            file=sys.stderr,
        )
        return 130
    finally:
        bar.close()
        metrics_file.close()
        writer.close()

    train_s = time.perf_counter() - t_start
    export_policy(run_dir, trainer, rs)
    summary = {
        "train_seconds": train_s,
        "chunks": k,
        "first_chunk_seconds": compile_s,
        "env_steps": last["env_steps"] if last else 0,
        "episodes": last["episodes"] if last else 0,
    }
    if cfg.train.eval_episodes:
        actor = trainer.agent.actor_params(rs.agent)
        policy = jax.tree_util.Partial(trainer.agent.policy, actor)
        t0 = time.perf_counter()
        result = evaluate(
            policy,
            cfg.train.eval_scenario,
            jax.random.key(cfg.train.eval_seed),
            cfg.train.eval_episodes,
            **config_lib.env_overrides(cfg),
        )
        summary["eval_seconds"] = time.perf_counter() - t0
        summary["eval"] = result
        print(
            f"evaluation on {cfg.train.eval_scenario}, {result['episodes']} episodes: "
            + "  ".join(
                f"{n} {result[n]['value']:.1f}% [{result[n]['ci95'][0]:.1f}, "
                f"{result[n]['ci95'][1]:.1f}]"
                for n in ("Rs", "Rc", "Rl")
            )
        )
    summary["total_seconds"] = time.perf_counter() - t_start
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"done in {summary['total_seconds']:.0f} s; wrote {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
