"""The 7-term reward and its coefficient schedules (SPEC 5).

R = r_dis + r_arr + r_cra + r_laser + r_step + r_lin + r_yaw. The coefficients
eps1 (distance), eps2 (collision) and eps3 (step) follow a schedule of the episode
counter E; every schedule is a pure function of a traced E, so one compiled step
serves a whole training run.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from navjax.env.params import REWARD_SCHEDULES, EnvParams


def schedule_progress(episode, episode_budget):
    """q = min(2 E / E_max, 1): 0 at the start, 1 from half the episode budget on."""
    return jnp.clip(2.0 * episode / episode_budget, 0.0, 1.0)


def reward_coefficients(episode, params: EnvParams):
    """(eps1, eps2, eps3) of ``params.reward_schedule`` at episode counter ``episode``.

    dynamic: eps1 = r1 + (r2 - r1) q, eps2 = 0.5 + 0.5 q, eps3 = 1 - 0.5 q; for the
             paper's r1 = 200, r2 = 300, E_max = 400 this is eps1 = r1 + E / 2,
             eps2 = 0.5 + E / E_max, eps3 = 1 - E / E_max until E = E_max / 2.
    model1:  (r1 + r2) / 2, 1, 0.5 (conservative).
    model2:  (r1 + r2) / 2, 0.5, 1 (radical).
    fixed:   as model1 (the DDPG/TD3/SAC baselines; ours).
    """
    schedule = params.reward_schedule
    episode = jnp.asarray(episode, jnp.float32)
    mid = 0.5 * (params.r1 + params.r2) + jnp.zeros_like(episode)
    one = jnp.ones_like(episode)
    if schedule == "dynamic":
        q = schedule_progress(episode, params.episode_budget)
        return params.r1 + (params.r2 - params.r1) * q, 0.5 + 0.5 * q, 1.0 - 0.5 * q
    if schedule in ("model1", "fixed"):
        return mid, one, 0.5 * one
    if schedule == "model2":
        return mid, 0.5 * one, one
    raise ValueError(f"reward_schedule={schedule!r} is not one of {REWARD_SCHEDULES}")


@struct.dataclass
class RewardTerms:
    """The seven reward terms of one step, each ()."""

    r_dis: jnp.ndarray
    r_arr: jnp.ndarray
    r_cra: jnp.ndarray
    r_laser: jnp.ndarray
    r_step: jnp.ndarray
    r_lin: jnp.ndarray
    r_yaw: jnp.ndarray

    def total(self) -> jnp.ndarray:
        return (
            self.r_dis
            + self.r_arr
            + self.r_cra
            + self.r_laser
            + self.r_step
            + self.r_lin
            + self.r_yaw
        )


def reward_terms(
    *,
    prev_goal_distance,
    goal_distance,
    success,
    collision,
    beam_distances,
    a_lin,
    a_yaw,
    params: EnvParams,
    mover_clearance=None,
) -> RewardTerms:
    """The reward terms of one step (SPEC 5).

    r_dis = eps1 (d_goal,t-1 - d_goal,t); r_arr = arrival_reward on success;
    r_cra = -eps2 * (collision_penalty on a collision, else near_penalty if the nearest
    beam m < near_distance, else warn_penalty if m < warn_distance); a collision seen
    by no beam (from behind, or leaving the field) still pays the collision penalty;
    r_laser = -sum_i (1 - d_i / range_max)^4; r_step = -eps3;
    r_lin = -eps4 |a_lin|; r_yaw = -eps5 |a_yaw|.
    With ``params.mover_penalty`` > 0 (static; ours) the proximity penalty is at least
    mover_penalty times the one that ``mover_clearance`` (m, to the nearest moving
    obstacle's surface) earns against the same distances.
    """
    eps1, eps2, eps3 = reward_coefficients(params.episode, params)

    def penalty(m):
        return jnp.where(
            m < params.near_distance,
            params.near_penalty,
            jnp.where(m < params.warn_distance, params.warn_penalty, 0.0),
        )

    proximity = penalty(jnp.min(beam_distances))
    if params.mover_penalty > 0:
        proximity = jnp.maximum(proximity, params.mover_penalty * penalty(mover_clearance))
    crash = jnp.where(collision, params.collision_penalty, proximity)
    zero = jnp.zeros_like(goal_distance)
    return RewardTerms(
        r_dis=eps1 * (prev_goal_distance - goal_distance),
        r_arr=jnp.where(success, params.arrival_reward, zero),
        r_cra=-eps2 * crash,
        r_laser=-jnp.sum((1.0 - beam_distances / params.range_max) ** 4),
        r_step=-eps3 + zero,
        r_lin=-params.lin_accel_weight * jnp.abs(a_lin),
        r_yaw=-params.yaw_accel_weight * jnp.abs(a_yaw),
    )
