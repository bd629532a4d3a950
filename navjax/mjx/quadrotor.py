"""A rigid-body quadrotor in MuJoCo MJX, flown by (v, yaw rate) commands.

`quadrotor.xml` is a 1 kg X-configuration quadrotor on a free joint with four thrust
actuators (and their reaction torques). `controller` turns a command (forward speed
along the heading, yaw rate) into rotor thrusts: altitude hold, horizontal velocity
tracking through the attitude (the thrust vector tilts towards the acceleration
wanted), yaw-rate tracking, and a mixer from (thrust, torques) to the four rotors.
`fly` steps MJX at the model's fine timestep, ``substeps`` of them per control
period, the controller running at every substep. All of it is pure JAX: jittable and
vmappable over many quadrotors.

    model = load_model()
    data = hover_data(model, z=1.0)
    data = fly(model, data, v=0.3, yaw_rate=0.5, substeps=20)   # one 0.1 s period
    x, y, yaw, v, w = planar(data)
"""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

MODEL_PATH = Path(__file__).with_name("quadrotor.xml")
GRAVITY = 9.81
ALTITUDE = 1.0  # m: the altitude the controller holds in navjax's environment (ours)


@struct.dataclass
class Gains:
    """Controller gains (ours). Velocity loop in 1/s, attitude in N m per rad and per
    rad/s, yaw rate in N m per rad/s, altitude in 1/s^2 and 1/s."""

    velocity: float = 2.5
    max_tilt_accel: float = 5.0  # m/s^2 of horizontal acceleration asked at most
    altitude: float = 8.0
    climb_damping: float = 5.0
    attitude: float = 5.0
    attitude_damping: float = 0.35
    yaw_rate: float = 0.15


def _mjx():
    # MJX looks for its optional Warp (GPU) backend at import and prints its absence.
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        import mujoco
        from mujoco import mjx
    return mujoco, mjx


@functools.lru_cache(maxsize=4)
def load_model(path: str | None = None):
    """The MJX model of the quadrotor (a ``mujoco.mjx.Model``)."""
    mujoco, mjx = _mjx()
    # Concrete arrays even when first asked for inside a trace: the model is cached.
    with jax.ensure_compile_time_eval():
        return mjx.put_model(mujoco.MjModel.from_xml_path(str(path or MODEL_PATH)))


@functools.lru_cache(maxsize=4)
def _host_model(path: str | None = None):
    mujoco, _ = _mjx()
    return mujoco.MjModel.from_xml_path(str(path or MODEL_PATH))


def airframe(path: str | None = None) -> dict:
    """Mass (kg), rotor limits (N) and the mixer: thrust and torques = A @ rotor thrusts."""
    m = _host_model(path)
    sites = np.asarray(m.site_pos)[np.asarray(m.actuator_trnid)[:, 0]]
    gear = np.asarray(m.actuator_gear)
    a = np.stack([np.ones(4), sites[:, 1], -sites[:, 0], gear[:, 5]])
    return {
        "mass": float(np.sum(m.body_mass)),
        "thrust_max": np.asarray(m.actuator_ctrlrange)[:, 1].astype(np.float32),
        "mix_inv": np.linalg.inv(a).astype(np.float32),
    }


def hover_data(model, z: float = 1.0, x: float = 0.0, y: float = 0.0, yaw: float = 0.0):
    """MJX data of the quadrotor at rest at (x, y, z) with heading ``yaw``."""
    _, mjx = _mjx()
    body = body_at(jnp.array([x, y]), yaw, z)
    return mjx.make_data(model).replace(qpos=body[:7], qvel=body[7:])


def rotation(quat):
    """The rotation matrix of a MuJoCo quaternion (w, x, y, z): body to world."""
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def yaw_of(quat):
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def controller(qpos, qvel, v, yaw_rate, z_ref, frame: dict, gains: Gains | None = None):
    """Rotor thrusts (4,) N for the command: forward speed ``v`` (m/s) along the
    heading, ``yaw_rate`` (rad/s), altitude ``z_ref`` (m)."""
    gains = gains or Gains()
    pos, quat = qpos[:3], qpos[3:7]
    vel, omega = qvel[:3], qvel[3:6]  # world-frame velocity, body-frame rates
    r = rotation(quat)
    yaw = yaw_of(quat)
    want = v * jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    a_xy = gains.velocity * (want - vel[:2])
    norm = jnp.linalg.norm(a_xy)
    a_xy = a_xy * jnp.minimum(1.0, gains.max_tilt_accel / jnp.maximum(norm, 1e-9))
    a_z = gains.altitude * (z_ref - pos[2]) - gains.climb_damping * vel[2]
    force = frame["mass"] * jnp.concatenate([a_xy, jnp.array([GRAVITY]) + a_z])
    z_body = r[:, 2]
    thrust = jnp.dot(force, z_body)
    z_want = force / jnp.linalg.norm(force)
    err = r.T @ jnp.cross(z_body, z_want)  # the tilt to correct, in the body frame
    torque_xy = gains.attitude * err[:2] - gains.attitude_damping * omega[:2]
    torque_z = gains.yaw_rate * (yaw_rate - omega[2])
    u = jnp.concatenate([thrust[None], torque_xy, torque_z[None]])
    return jnp.clip(frame["mix_inv"] @ u, 0.0, frame["thrust_max"])


def fly(
    model, data, v, yaw_rate, substeps: int, z_ref: float = ALTITUDE, gains: Gains | None = None
):
    """One control period: ``substeps`` MJX steps under the controller."""
    _, mjx = _mjx()
    frame = {k: jnp.asarray(x) for k, x in airframe().items()}

    def sub(d, _):
        ctrl = controller(d.qpos, d.qvel, v, yaw_rate, z_ref, frame, gains)
        return mjx.step(model, d.replace(ctrl=ctrl)), None

    data, _ = jax.lax.scan(sub, data, None, substeps)
    return data


# The environment's rigid body: MuJoCo's qpos (7,) and qvel (6,) in one (13,) array.


def body_at(pos, yaw, z: float = ALTITUDE):
    """The body (13,) at rest at planar ``pos`` (2,), heading ``yaw``, altitude ``z``."""
    yaw = jnp.asarray(yaw, jnp.float32)
    half = 0.5 * yaw
    zero = jnp.zeros((), jnp.float32)
    quat = jnp.stack([jnp.cos(half), zero, zero, jnp.sin(half)])
    xyz = jnp.concatenate([jnp.asarray(pos, jnp.float32), jnp.full((1,), z, jnp.float32)])
    return jnp.concatenate([xyz, quat, jnp.zeros(6, jnp.float32)])


def body_step(body, v, yaw_rate, dt, substeps: int, gains: Gains | None = None):
    """One control period ``dt`` (may be traced) of the command, as ``substeps`` MJX
    steps of dt / substeps each: the body (13,) after it."""
    _, mjx = _mjx()
    model = load_model()
    model = model.replace(opt=model.opt.replace(timestep=jnp.asarray(dt) / substeps))
    data = mjx.make_data(model).replace(qpos=body[:7], qvel=body[7:])
    data = fly(model, data, v, yaw_rate, substeps, gains=gains)
    return jnp.concatenate([data.qpos, data.qvel])


def body_pose(body):
    """The body's planar position (2,) and heading () in (-pi, pi]."""
    return body[:2], yaw_of(body[3:7])


def planar(data):
    """(x, y, yaw, forward speed, yaw rate) of the quadrotor's flight in the plane."""
    quat = data.qpos[3:7]
    yaw = yaw_of(quat)
    heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
    return data.qpos[0], data.qpos[1], yaw, jnp.dot(data.qvel[:2], heading), data.qvel[5]


@functools.lru_cache(maxsize=8)
def _flight(periods: int, substeps: int):
    """A compiled flight of ``periods`` control periods at a constant command, (data,
    v, yaw rate) -> (the last data, every period's (qpos, qvel)): one program for
    every command and start."""
    model = load_model()

    @jax.jit
    def run(data, v, yaw_rate):
        def period(d, _):
            d = fly(model, d, v, yaw_rate, substeps)
            return d, (d.qpos, d.qvel)

        return jax.lax.scan(period, data, None, periods)

    return run


def _planar_np(qpos, qvel):
    """`planar`'s forward speed and yaw rate of recorded (qpos, qvel), (n,) each."""
    q = np.asarray(qpos, np.float64)
    w, x, y, z = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    qvel = np.asarray(qvel, np.float64)
    speed = qvel[:, 0] * np.cos(yaw) + qvel[:, 1] * np.sin(yaw)
    return speed, qvel[:, 5]


def step_response(command: str, value: float, seconds: float = 2.0):
    """The response of forward speed (``command="v"``) or yaw rate (``"yaw_rate"``) to a
    step from hover to ``value``, sampled at every physics step: (times (n,) s,
    samples (n,), 10-90% rise time in s, overshoot as a fraction of the step)."""
    model = load_model()
    v, w = (value, 0.0) if command == "v" else (0.0, value)
    n = int(round(seconds / float(model.opt.timestep)))
    _, (qpos, qvel) = _flight(n, 1)(hover_data(model), v, w)
    y = _planar_np(qpos, qvel)[0 if command == "v" else 1]
    t = float(model.opt.timestep) * np.arange(1, n + 1)
    rise = _crossing(t, y, 0.9 * value) - _crossing(t, y, 0.1 * value)
    return t, y, rise, max(0.0, float(y.max() / value - 1.0))


def _crossing(t, y, level) -> float:
    """The first time ``y`` reaches ``level``, interpolated between samples."""
    i = int(np.argmax(y >= level))
    if y[i] < level:
        return float("nan")
    if i == 0:
        return float(t[0])
    return float(np.interp(level, [y[i - 1], y[i]], [t[i - 1], t[i]]))


def straight_flight(v: float = 0.5, seconds: float = 10.0, substeps: int = 20):
    """The end point (x, y, z) after flying ``v`` straight along +x from hover for
    ``seconds``, and the kinematic model's end point (the command executed exactly)."""
    model = load_model()
    periods = int(round(seconds / (substeps * float(model.opt.timestep))))
    end, _ = _flight(periods, substeps)(hover_data(model), v, 0.0)
    flown = v * periods * substeps * float(model.opt.timestep)
    return np.asarray(end.qpos[:3]), np.array([flown, 0.0])


def hover_from_upset(seconds: float = 10.0, substeps: int = 20):
    """Altitude (m) at each 0.1 s period of a hover at 1 m commanded from 0.9 m with 5
    degrees of roll."""
    model = load_model()
    roll = np.radians(5.0)
    data = hover_data(model, z=0.9)
    data = data.replace(
        qpos=data.qpos.at[3:7].set(jnp.array([np.cos(roll / 2), np.sin(roll / 2), 0, 0]))
    )
    periods = int(round(seconds / (substeps * float(model.opt.timestep))))
    _, (qpos, _) = _flight(periods, substeps)(data, 0.0, 0.0)
    return np.asarray(qpos[:, 2])


def main() -> int:
    """Print the quadrotor's hover, step responses and straight flight."""
    z = hover_from_upset()
    print(
        "hover at 1 m from 0.9 m and 5 deg of roll: altitude within "
        f"{np.abs(z[20:] - 1.0).max() * 1000:.2f} mm of 1 m from 2 s to 10 s"
    )
    for command, value, unit in (("v", 0.5, "m/s"), ("yaw_rate", 1.0, "rad/s")):
        _, y, rise, over = step_response(command, value)
        print(
            f"step of {command} to {value} {unit}: 10-90% rise {rise:.2f} s, "
            f"overshoot {over:.1%}, {y[-1]:.3f} after 2 s"
        )
    end, kin = straight_flight()
    print(
        f"10 s at 0.5 m/s from hover: ends at x={end[0]:.3f} m, y={end[1]:.4f} m, "
        f"z={end[2]:.3f} m; the kinematic model at x={kin[0]:.1f} m, {kin[0] - end[0]:.3f} m ahead"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
