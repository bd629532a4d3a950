"""The replay of a training run: its flashbax buffer, and an iteration's transitions
added to it (through the n-step window, or as a recurrent learner's sequences)."""

from __future__ import annotations

import math

import flashbax as fbx
import jax
import jax.numpy as jnp

from navjax.agents import Transition
from navjax.agents.recurrent import Step
from navjax.training import n_step


def make_buffer(agent_cfg, agent, local_envs: int, devices: int):
    """One device's buffer: sequences of each environment's steps in order for a
    recurrent learner, single transitions for the others."""
    a = agent_cfg
    if getattr(agent, "recurrent", False):
        length = agent.sequence_length
        return fbx.make_trajectory_buffer(
            add_batch_size=local_envs,
            sample_batch_size=a.batch_size // a.seq_len,
            sample_sequence_length=length,
            period=1,
            min_length_time_axis=length,
            max_length_time_axis=a.buffer_size // local_envs,
        )
    return fbx.make_item_buffer(
        max_length=math.ceil(a.buffer_size / devices),
        min_length=a.batch_size // devices,
        sample_batch_size=a.batch_size // devices,
        add_batches=True,
    )


def store(trainer, rs, transition: Transition, done, carry):
    """This iteration's transitions added to the replay of state ``rs``: the buffer, the
    n-step window and the recurrent memory after them."""
    window, memory, buffer = rs.window, rs.memory, trainer.buffer
    a = trainer.cfg.agent
    if trainer.recurrent:
        step = Step(
            *transition[:5],
            done=done.astype(jnp.float32),
            first=memory["first"],
            carry=memory["carry"],
        )
        added = buffer.add(rs.buffer, jax.tree.map(lambda x: x[:, None], step))
        return added, window, {"carry": carry, "first": done.astype(jnp.float32)}
    if a.n_step > 1:
        window, transition = n_step.push(window, transition, done, a.n_step, a.gamma)
        # The window is full from the n-th iteration on. Before, the write does not
        # count: the buffer's index stays, and the next write overwrites it (a
        # lax.cond around the add would copy the whole buffer every iteration).
        full = rs.iteration >= a.n_step - 1
        added = buffer.add(rs.buffer, transition)
        added = added.replace(
            current_index=jnp.where(full, added.current_index, rs.buffer.current_index),
            is_full=jnp.where(full, added.is_full, rs.buffer.is_full),
        )
        return added, window, memory
    return buffer.add(rs.buffer, transition), window, memory
