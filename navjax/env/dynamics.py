"""UAV motion at fixed altitude (SPEC 2).

The one place where a policy output becomes a velocity command is
`action_to_velocity`; learners and evaluation never scale actions themselves. `move`
executes the command with the params' dynamics: ``"kinematic"`` (the unicycle of SPEC 2,
`integrate`) or ``"mjx"`` (a rigid-body quadrotor, `navjax.mjx.quadrotor`).
"""

from __future__ import annotations

import jax.numpy as jnp

from navjax.env.params import EnvParams


def wrap_angle(angle):
    """Wrap an angle to [-pi, pi)."""
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


def sanitize_action(action: jnp.ndarray) -> jnp.ndarray:
    """Clip an action to [-1, 1]^2; NaN becomes 0 (and +-inf the nearest limit), so a
    broken policy output never reaches the state."""
    action = jnp.nan_to_num(action, nan=0.0, posinf=1.0, neginf=-1.0)
    return jnp.clip(action, -1.0, 1.0)


def action_to_velocity(action: jnp.ndarray, params: EnvParams):
    """Map a policy output a in [-1, 1]^2 to (v_lin, v_yaw).

    v_lin = max_speed * (a_0 + 1) / 2 in [0, max_speed] m/s (0.25 (a_0 + 1) for the
    paper's 0.5 m/s), v_yaw = max_yaw_rate * a_1 in [-1, 1] rad/s. Out-of-range and NaN
    outputs are sanitised first.
    """
    a = sanitize_action(action)
    v_lin = 0.5 * params.max_speed * (a[..., 0] + 1.0)
    v_yaw = params.max_yaw_rate * a[..., 1]
    return v_lin, v_yaw


def integrate(pos, yaw, v_lin, v_yaw, dt):
    """One unicycle step with the new heading (semi-implicit Euler):
    yaw' = wrap(yaw + v_yaw dt), pos' = pos + v_lin dt (cos yaw', sin yaw')."""
    new_yaw = wrap_angle(yaw + v_yaw * dt)
    step = v_lin * dt
    new_pos = pos + jnp.stack([step * jnp.cos(new_yaw), step * jnp.sin(new_yaw)], axis=-1)
    return new_pos, new_yaw


def accelerations(v_lin, v_yaw, prev_v_lin, prev_v_yaw, first_step, dt):
    """a_lin, a_yaw = velocity change / dt, both 0 on an episode's first step."""
    a_lin = jnp.where(first_step, 0.0, (v_lin - prev_v_lin) / dt)
    a_yaw = jnp.where(first_step, 0.0, (v_yaw - prev_v_yaw) / dt)
    return a_lin, a_yaw


def initial_body(pos, yaw, params: EnvParams):
    """The rigid body at an episode's start (at rest, hovering at ``pos`` heading
    ``yaw``), or None for the kinematic model."""
    if params.dynamics == "kinematic":
        return None
    from navjax.mjx import quadrotor

    return quadrotor.body_at(pos, yaw)


def move(pos, yaw, body, v_lin, v_yaw, params: EnvParams):
    """One control period of the command (v_lin, v_yaw): the new (pos, yaw, body) and
    the distance flown."""
    if params.dynamics == "kinematic":
        new_pos, new_yaw = integrate(pos, yaw, v_lin, v_yaw, params.dt)
        return new_pos, new_yaw, body, v_lin * params.dt
    from navjax.mjx import quadrotor

    body = quadrotor.body_step(body, v_lin, v_yaw, params.dt, params.substeps)
    new_pos, new_yaw = quadrotor.body_pose(body)
    return new_pos, wrap_angle(new_yaw), body, jnp.linalg.norm(new_pos - pos)
