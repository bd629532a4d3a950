"""The rigid-body quadrotor in MJX under its (v, yaw rate) controller: it holds its
altitude after an upset, tracks steps of speed and yaw rate with the rise times the
docs/mjx.md states, flies straight close to the kinematic model, and vmaps."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from navjax.mjx import quadrotor as Q


@pytest.fixture(scope="module")
def model():
    return Q.load_model()


def test_the_airframe_is_a_1kg_x_quadrotor(model):
    frame = Q.airframe()
    assert frame["mass"] == pytest.approx(1.0)
    # Equal thrusts of a quarter of the weight each hover without turning.
    u = np.linalg.inv(frame["mix_inv"]) @ np.full(4, Q.GRAVITY / 4)
    np.testing.assert_allclose(u, [Q.GRAVITY, 0, 0, 0], atol=1e-6)
    assert float(model.opt.timestep) == pytest.approx(0.005)


def test_hover_holds_its_altitude_after_an_upset():
    z = Q.hover_from_upset(seconds=10.0)
    assert z.shape == (100,) and z[0] < 0.97  # it starts 10 cm low
    assert np.abs(z[20:] - 1.0).max() < 0.03  # within 3 cm from 2 s to 10 s


@pytest.mark.parametrize(
    "command,value,rise",
    [("v", 0.5, (0.5, 0.9)), ("yaw_rate", 1.0, (0.1, 0.3))],
)
def test_steps_are_tracked_with_the_stated_rise_and_no_overshoot(command, value, rise):
    t, y, rise_s, overshoot = Q.step_response(command, value)
    assert rise[0] < rise_s < rise[1], rise_s
    assert overshoot < 0.05
    assert y[-1] == pytest.approx(value, rel=0.01)


def test_a_straight_flight_ends_near_the_kinematic_models_end():
    end, kinematic = Q.straight_flight(v=0.5, seconds=10.0)
    gap = kinematic[0] - end[0]
    assert 0.0 < gap < 0.3  # the quadrotor lags while it tilts to accelerate
    assert abs(end[1]) < 0.01 and abs(end[2] - 1.0) < 0.03


@pytest.mark.slow
def test_many_quadrotors_vmap(model):
    data = jax.vmap(lambda yaw: Q.hover_data(model, yaw=yaw))(jnp.linspace(-3, 3, 4))
    v = jnp.array([0.0, 0.2, 0.4, 0.5])
    w = jnp.array([0.5, 0.0, -0.5, 1.0])
    step = jax.jit(jax.vmap(lambda d, v, w: Q.fly(model, d, v, w, 20)))
    for _ in range(30):
        data = step(data, v, w)
    _, _, _, speed, rate = jax.vmap(Q.planar)(data)
    np.testing.assert_allclose(rate, w, atol=0.02)
    # Straight, the speed is the command's; in a turn the velocity loop trails the
    # turning heading, and the speed along the heading settles lower (0.44 m/s of 0.5
    # in a turn of 1 rad/s), which the kinematic model does not know.
    assert speed[1] == pytest.approx(0.2, abs=0.02)
    assert 0.3 < speed[2] < 0.4 and 0.4 < speed[3] < 0.5
