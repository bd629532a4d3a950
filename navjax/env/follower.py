"""The plan follower's control law (ours): fly the way planned on the seen map
(`navjax.env.plan`). `navjax.classical.PlanFollower` flies it as a classical
reference; with ``residual`` > 0 the environment adds the policy's correction to it.
"""

from __future__ import annotations

import jax.numpy as jnp

from navjax.env.dynamics import wrap_angle
from navjax.env.plan import PLAN_DIRECTIONS


def steer(angles, beams, target, turn_gain, slow_turn, slow_ahead, slow=1.0):
    """The action in [-1, 1]^2 that turns by ``target`` (rad, from the heading) and
    flies as fast as the way ahead allows, times ``slow``: the command of the classical
    references (`navjax.classical`) and of `follow`. ``angles`` (B,) the beams'
    bearings, ``beams`` (..., B) their distances."""
    ahead = jnp.min(jnp.where(jnp.abs(angles) <= 0.35, beams, 1e3), axis=-1)
    yaw = jnp.clip(turn_gain * target, -1.0, 1.0)
    aligned = jnp.clip(1.0 - jnp.abs(target) / slow_turn, 0.0, 1.0)
    room = jnp.clip((ahead - 0.3) / slow_ahead, 0.0, 1.0)
    speed = aligned * room * slow
    return jnp.stack([2.0 * speed - 1.0, yaw], axis=-1)


# The plan follower's numbers (`navjax.classical.PlanFollower`), set on `dead-end`.
FOLLOWER_NUMBERS = {"keep": 0.6, "push": 1.2, "turn_gain": 2.0, "slow_turn": 2.0, "slow_ahead": 0.5}


def follow(angles, beams, rise, keep, push, turn_gain, slow_turn, slow_ahead):
    """The plan follower's action (..., 2): turn along the way's steepest descent (the
    least ``rise`` (..., PLAN_DIRECTIONS), refined by a parabola through it and its
    neighbours), turned off by up to ``push`` rad and slowed by a surface in front
    nearer than ``keep`` m."""
    k = jnp.argmin(rise, axis=-1)

    def at(j):
        return jnp.take_along_axis(rise, (j % PLAN_DIRECTIONS)[..., None], -1)[..., 0]

    lo, mid, hi = at(k - 1), at(k), at(k + 1)
    curve = lo - 2 * mid + hi
    shift = jnp.where(curve > 1e-6, jnp.clip(0.5 * (lo - hi) / curve, -0.5, 0.5), 0.0)
    target = wrap_angle((k + shift) * (2 * jnp.pi / PLAN_DIRECTIONS))
    front = jnp.abs(angles) < jnp.pi / 2
    masked = jnp.where(front, beams, 1e3)
    i = jnp.argmin(masked, axis=-1)
    nearest = jnp.minimum(jnp.take_along_axis(masked, i[..., None], -1)[..., 0], 1e3)
    close = jnp.clip((keep - nearest) / (keep - 0.25), 0.0, 1.0)
    target = wrap_angle(target - jnp.sign(angles[i]) * close * push)
    return steer(angles, beams, target, turn_gain, slow_turn, slow_ahead, 1.0 - 0.7 * close)
