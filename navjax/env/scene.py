"""Obstacle placement and motion (SPEC 1): the slots' layout, an episode's obstacles
drawn by rejection rounds, and their motion, bouncing off the field edges. The data
types and distances are in `navjax.env.geometry`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from navjax import xla
from navjax.env import layouts
from navjax.env.geometry import BOX, Obstacles, surface_distance
from navjax.env.params import EnvParams


def slot_layout(params: EnvParams):
    """Kinds, sizes and active mask of the slots, each (N,): the cylinders, the clutter's
    boxes, then the layout's slots (inactive here; `sample_obstacles` fills them)."""
    nc, nb, nl = params.max_cylinders, params.max_boxes, params.layout_slots
    kind = jnp.concatenate([jnp.zeros(nc, jnp.int32), jnp.ones(nb + nl, jnp.int32)])
    size = jnp.concatenate(
        [jnp.full(nc, params.cylinder_radius), jnp.full(nb + nl, params.box_half_size)]
    )
    active = jnp.concatenate(
        [
            jnp.arange(nc) < params.num_cylinders,
            jnp.arange(nb) < params.num_boxes,
            jnp.zeros(nl, bool),
        ]
    )
    return kind, size, active


def _episode_counts(key, params: EnvParams) -> jnp.ndarray:
    """Slots active this episode, (N,): of each kind the first c, with c uniform in
    [ceil(min_active_fraction * num), num] (all of them when the fraction is 1)."""
    nums = jnp.array([params.num_cylinders, params.num_boxes])
    lows = jnp.ceil(params.min_active_fraction * nums).astype(jnp.int32)
    counts = lows + jnp.floor(jax.random.uniform(key, (2,)) * (nums - lows + 1)).astype(jnp.int32)
    counts = jnp.minimum(counts, nums)
    nc, nb = params.max_cylinders, params.max_boxes
    return jnp.concatenate(
        [
            jnp.arange(nc) < counts[0],
            jnp.arange(nb) < counts[1],
            jnp.zeros(params.layout_slots, bool),
        ]
    )


def sample_obstacles(
    key: jax.Array, params: EnvParams, goal: jnp.ndarray
) -> tuple[Obstacles, jnp.ndarray]:
    """Draw a scene: uniform centres by vectorised rejection rounds (SPEC 1).

    Every slot draws ``params.placement_rounds`` candidate centres at once; a slot
    keeps the first candidate whose surface clears the start by ``start_clearance``
    and ``goal`` by ``goal_clearance`` (and the layout's openings by half their width).
    A slot with no valid candidate is deactivated. The layout's rectangles
    (`navjax.env.layouts`) take the last ``layout_slots`` slots.

    Returns the obstacles and the number of active obstacles that had to be
    deactivated that way ((), int32).
    """
    k_pos, k_angle, k_dir = jax.random.split(key, 3)
    # Side streams, so that scenes without per-episode counts or speeds stay as they were.
    k_count, k_speed = jax.random.fold_in(key, 101), jax.random.fold_in(key, 102)
    kind, size, active = slot_layout(params)
    n = kind.shape[0]
    if params.max_obstacles:
        active = active & _episode_counts(k_count, params)
    angle = jnp.where(
        kind == BOX, jax.random.uniform(k_angle, (n,), maxval=params.box_angle_max), 0.0
    )
    lo = params.obstacle_region[jnp.array([0, 2])]
    hi = params.obstacle_region[jnp.array([1, 3])]
    candidates = xla.uniform(k_pos, (params.placement_rounds, n, 2), minval=lo, maxval=hi)

    lay = None
    if params.layout_slots:
        lay = layouts.draw(
            jax.random.fold_in(key, 103), params, params.start.astype(goal.dtype), goal
        )

    def valid(center):
        obs = Obstacles.create(center, params.max_cylinders, size, angle, active=active)
        ok = (surface_distance(params.start, obs) >= params.start_clearance) & (
            surface_distance(goal, obs) >= params.goal_clearance
        )
        return ok if lay is None else ok & _clear_of_openings(lay, obs, params)

    def another_round(r, placed):
        center, ok = placed
        center = jnp.where(ok[:, None], center, candidates[r])
        return center, valid(center)

    # A loop over the rounds, not a copy of the round per round: compiling the scene's
    # draw took a second longer that way, in every program that resets an episode.
    center, ok = jax.lax.fori_loop(
        1, params.placement_rounds, another_round, (candidates[0], valid(candidates[0]))
    )
    velocity = _velocities(k_dir, k_speed, params, n).astype(center.dtype)
    slots = dict(center=center, size=size, half_length=size, angle=angle, active=active & ok)
    if lay is not None:
        slots, velocity = _with_layout(slots, lay, velocity)
    misplaced = jnp.sum(active & ~ok).astype(jnp.int32)
    obstacles = Obstacles.create(kind=params.max_cylinders, velocity=velocity, **slots)
    return obstacles, misplaced


def _clear_of_openings(lay: layouts.Layout, obs: Obstacles, params: EnvParams) -> jnp.ndarray:
    """Whether each slot's surface clears every opening's centre by half its width."""
    gaps = jax.vmap(surface_distance, in_axes=(0, None))(lay.keep_out, obs)
    clear = (gaps >= params.layout_opening / 2) | ~lay.keep_out_active[:, None]
    return jnp.all(clear, axis=0)


def _with_layout(slots: dict, lay: layouts.Layout, velocity) -> tuple[dict, jnp.ndarray]:
    """The slot arrays and velocity with the layout's rectangles, at rest, in the
    last slots."""
    n, s = slots["center"].shape[0], lay.active.shape[0]
    at = jnp.arange(n - s, n)
    velocity = velocity.at[at].set(0.0)
    fill = dict(
        center=lay.center, size=lay.half_width, half_length=lay.half_length,
        angle=lay.angle, active=lay.active,
    )  # fmt: skip
    return {k: v.at[at].set(fill[k]) for k, v in slots.items()}, velocity


def _velocities(k_dir, k_speed, params: EnvParams, n: int) -> jnp.ndarray:
    """Every slot's velocity (n, 2): the episode's speed along a random sign of x, or
    along a uniform heading."""
    if params.obstacle_direction == "x":
        sign = jnp.where(jax.random.bernoulli(k_dir, 0.5, (n,)), 1.0, -1.0)
        direction = jnp.stack([sign, jnp.zeros(n)], axis=-1)
    else:
        heading = jax.random.uniform(k_dir, (n,), minval=-jnp.pi, maxval=jnp.pi)
        direction = jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
    spread = jnp.maximum(params.obstacle_speed_max - params.obstacle_speed, 0.0)
    speed = params.obstacle_speed + spread * jax.random.uniform(k_speed)
    return speed * direction


def advance(obstacles: Obstacles, dt, field_half_size) -> Obstacles:
    """Move every obstacle by velocity * dt, reflecting off the field edges.

    A centre that crosses an edge is mirrored back inside and that velocity component
    reverses (SPEC 1: obstacles reverse when their centre reaches the edge). A component
    at rest stays where it is, inside the field or not: a layout's wall that runs past
    the edge has its centre outside, and must not be mirrored onto its own opening.
    """
    moves = obstacles.velocity != 0
    center = obstacles.center + obstacles.velocity * dt
    over = moves & (center > field_half_size)
    under = moves & (center < -field_half_size)
    center = jnp.where(over, 2 * field_half_size - center, center)
    center = jnp.where(under, -2 * field_half_size - center, center)
    velocity = jnp.where(over | under, -obstacles.velocity, obstacles.velocity)
    # A step longer than the field (never with sane speeds) must still stay inside.
    inside = jnp.clip(center, -field_half_size, field_half_size)
    return obstacles.replace(center=jnp.where(moves, inside, center), velocity=velocity)
