"""Reward terms and the coefficient schedules, traced inside a compiled function."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax.env.reward import reward_coefficients, reward_terms

E_MAX = 400.0
POINTS = jnp.array([0.0, E_MAX / 4, E_MAX / 2, E_MAX])
EXPECTED = {
    # (eps1, eps2, eps3) at E = 0, E_max/4, E_max/2, E_max (SPEC 5).
    "dynamic": [(200, 0.5, 1.0), (250, 0.75, 0.75), (300, 1.0, 0.5), (300, 1.0, 0.5)],
    "model1": [(250, 1.0, 0.5)] * 4,
    "model2": [(250, 0.5, 1.0)] * 4,
    "fixed": [(250, 1.0, 0.5)] * 4,
}


@pytest.mark.parametrize("schedule", sorted(EXPECTED))
def test_schedule_traced(schedule):
    params = navjax.make_env("train", reward_schedule=schedule)[1]
    # One compiled function for every E: the counter is traced, never Python.
    f = jax.jit(jax.vmap(lambda e, p: jnp.stack(reward_coefficients(e, p)), in_axes=(0, None)))
    got = np.asarray(f(POINTS, params))
    np.testing.assert_allclose(got, np.array(EXPECTED[schedule], float), rtol=1e-6)


def test_dynamic_schedule_is_the_papers_linear_form():
    params = navjax.make_env("train")[1]
    e = jnp.linspace(0, E_MAX / 2, 9)
    eps1, eps2, eps3 = reward_coefficients(e, params)
    np.testing.assert_allclose(eps1, 200 + e / 2, rtol=1e-6)
    np.testing.assert_allclose(eps2, 0.5 + e / E_MAX, rtol=1e-6)
    np.testing.assert_allclose(eps3, 1 - e / E_MAX, rtol=1e-6)


def terms(**kw):
    params = navjax.make_env("train", reward_schedule="model1")[1]
    base = dict(
        prev_goal_distance=5.0,
        goal_distance=4.9,
        success=False,
        collision=False,
        beam_distances=jnp.full(25, 3.5),
        a_lin=0.0,
        a_yaw=0.0,
        params=params,
    )
    base.update(kw)
    return reward_terms(**base)


def test_distance_step_and_laser_terms():
    t = terms()
    assert float(t.r_dis) == pytest.approx(250 * 0.1, rel=1e-5)
    assert float(t.r_step) == pytest.approx(-0.5)
    assert float(t.r_laser) == pytest.approx(0.0)
    assert float(t.r_arr) == 0.0 and float(t.r_cra) == 0.0
    beams = jnp.full(25, 3.5).at[3].set(1.75)
    assert float(terms(beam_distances=beams).r_laser) == pytest.approx(-(0.5**4))


def test_collision_tiers():
    def crash(m, collision=False):
        return float(
            terms(beam_distances=jnp.full(25, 3.5).at[0].set(m), collision=collision).r_cra
        )

    assert crash(0.8) == 0.0
    assert crash(0.6) == pytest.approx(-10.0)
    assert crash(0.3) == pytest.approx(-25.0)
    assert crash(0.2, collision=True) == pytest.approx(-100.0)
    # A collision no beam saw (from behind, or leaving the field) still pays in full.
    assert crash(3.5, collision=True) == pytest.approx(-100.0)


def test_mover_penalty_raises_the_proximity_penalty_near_movers_only():
    """With mover_penalty the proximity penalty near a moving obstacle is that many
    times the one near a standing one; the nearest moving surface is the exact
    clearance to the moving obstacles alone."""
    from navjax.env.geometry import Obstacles
    from navjax.env.nav_env import _mover_clearance

    params = navjax.make_env(
        "train", reward_schedule="model1", near_penalty=2.5, warn_penalty=1.0, mover_penalty=10.0
    )[1]

    def crash(wall, mover):
        beams = jnp.full(25, 3.5).at[0].set(min(wall, mover))
        return float(terms(params=params, beam_distances=beams, mover_clearance=mover).r_cra)

    assert crash(3.5, 3.5) == 0.0
    assert crash(0.3, 3.5) == pytest.approx(-2.5) and crash(0.6, 3.5) == pytest.approx(-1.0)
    assert crash(3.5, 0.3) == pytest.approx(-25.0) and crash(3.5, 0.6) == pytest.approx(-10.0)
    assert crash(0.3, 0.6) == pytest.approx(-10.0)  # the larger of the two
    # A standing cylinder 0.5 m away (its surface 0.3 m) and a moving one 2 m away.
    o = Obstacles.create(
        jnp.array([[0.5, 0.0], [0.0, 2.0]]), 2, jnp.full(2, 0.2), jnp.zeros(2),
        velocity=jnp.array([[0.0, 0.0], [0.1, 0.0]]),
    )  # fmt: skip
    got = jax.jit(_mover_clearance)(jnp.zeros(2), o, params)
    assert float(got) == pytest.approx(1.8, abs=1e-5)
    assert _mover_clearance(jnp.zeros(2), o, navjax.make_env("train")[1]) is None


def test_arrival_and_accelerations():
    assert float(terms(success=True).r_arr) == 100.0
    t = terms(a_lin=-5.0, a_yaw=20.0)
    assert float(t.r_lin) == pytest.approx(-0.1)
    assert float(t.r_yaw) == pytest.approx(-0.2)
    assert float(t.total()) == pytest.approx(
        sum(float(getattr(t, n)) for n in t.__dataclass_fields__)
    )
