"""LiDAR: analytic cases, batching, and a cross-check against MuJoCo's ray casting."""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import navjax
from navjax.env.geometry import Obstacles, clearance
from navjax.env.lidar import beam_angles, lidar, sense

P = navjax.make_env("train", num_cylinders=1, num_boxes=1)[1]
BEAMS = np.asarray(beam_angles(P))


def scene(cylinders=(), boxes=()):
    """One cylinder slot and one box slot (as P lays them out), unused slots inactive.

    cylinders: [(x, y, r)], boxes: [(x, y, half, angle)], at most one of each.
    """
    center = np.zeros((2, 2))
    size = np.array([0.15, 0.1])
    angle = np.zeros(2)
    active = np.zeros(2, bool)
    for x, y, r in cylinders:
        center[0], size[0], active[0] = (x, y), r, True
    for x, y, h, a in boxes:
        center[1], size[1], angle[1], active[1] = (x, y), h, a, True
    return Obstacles.create(
        jnp.asarray(center, jnp.float32), [0, 1], size, angle, active=jnp.asarray(active)
    )


scan = jax.jit(lambda pos, yaw, o: sense(pos, yaw, o, P))
JIT_LIDAR = jax.jit(lidar)


def beams(pos, yaw, o):
    return np.asarray(scan(jnp.asarray(pos, jnp.float32), jnp.float32(yaw), o)[0])


def test_beam_layout():
    assert BEAMS.shape == (25,)
    np.testing.assert_allclose(np.degrees(BEAMS), np.arange(-120, 121, 10), atol=1e-4)


def test_beam_straight_at_circle():
    d = beams([0, 0], 0.0, scene(cylinders=[(2.0, 0.0, 0.15)]))
    assert d[12] == pytest.approx(1.85, abs=1e-6)  # the beam along the heading
    assert np.all(np.delete(d, 12) == pytest.approx(3.5))  # 10 degrees off misses


def test_beam_at_an_angle_and_heading():
    # A circle at bearing +30 deg, seen with the heading at 90 deg: beam -60 deg.
    yaw = math.pi / 2
    c = 2.5 * np.array([math.cos(yaw - math.radians(60)), math.sin(yaw - math.radians(60))])
    d = beams([0, 0], yaw, scene(cylinders=[(c[0], c[1], 0.15)]))
    assert d[6] == pytest.approx(2.35, abs=1e-5)


def test_grazing_circle():
    # Beam along +x; the circle's edge lies a hair inside it, or just off it.
    touch = beams([0, 0], 0.0, scene(cylinders=[(2.0, 0.14999, 0.15)]))[12]
    assert touch == pytest.approx(2.0 - math.sqrt(0.15**2 - 0.14999**2), abs=1e-4)
    miss = beams([0, 0], 0.0, scene(cylinders=[(2.0, 0.1501, 0.15)]))[12]
    assert miss == pytest.approx(3.5)
    hit = beams([0, 0], 0.0, scene(cylinders=[(2.0, 0.149, 0.15)]))[12]
    assert hit == pytest.approx(2.0 - math.sqrt(0.15**2 - 0.149**2), abs=1e-4)


def test_range_limits():
    near = beams([0, 0], 0.0, scene(cylinders=[(0.2, 0.0, 0.15)]))[12]
    assert near == pytest.approx(0.14)  # true distance 0.05 reads range_min
    far = beams([0, 0], 0.0, scene(cylinders=[(3.7, 0.0, 0.15)]))[12]
    assert far == pytest.approx(3.5)  # true distance 3.55 reads range_max
    inside = beams([0, 0], 0.0, scene(cylinders=[(0.05, 0.0, 0.15)]))
    assert np.all(inside == pytest.approx(0.14))  # from inside: every beam at range_min
    edge = beams([9.0, 0], 0.0, scene())[12]
    assert edge == pytest.approx(3.5)  # field edges are not seen
    just_in = beams([0, 0], 0.0, scene(cylinders=[(3.6, 0.0, 0.15)]))[12]
    assert just_in == pytest.approx(3.45, abs=1e-5)


def test_box_face_and_rotated_corner():
    # Axis-aligned square, half side 0.1, at (2, 0): the face at x = 1.9.
    assert beams([0, 0], 0.0, scene(boxes=[(2.0, 0.0, 0.1, 0.0)]))[12] == pytest.approx(1.9)
    # Rotated by 45 deg, a corner points at the UAV: distance 2 - 0.1 sqrt(2).
    d = beams([0, 0], 0.0, scene(boxes=[(2.0, 0.0, 0.1, math.pi / 4)]))[12]
    assert d == pytest.approx(2.0 - 0.1 * math.sqrt(2), abs=1e-5)
    # Rotated by 30 deg, a beam through the corner region from above:
    a = math.radians(30)
    corner = np.array([2.0, 0.0]) + 0.1 * np.array(
        [math.cos(a) - math.sin(a), math.sin(a) + math.cos(a)]
    )  # corner (+h, +h) of the rotated square
    pos = corner + np.array([0.0, 1.0])  # 1 m straight above the corner, looking down
    d = beams(pos, -math.pi / 2, scene(boxes=[(2.0, 0.0, 0.1, a)]))[12]
    assert d == pytest.approx(1.0, abs=1e-5)


def test_box_symmetry_quarter_turn():
    o1 = scene(boxes=[(1.5, 0.7, 0.1, 0.3)])
    o2 = scene(boxes=[(1.5, 0.7, 0.1, 0.3 + math.pi / 2)])
    np.testing.assert_allclose(beams([0, 0], 0.2, o1), beams([0, 0], 0.2, o2), atol=1e-5)


def test_inactive_obstacles_are_invisible():
    o = scene(cylinders=[(2.0, 0.0, 0.15)])
    o = o.replace(active=jnp.zeros(2, bool))
    d, c = scan(jnp.zeros(2), jnp.float32(0), o)
    assert np.all(np.asarray(d) == pytest.approx(3.5))
    assert float(c) == pytest.approx(1e3)


def test_clearance_matches_scene_distance():
    o = scene(cylinders=[(1.0, 0.5, 0.15)], boxes=[(-1.0, -0.3, 0.1, 0.4)])
    for pos in ([0.0, 0.0], [0.7, 0.4], [-0.8, -0.1]):
        p = jnp.asarray(pos, jnp.float32)
        got = float(scan(p, jnp.float32(0), o)[1])
        assert got == pytest.approx(float(clearance(p, o)), abs=1e-6)


# Batched, single and vmapped give the same beams --------------------------------------


@pytest.fixture(scope="module")
def random_states():
    env, params = navjax.make_env("train")
    keys = jax.random.split(jax.random.key(0), 96)
    _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)
    return env, params, states


def test_vmap_matches_single(random_states):
    env, params, states = random_states
    batched = jax.jit(jax.vmap(env.lidar, in_axes=(0, None)))(states, params)
    single = jax.jit(env.lidar)
    for i in (0, 17, 95):
        s = jax.tree.map(lambda x, i=i: x[i], states)
        np.testing.assert_allclose(batched[i], single(s, params), atol=1e-6)
    assert batched.shape == (96, 25)


def test_nested_vmap(random_states):
    env, params, states = random_states
    nested = jax.tree.map(lambda x: x.reshape((4, 24) + x.shape[1:]), states)
    out = jax.jit(jax.vmap(jax.vmap(env.lidar, in_axes=(0, None)), in_axes=(0, None)))(
        nested, params
    )
    flat = jax.jit(jax.vmap(env.lidar, in_axes=(0, None)))(states, params)
    np.testing.assert_allclose(out.reshape(96, 25), flat, atol=1e-6)


@given(
    x=st.floats(-10, 10),
    y=st.floats(-10, 10),
    yaw=st.floats(-4, 4),
    which=st.integers(0, 95),
)
def test_beams_always_in_range(random_states, x, y, yaw, which):
    env, params, states = random_states
    s = jax.tree.map(lambda a: a[which], states)
    d = np.asarray(JIT_LIDAR(jnp.array([x, y], jnp.float32), jnp.float32(yaw), s.obstacles, params))
    assert d.shape == (25,)
    assert np.all(np.isfinite(d))
    assert np.all((d >= 0.14) & (d <= 3.5))


# MuJoCo cross-check -------------------------------------------------------------------


def mjcf(o: Obstacles) -> str:
    geoms = []
    for k, (c, kind, size, angle, on) in enumerate(
        zip(
            np.asarray(o.center, np.float64),
            np.asarray(o.kind),
            np.asarray(o.size, np.float64),
            np.asarray(o.angle, np.float64),
            np.asarray(o.active),
            strict=True,
        )
    ):
        if not on:
            continue
        c, size, angle = c.tolist(), float(size), float(angle)
        pos = f"{c[0]!r} {c[1]!r} 0"
        if kind == 0:
            geoms.append(f'<geom name="g{k}" type="cylinder" size="{size!r} 1" pos="{pos}"/>')
        else:
            q = f"{math.cos(angle / 2)!r} 0 0 {math.sin(angle / 2)!r}"
            geoms.append(
                f'<geom name="g{k}" type="box" size="{size!r} {size!r} 1" pos="{pos}" quat="{q}"/>'
            )
    return "<mujoco><worldbody>" + "".join(geoms) + "</worldbody></mujoco>"


def mujoco_beams(model, data, pos, yaw, angles):
    geomid = np.zeros(1, np.int32)
    out = []
    for theta in angles:
        vec = np.array([math.cos(yaw + theta), math.sin(yaw + theta), 0.0])
        d = mujoco.mj_ray(model, data, np.array([pos[0], pos[1], 0.0]), vec, None, 1, -1, geomid)
        out.append(3.5 if d < 0 else d)
    return np.clip(out, 0.14, 3.5)


@pytest.fixture(scope="module")
def mujoco_cases():
    """Random training scenes (rotated boxes), 10 poses each, clear of obstacles."""
    env, params = navjax.make_env("train")
    rng = np.random.default_rng(0)
    cases = []
    for seed in range(6):
        _, state = jax.jit(env.reset)(jax.random.key(seed), params)
        o = state.obstacles
        model = mujoco.MjModel.from_xml_string(mjcf(o))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        poses = []
        while len(poses) < 10:
            pos = rng.uniform(-9, 9, 2)
            if float(clearance(jnp.asarray(pos, jnp.float32), o)) > 0.05:
                poses.append((pos, rng.uniform(-math.pi, math.pi)))
        cases.append((o, model, data, poses))
    return params, cases


def test_lidar_matches_mujoco_float32(mujoco_cases):
    params, cases = mujoco_cases
    f = jax.jit(lambda pos, yaw, o: lidar(pos, yaw, o, params))
    diffs, hits = [], 0
    for o, model, data, poses in cases:
        for pos, yaw in poses:
            ours = np.asarray(f(jnp.asarray(pos, jnp.float32), jnp.float32(yaw), o))
            ref = mujoco_beams(model, data, pos, yaw, BEAMS.astype(np.float64))
            diffs.append(np.abs(ours - ref))
            hits += int(np.sum(ref < 3.5))
    diffs = np.concatenate(diffs)
    assert diffs.size >= 1000
    assert hits >= 200  # enough beams actually hit something
    assert diffs.max() < 2e-4, diffs.max()
    print(f"float32: {diffs.size} beams, {hits} hits, max |diff| {diffs.max():.2e} m")


def test_lidar_matches_mujoco_float64(mujoco_cases):
    params, cases = mujoco_cases
    diffs = []
    angles = np.linspace(-2 * math.pi / 3, 2 * math.pi / 3, 25)
    with jax.enable_x64(True):
        f = jax.jit(lambda pos, yaw, o: lidar(pos, yaw, o, params))
        for o, model, data, poses in cases:
            o64 = Obstacles.create(
                jnp.asarray(np.asarray(o.center), jnp.float64),
                o.kind,
                jnp.asarray(np.asarray(o.size), jnp.float64),
                jnp.asarray(np.asarray(o.angle), jnp.float64),
                active=o.active,
            )
            for pos, yaw in poses:
                ours = np.asarray(f(jnp.asarray(pos, jnp.float64), jnp.float64(yaw), o64))
                assert ours.dtype == np.float64
                diffs.append(np.abs(ours - mujoco_beams(model, data, pos, yaw, angles)))
    diffs = np.concatenate(diffs)
    assert diffs.size >= 1000
    assert diffs.max() < 1e-9, diffs.max()
    print(f"float64: {diffs.size} beams, max |diff| {diffs.max():.2e} m")
