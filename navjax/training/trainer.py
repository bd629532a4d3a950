"""Training: one fused, jitted program of environments, replay buffer and updates.

``make_train(config)`` returns a `Trainer`, callable as a pure ``train(key)`` that
``jax.jit`` compiles whole and ``jax.vmap`` runs for several seeds at once. Inside, a
``lax.scan`` over iterations of

    act with the current policy in num_envs vmapped environments (auto-reset, the
    fresh episodes taken from the chunk's pool, `navjax.training.pool`)
    -> add the transitions to the replay buffer (flashbax, in device memory)
    -> updates_per_iter gradient updates on sampled batches,

with the episode counter E carried in the state and passed to the environment, whose
traced schedule functions turn it into the reward coefficients. The host sees the run
in chunks (``Trainer.chunk``: a scan of ``iters_per_chunk`` iterations per call) for
progress, logging and checkpoints; the runner draws each chunk's pool with a program of
its own (``Trainer.pool``) before it.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from navjax import config as config_lib
from navjax import xla
from navjax.agents import Transition, make_agent
from navjax.agents.recurrent import Step
from navjax.env import COLLISION, SUCCESS, TIMEOUT, VecEnv, VecEnvState
from navjax.env.reward import reward_coefficients
from navjax.spec import Spec, resolve
from navjax.training import curriculum, finite, guide, replay
from navjax.training import pool as pool_lib

DATA_AXIS = "data"


COUNTS = ("episodes", "successes", "collisions", "timeouts", "return_sum", "length_sum")


@struct.dataclass
class RunnerState:
    """Everything a training run carries from one iteration to the next."""

    agent: Any
    buffer: Any
    env_state: VecEnvState
    obs: jnp.ndarray  # (num_envs, obs_size)
    key: jnp.ndarray  # raw key data (uint32), so that checkpoints hold plain arrays
    episode: jnp.ndarray  # E: episodes ended so far, over all environments
    env_steps: jnp.ndarray
    iteration: jnp.ndarray
    ep_return: jnp.ndarray  # (num_envs,) return of the running episodes
    ep_length: jnp.ndarray  # (num_envs,)
    # With n-step returns, each environment's last n transitions (leading axis n, oldest
    # first); None (no arrays) for one-step returns.
    window: Any = None
    # A recurrent learner's hidden state of each environment and whether its
    # observation begins an episode ({"carry", "first"}); None for the others.
    memory: Any = None


class Trainer:
    """The compiled pieces of a training run for one `Config`."""

    def __init__(self, spec: Spec):
        """The program of a resolved config (`navjax.spec.resolve`; `make_train` takes a
        `Config`)."""
        self.spec = spec
        self.cfg = cfg = spec.cfg
        a, t = cfg.agent, cfg.train
        # Data parallel over `devices`: each holds num_envs / devices environments and
        # their share of the replay buffer, samples batch_size / devices transitions and
        # averages gradients with the others, so all hold the same learner.
        self.devices = spec.devices
        self.axis = DATA_AXIS if self.devices > 1 else None
        self.mesh = (
            jax.make_mesh((self.devices,), (DATA_AXIS,), devices=jax.devices()[: self.devices])
            if self.axis
            else None
        )
        self.local_envs = cfg.env.num_envs // self.devices
        self.env, self.params = spec.env, spec.params
        self.venv = VecEnv(self.env, self.local_envs)
        self.agent = make_agent(a, axis_name=self.axis)
        self.obs_size = self.params.observation_size
        # The learner imitates the guided flights (agent.imitation): the replay marks them.
        self.imitation = bool(a.imitation)
        self.recurrent = getattr(self.agent, "recurrent", False)
        self.buffer = replay.make_buffer(a, self.agent, self.local_envs, self.devices)
        # The fresh episodes of a chunk's resets, drawn before it (train.reset_pool): at
        # most one per environment and iteration, the most a chunk can end, and the
        # first episodes of the first chunk.
        self.pool_size = min(t.reset_pool, self.local_envs * (t.iters_per_chunk + 1))
        self.num_iters = math.ceil(t.total_env_steps / cfg.env.num_envs)
        self.num_chunks = math.ceil(self.num_iters / t.iters_per_chunk)

    # State ---------------------------------------------------------------------------
    def init(self, key: jax.Array) -> RunnerState:
        """The run's first state; data parallel, every leaf has a leading (devices,)
        axis: the same learner on each, their own environments, buffer and keys."""
        if self.axis is None:
            return self._init(key, None)
        return jax.vmap(lambda i: self._init(key, i))(jnp.arange(self.devices))

    def _init(self, key: jax.Array, device) -> RunnerState:
        k_agent, k_env, key = jax.random.split(key, 3)
        if device is not None:
            k_env, key = jax.random.fold_in(k_env, device), jax.random.fold_in(key, device)
        agent = self.agent.init(k_agent, self.obs_size, 2)
        if self.pool_size:
            # The environments start in the first chunk, from its pool (`start`): the
            # init holds no scene draw, which took half of its compilation.
            shapes = jax.eval_shape(self.venv.reset, k_env, self.params)
            obs, env_state = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
        else:
            obs, env_state = self.venv.reset(k_env, self.params)
        n = self.local_envs
        n_step = self.cfg.agent.n_step
        example = Transition(
            obs=jnp.zeros(self.obs_size),
            action=jnp.zeros(2),
            reward=jnp.zeros(()),
            next_obs=jnp.zeros(self.obs_size),
            terminal=jnp.zeros(()),
            discount=jnp.zeros(()) if n_step > 1 else None,
            demo=jnp.zeros(()) if self.imitation else None,
        )
        window = memory = None
        if self.recurrent:
            example = Step(
                obs=example.obs,
                action=example.action,
                reward=example.reward,
                next_obs=example.next_obs,
                terminal=example.terminal,
                done=jnp.zeros(()),
                first=jnp.zeros(()),
                carry=self.agent.initial_carry(1)[0],
            )
            memory = {"carry": self.agent.initial_carry(n), "first": jnp.ones(n)}
        elif n_step > 1:
            step = {**example._asdict(), "done": jnp.zeros(())}
            del step["discount"]
            window = jax.tree.map(lambda x: jnp.zeros((n_step, n, *x.shape), x.dtype), step)
        # No weakly typed leaves (flashbax's index is one): a checkpoint restores arrays
        # of plain dtypes, which must fit the compiled chunk as the initial state does.
        buffer = jax.tree.map(lambda x: jnp.asarray(x, x.dtype), self.buffer.init(example))
        return RunnerState(
            agent=agent,
            buffer=buffer,
            env_state=env_state,
            obs=obs,
            key=jax.random.key_data(key),
            episode=jnp.zeros((), jnp.float32),
            env_steps=jnp.zeros((), jnp.int32),
            iteration=jnp.zeros((), jnp.int32),
            ep_return=jnp.zeros(n),
            ep_length=jnp.zeros(n, jnp.int32),
            window=window,
            memory=memory,
        )

    # One iteration ------------------------------------------------------------------
    def _updates(self, agent, buffer, key):
        def one(agent, k):
            k_sample, k_update = jax.random.split(k)
            batch = self.buffer.sample(buffer, k_sample).experience
            return self.agent.update(agent, batch, k_update)

        keys = jax.random.split(key, self.cfg.train.updates_per_iter)
        agent, metrics = jax.lax.scan(one, agent, keys)
        metrics = self._mean(jax.tree.map(jnp.mean, metrics))
        self._shapes = jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype), metrics)
        return agent, metrics

    def _sum(self, x):
        """``x`` summed over the devices (itself on one)."""
        return x if self.axis is None else xla.psum(x, self.axis)

    def _mean(self, x):
        return x if self.axis is None else xla.pmean(x, self.axis)

    def _no_updates(self, agent, buffer, key):
        # `lax.cond` traces the updates first and they leave their metrics' shapes.
        shapes = getattr(self, "_shapes", 0) or jax.eval_shape(self._updates, agent, buffer, key)[1]
        return agent, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

    def _iteration(self, rs: RunnerState, pool=None):
        """One iteration; returns the state, the episode pool after it (None without
        one) and the iteration's statistics."""
        t = self.cfg.train
        key, k_act, k_random, k_step, k_update = jax.random.split(
            jax.random.wrap_key_data(rs.key), 5
        )
        explore, carry = self._act(rs, k_act)
        random = xla.uniform(k_random, explore.shape, minval=-1.0, maxval=1.0)
        action = jnp.where(rs.env_steps < t.learning_starts, random, explore)
        demo = None
        if t.guide > 0:
            action, demo = self._guided(rs, action)
            demo = demo.astype(jnp.float32) if self.imitation else None
        params = curriculum.penalties(t, self.params.replace(episode=rs.episode), rs.env_steps)
        if pool is None:
            obs, env_state, reward, done, info = self.venv.step(
                k_step, rs.env_state, action, params
            )
        else:
            step = self.venv.step_from(pool, k_step, rs.env_state, action, params)
            obs, env_state, reward, done, info, pool = step
        terminal = (done & ~info["truncated"]).astype(jnp.float32)
        transition = Transition(rs.obs, action, reward, info["next_obs"], terminal, demo=demo)
        buffer, window, memory = replay.store(self, rs, transition, done, carry)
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
        stats = self._sum(stats)  # over all environments of all devices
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
            episode=rs.episode + stats["episodes"],
            env_steps=env_steps,
            iteration=rs.iteration + 1,
            ep_return=jnp.where(done, 0.0, ep_return),
            ep_length=jnp.where(done, 0, ep_length),
            window=window,
            memory=memory,
        )
        return rs, pool, {**stats, **upd, "updated": ready}

    def _guided(self, rs: RunnerState, action):
        """``action`` with the plan follower's command in the guided environments, and
        which those are (`navjax.training.guide.guided`)."""
        return guide.guided(
            self.cfg.train, self.venv, self.params, rs.env_state, rs.env_steps, action
        )

    def _act(self, rs: RunnerState, key):
        """Exploration actions, and a recurrent learner's hidden states after them
        (None for the others)."""
        if not self.recurrent:
            return self.agent.act(rs.agent, rs.obs, key), None
        memory = rs.memory
        return self.agent.act(rs.agent, memory["carry"], rs.obs, memory["first"], key)

    # A chunk and the whole run -------------------------------------------------------
    def pool(self, key_data: jnp.ndarray):
        """The fresh episodes for the chunk that starts from a state with this key
        (`RunnerState.key`; with several devices, a leading (devices,) axis): an
        `navjax.env.EpisodePool` of ``pool_size`` (`navjax.training.pool`), or None."""
        if not self.pool_size:
            return None
        draw = functools.partial(pool_lib.draw, self.venv, self.params, self.pool_size)
        return draw(key_data) if self.axis is None else self._local(draw)(key_data)

    def pool_shapes(self, state):
        """`pool`'s output's shapes for a state of these shapes, without a trace."""
        return pool_lib.shapes(self.pool_size, state) if self.pool_size else None

    def start(self, rs: RunnerState, pool):
        """`navjax.training.pool.start`: a fresh run's environments on their episodes."""
        return pool_lib.start(self.venv, rs, pool)

    def first(self, key: jax.Array) -> RunnerState:
        """The state the first iteration sees (one device): the init's, its
        environments started from the first chunk's pool."""
        rs = self._init(key, None)
        return rs if not self.pool_size else self.start(rs, self.pool(rs.key))[0]

    def _local(self, fn):
        """``fn`` of one device's share, over the leading (devices,) axis of its
        arguments and outputs (`jax.shard_map`)."""

        def local(*args):
            out = fn(*jax.tree.map(lambda x: x[0], args))
            return jax.tree.map(lambda x: x[None], out)

        spec = jax.sharding.PartitionSpec(DATA_AXIS)
        return jax.shard_map(local, mesh=self.mesh, in_specs=spec, out_specs=spec)

    def chunk(self, rs: RunnerState, pool=None) -> tuple[RunnerState, dict]:
        """``iters_per_chunk`` iterations; returns the state and the chunk's summary.
        ``pool``: the fresh episodes of its resets, `pool` of the state's key (the
        runner draws it in a program of its own); None draws it here.

        The summary's ``first_nonfinite`` maps each update metric (losses, temperature,
        Q) and each part of the agent's state (actor, critics, optimiser states, ...)
        to the iteration of the chunk where it was first NaN or infinite, or -1: the
        metrics are checked at every iteration, the state at the end of the chunk.
        Data parallel, each device runs its share (`jax.shard_map` over the leading
        axis) and the summary, the same on all, is over all of them.
        """
        if pool is not None and not self.pool_size:
            raise ValueError("train.reset_pool=0 draws each reset in the chunk: pass no pool")
        if pool is None and self.pool_size:
            pool = self.pool(rs.key)  # drawn in this program, as the runner draws it apart
        if self.axis is None:
            return self._chunk(rs, pool)

        def local(rs, pool):
            one = jax.tree.map(lambda x: x[0], (rs, pool))
            rs, summary = self._chunk(*one)
            return jax.tree.map(lambda x: x[None], rs), summary

        spec = jax.sharding.PartitionSpec(DATA_AXIS)
        run = jax.shard_map(
            local,
            mesh=self.mesh,
            in_specs=spec,
            out_specs=(spec, jax.sharding.PartitionSpec()),
            check_vma=False,  # the summary is reduced over the devices: one value
        )
        return run(rs, pool)

    def sharding(self, batch_axes: int = 1):
        """Where a state of this trainer lives, with ``batch_axes`` leading axes before
        the device axis (the runner's seeds): one device, or split over the mesh."""
        if self.axis is None:
            return None
        spec = jax.sharding.PartitionSpec(*(None,) * batch_axes, DATA_AXIS)
        return jax.sharding.NamedSharding(self.mesh, spec)

    def replica(self, tree):
        """One device's copy of a state's learner (the same on every device)."""
        return tree if self.axis is None else jax.tree.map(lambda x: x[0], tree)

    def _chunk(self, rs: RunnerState, pool=None) -> tuple[RunnerState, dict]:
        iters = self.cfg.train.iters_per_chunk
        if pool is not None:
            rs, pool = self.start(rs, pool)

        # The loop carries the pool's index only; its episodes stay where they are.
        def body(carry, _):
            rs, taken = carry
            here = None if pool is None else pool.replace(next=taken)
            rs, here, stats = self._iteration(rs, here)
            return (rs, None if here is None else here.next), stats

        start = None if pool is None else pool.next
        (rs, _), per_iter = jax.lax.scan(body, (rs, start), None, iters)
        return rs, self._summary(rs, per_iter)

    def _summary(self, rs: RunnerState, per_iter: dict) -> dict:
        """A chunk's summary from its iterations' statistics (iters,) and its final state."""
        iters = self.cfg.train.iters_per_chunk
        updated = per_iter.pop("updated")
        n_upd = updated.sum()
        summary = {k: per_iter.pop(k).sum() for k in COUNTS}
        weight = updated / jnp.maximum(n_upd, 1)
        # A NaN times a zero weight is still NaN: leave iterations without updates out.
        summary.update({k: jnp.where(updated, v * weight, 0.0).sum() for k, v in per_iter.items()})
        summary["updates"] = n_upd * self.cfg.train.updates_per_iter
        eps = reward_coefficients(rs.episode, self.params)
        summary.update(eps1=eps[0], eps2=eps[1], eps3=eps[2])
        summary.update(env_steps=rs.env_steps, episode=rs.episode)
        summary["first_nonfinite"] = finite.first_nonfinite(per_iter, updated, rs.agent, iters)
        return summary

    def __call__(self, key: jax.Array) -> tuple[RunnerState, dict]:
        """The whole run as one pure function: the final state and per-chunk summaries
        stacked (num_chunks, ...). ``max_episodes`` is applied by the command only."""
        rs = self.init(key)
        return jax.lax.scan(lambda rs, _: self.chunk(rs), rs, None, self.num_chunks)


def make_train(cfg: config_lib.Config | Spec) -> Trainer:
    """``train = make_train(cfg)``; ``jax.jit(train)(key)`` runs the whole training.
    Raises ConfigError for a config that does not check (`navjax.spec.resolve`)."""
    return Trainer(resolve(cfg))
