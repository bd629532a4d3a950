"""The two state spaces of the paper (SPEC 4), raw and normalised.

``baseline`` (31): d_1..d_25, v_lin, v_yaw, a_lin, a_yaw, d_goal, beta.
``proposed`` (83): d_1, theta_1, ..., d_25, theta_25, alpha | Dd_1..Dd_25, Dalpha |
v_lin, v_yaw, a_lin, a_yaw, d_goal, beta.
``memory`` (155, ours): the proposed 83, then the map-like memory's 72 entries
(`navjax.env.memory`), already in [0, 1] (scale 1).
``plan`` (100, ours): the proposed 83, then the planned way's 17 entries
(`navjax.env.plan`), already in [0, 1] (scale 1).
``carrot`` (83, ours): the proposed 83, d_goal and beta read to a point down the
planned way (`navjax.env.plan.carrot`) instead of the goal.

Normalisation divides each entry by its scale: distances and their changes by
range_max, angles by pi, velocities by their limits, accelerations by the largest
possible value (max_speed / dt and 2 max_yaw_rate / dt), d_goal by the field diagonal.
"""

from __future__ import annotations

import jax.numpy as jnp

from navjax.env import memory, plan
from navjax.env.dynamics import wrap_angle
from navjax.env.lidar import beam_angles
from navjax.env.params import EnvParams, observation_size
from navjax.env.state import EnvState


def goal_distance(state: EnvState) -> jnp.ndarray:
    """Distance from the UAV to the goal, m, ()."""
    return jnp.linalg.norm(state.goal - state.pos, axis=-1)


def goal_bearing(state: EnvState) -> jnp.ndarray:
    """beta: angle from the heading to the line UAV -> goal, in [-pi, pi), ()."""
    d = state.goal - state.pos
    return wrap_angle(jnp.arctan2(d[..., 1], d[..., 0]) - state.yaw)


def observation_scales(params: EnvParams) -> jnp.ndarray:
    """Per-entry scales: ``observe(s, p) * observation_scales(p) == observe(s, p, False)``."""
    nb = params.num_beams
    dist = jnp.full((nb,), params.range_max)
    tail = jnp.stack(
        [
            params.max_speed,
            params.max_yaw_rate,
            params.max_speed / params.dt,
            2 * params.max_yaw_rate / params.dt,
            4 * params.field_half_size / jnp.sqrt(2.0),  # the diagonal, 2 sqrt(2) half
            jnp.pi,
        ]
    )
    if params.state_space == "baseline":
        return jnp.concatenate([dist, tail])
    pairs = jnp.stack([dist, jnp.full((nb,), jnp.pi)], axis=-1).reshape(-1)
    proposed = [pairs, jnp.array([jnp.pi]), dist, jnp.array([jnp.pi]), tail]
    if params.state_space == "memory":
        proposed.append(jnp.ones(memory.MEMORY_SIZE))
    if params.state_space == "plan":
        proposed.append(jnp.ones(plan.PLAN_SIZE))
    return jnp.concatenate(proposed)


def observe(state: EnvState, params: EnvParams, normalize: bool = True) -> jnp.ndarray:
    """The observation vector, (31,), (83,) (proposed, carrot), (155,) or (100,); raw
    values when ``normalize`` is False."""
    aim = state
    if params.state_space == "carrot":
        aim = state.replace(goal=plan.carrot(state.memory, state.pos, state.goal, params))
    tail = jnp.stack(
        [state.v_lin, state.v_yaw, state.a_lin, state.a_yaw, goal_distance(aim), goal_bearing(aim)]
    )
    if params.state_space == "baseline":
        values = jnp.concatenate([state.beam_distances, tail])
    elif params.state_space in ("proposed", "memory", "plan", "carrot"):
        off = set(filter(None, params.ablate.split(",")))
        theta = beam_angles(params) * (0.0 if "beam_angles" in off else 1.0)
        yaw = state.yaw * (0.0 if "yaw" in off else 1.0)
        delta = 0.0 if "deltas" in off else 1.0
        pairs = jnp.stack([state.beam_distances, theta], axis=-1).reshape(-1)
        values = jnp.concatenate(
            [pairs, yaw[None], delta * state.beam_delta, delta * state.yaw_delta[None], tail]
        )
        if params.state_space == "memory":
            seen = memory.read(state.memory, state.pos, state.yaw, params)
            values = jnp.concatenate([values, seen])
        if params.state_space == "plan":
            way = plan.read(state.memory, state.pos, state.yaw, state.goal, params)
            values = jnp.concatenate([values, way])
    else:
        raise ValueError(f"unknown state_space {params.state_space!r}")
    assert values.shape == (observation_size(params.state_space, params.num_beams),)
    return values / observation_scales(params) if normalize else values


def observation_bounds(params: EnvParams) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Lower and upper bounds of the normalised observation, each of the observation's
    size.

    Every entry lies in [-1, 1] (distances in [range_min, range_max] / range_max,
    angles and velocities over their limits, the memory and the plan in [0, 1]), but
    d_goal, which is over the field's diagonal and may pass 1 slightly on a step that
    leaves the field: its bound is 1.1.
    """
    size = observation_size(params.state_space, params.num_beams)
    low = jnp.full((size,), -1.0)
    high = jnp.ones((size,)).at[goal_index(params.state_space, params.num_beams)].set(1.1)
    return low, high


def goal_index(state_space: str, num_beams: int) -> int:
    """The index of d_goal in the observation (beta follows it): the memory comes after
    the proposed state's tail."""
    own = "baseline" if state_space == "baseline" else "proposed"
    return observation_size(own, num_beams) - 2
