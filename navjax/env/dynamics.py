"""UAV kinematics at fixed altitude (SPEC 2).

The one place where a policy output becomes a velocity command is
`action_to_velocity`; learners and evaluation never scale actions themselves.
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
