"""Action mapping, kinematics and accelerations."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax.env import dynamics

P = navjax.make_env("train")[1]


def test_action_to_velocity():
    v, w = dynamics.action_to_velocity(jnp.array([[-1.0, -1.0], [0.0, 0.5], [1.0, 1.0]]), P)
    np.testing.assert_allclose(v, [0.0, 0.25, 0.5])
    np.testing.assert_allclose(w, [-1.0, 0.5, 1.0])


def test_out_of_range_and_nan_actions_are_sanitised():
    a = jnp.array([[5.0, -7.0], [jnp.nan, jnp.nan], [jnp.inf, -jnp.inf]])
    v, w = dynamics.action_to_velocity(a, P)
    np.testing.assert_allclose(v, [0.5, 0.25, 0.5])
    np.testing.assert_allclose(w, [-1.0, 0.0, -1.0])


def test_integrate_uses_the_new_heading():
    pos, yaw = dynamics.integrate(jnp.zeros(2), jnp.float32(0.0), 0.5, 1.0, 0.1)
    assert float(yaw) == pytest.approx(0.1)
    np.testing.assert_allclose(pos, [0.05 * math.cos(0.1), 0.05 * math.sin(0.1)], rtol=1e-6)


def test_heading_wraps():
    _, yaw = dynamics.integrate(jnp.zeros(2), jnp.float32(math.pi - 0.05), 0.0, 1.0, 0.1)
    assert float(yaw) == pytest.approx(-math.pi + 0.05, abs=1e-6)
    assert float(dynamics.wrap_angle(jnp.float32(math.pi))) == pytest.approx(-math.pi)


def test_accelerations():
    a_lin, a_yaw = dynamics.accelerations(0.5, -1.0, 0.2, 1.0, False, 0.1)
    assert float(a_lin) == pytest.approx(3.0)
    assert float(a_yaw) == pytest.approx(-20.0)
    assert dynamics.accelerations(0.5, -1.0, 0.2, 1.0, True, 0.1) == (0.0, 0.0)
