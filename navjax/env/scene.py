"""Obstacles: layout, exact surface distances, placement and motion (SPEC 1).

A scene has a fixed number of obstacle slots. Slots [0, max_cylinders) hold cylinders
and slots [max_cylinders, max_cylinders + max_boxes) hold square boxes; the first
``num_cylinders`` cylinder slots and the first ``num_boxes`` box slots are active.
`Obstacles` carries this layout, and the LiDAR reads it to use the right intersection
for each slot without computing both.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from navjax import xla
from navjax.env.params import EnvParams

CYLINDER = 0
BOX = 1


@struct.dataclass
class Obstacles:
    """Obstacle arrays of one scene, N = cylinder_slots + box_slots slots.

    center (N, 2) m; size (N,) radius or half side, m; angle (N,) box yaw, rad (0 for
    cylinders); velocity (N, 2) m/s; active (N,) bool; axis (N, 2) = (cos angle,
    sin angle), kept so that a step needs no trigonometry per obstacle (boxes do not
    rotate). Slots [0, cylinder_slots) hold cylinders and the rest boxes: ``kind``
    derives from that layout, and ``axis`` from ``angle`` (``replace(angle=...)``
    recomputes it and refuses ``axis`` itself), so neither can fall out of step.
    Build with `Obstacles.create`.
    """

    center: jnp.ndarray
    size: jnp.ndarray
    angle: jnp.ndarray
    velocity: jnp.ndarray
    active: jnp.ndarray
    axis: jnp.ndarray
    cylinder_slots: int = struct.field(pytree_node=False, default=0)
    box_slots: int = struct.field(pytree_node=False, default=0)

    @classmethod
    def create(cls, center, kind, size, angle, velocity=None, active=None) -> Obstacles:
        """Obstacles from their arrays; velocity defaults to 0 and active to all.

        ``kind`` is the number of cylinder slots (the rest are boxes), or the kind of
        every slot (0 cylinder, 1 box) with all cylinders before all boxes.
        """
        center = jnp.asarray(center)
        n = center.shape[-2]
        if isinstance(kind, (int, np.integer)):
            cylinders = int(kind)
        else:
            kinds = np.asarray(kind).astype(int)
            cylinders = int(np.sum(kinds == CYLINDER))
            if (
                kinds.shape[-1] != n
                or np.any(kinds[..., :cylinders] != CYLINDER)
                or np.any(kinds[..., cylinders:] != BOX)
            ):
                raise ValueError(
                    f"kind={kinds.tolist()}: needs {n} slots of 0 (cylinder) then 1 (box)"
                )
        if not 0 <= cylinders <= n:
            raise ValueError(f"kind={cylinders} cylinder slots: must be in [0, {n}]")
        angle = jnp.asarray(angle, center.dtype)
        return cls(
            center=center,
            size=jnp.asarray(size, center.dtype),
            angle=angle,
            velocity=jnp.zeros_like(center) if velocity is None else jnp.asarray(velocity),
            active=jnp.ones(center.shape[:-1], bool) if active is None else jnp.asarray(active),
            axis=_axis(angle),
            cylinder_slots=cylinders,
            box_slots=n - cylinders,
        )

    @property
    def num_slots(self) -> int:
        return self.cylinder_slots + self.box_slots

    @property
    def kind(self) -> jnp.ndarray:
        """Kind of each slot, (N,): 0 cylinder, 1 box."""
        return jnp.concatenate(
            [jnp.zeros(self.cylinder_slots, jnp.int32), jnp.ones(self.box_slots, jnp.int32)]
        )


def _axis(angle):
    return jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)


def _replace(self: Obstacles, **changes) -> Obstacles:
    """``dataclasses.replace`` that keeps the derived fields derived."""
    import dataclasses

    fixed = {"axis", "cylinder_slots", "box_slots"} & set(changes)
    if fixed:
        raise TypeError(
            f"Obstacles.{sorted(fixed)[0]} derives from angle and the slot layout; "
            "replace angle, or build new obstacles with Obstacles.create"
        )
    if "angle" in changes:
        changes["axis"] = _axis(jnp.asarray(changes["angle"]))
    return dataclasses.replace(self, **changes)


Obstacles.replace = _replace  # after struct.dataclass, which installs its own replace


@struct.dataclass
class Scene:
    """The layout an episode starts from: start (2,) m, heading () rad, goal (2,) m and
    the obstacles as they are at t = 0. A scene file or a suite's episode holds one;
    ``params.scene`` set to one makes every episode start from it, and
    `navjax.env.NavEnv.reset_to` starts one episode from any. Batched, every leaf has a
    leading (episodes,) axis."""

    start: jnp.ndarray
    heading: jnp.ndarray
    goal: jnp.ndarray
    obstacles: Obstacles


def square_distance(qx, qy, half):
    """Signed distance from the point (qx, qy), given in a square's own frame, to the
    surface of that square of half side ``half``; negative inside."""
    dx, dy = jnp.abs(qx) - half, jnp.abs(qy) - half
    mx, my = jnp.maximum(dx, 0.0), jnp.maximum(dy, 0.0)
    outside = jnp.sqrt(mx * mx + my * my)  # field-sized values: no hypot scaling needed
    return outside + jnp.minimum(jnp.maximum(dx, dy), 0.0)


def to_box_frame(rel, axis):
    """A vector ``rel`` (..., 2) in the frame of a box whose axis is (cos, sin) (..., 2)."""
    c, s = axis[..., 0], axis[..., 1]
    return rel[..., 0] * c + rel[..., 1] * s, rel[..., 1] * c - rel[..., 0] * s


def surface_distance(point: jnp.ndarray, obstacles: Obstacles) -> jnp.ndarray:
    """Signed distance (m) from ``point`` (2,) to each obstacle's surface, (N,).

    Negative inside an obstacle. Exact for circles and for oriented squares.
    """
    rel = point - obstacles.center
    circle = jnp.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2) - obstacles.size
    box = square_distance(*to_box_frame(rel, obstacles.axis), obstacles.size)
    return jnp.where(obstacles.kind == CYLINDER, circle, box)


def clearance(point: jnp.ndarray, obstacles: Obstacles, far: float = 1e3) -> jnp.ndarray:
    """Distance (m) from ``point`` to the nearest active obstacle surface, ().

    ``far`` is returned when no obstacle is active.
    """
    d = surface_distance(point, obstacles)
    return jnp.min(jnp.where(obstacles.active, d, far), initial=far)


def slot_layout(params: EnvParams):
    """Kinds, sizes and active mask of the slots, each (N,)."""
    nc, nb = params.max_cylinders, params.max_boxes
    kind = jnp.concatenate([jnp.zeros(nc, jnp.int32), jnp.ones(nb, jnp.int32)])
    size = jnp.concatenate(
        [jnp.full(nc, params.cylinder_radius), jnp.full(nb, params.box_half_size)]
    )
    active = jnp.concatenate(
        [jnp.arange(nc) < params.num_cylinders, jnp.arange(nb) < params.num_boxes]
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
    return jnp.concatenate([jnp.arange(nc) < counts[0], jnp.arange(nb) < counts[1]])


def sample_obstacles(
    key: jax.Array, params: EnvParams, goal: jnp.ndarray
) -> tuple[Obstacles, jnp.ndarray]:
    """Draw a scene: uniform centres by vectorised rejection rounds (SPEC 1).

    Every slot draws ``params.placement_rounds`` candidate centres at once; a slot
    keeps the first candidate whose surface clears the start by ``start_clearance``
    and ``goal`` by ``goal_clearance``. A slot with no valid candidate is deactivated.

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

    def valid(center):
        obs = Obstacles.create(center, params.max_cylinders, size, angle, active=active)
        return (surface_distance(params.start, obs) >= params.start_clearance) & (
            surface_distance(goal, obs) >= params.goal_clearance
        )

    def another_round(r, placed):
        center, ok = placed
        center = jnp.where(ok[:, None], center, candidates[r])
        return center, valid(center)

    # A loop over the rounds, not a copy of the round per round: compiling the scene's
    # draw took a second longer that way, in every program that resets an episode.
    center, ok = jax.lax.fori_loop(
        1, params.placement_rounds, another_round, (candidates[0], valid(candidates[0]))
    )
    misplaced = jnp.sum(active & ~ok).astype(jnp.int32)

    if params.obstacle_direction == "x":
        sign = jnp.where(jax.random.bernoulli(k_dir, 0.5, (n,)), 1.0, -1.0)
        direction = jnp.stack([sign, jnp.zeros(n)], axis=-1)
    else:
        heading = jax.random.uniform(k_dir, (n,), minval=-jnp.pi, maxval=jnp.pi)
        direction = jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
    spread = jnp.maximum(params.obstacle_speed_max - params.obstacle_speed, 0.0)
    speed = params.obstacle_speed + spread * jax.random.uniform(k_speed)
    velocity = speed * direction
    obstacles = Obstacles.create(
        center, params.max_cylinders, size, angle, velocity.astype(center.dtype), active & ok
    )
    return obstacles, misplaced


def advance(obstacles: Obstacles, dt, field_half_size) -> Obstacles:
    """Move every obstacle by velocity * dt, reflecting off the field edges.

    A centre that crosses an edge is mirrored back inside and that velocity component
    reverses (SPEC 1: obstacles reverse when their centre reaches the edge).
    """
    center = obstacles.center + obstacles.velocity * dt
    over = center > field_half_size
    under = center < -field_half_size
    center = jnp.where(over, 2 * field_half_size - center, center)
    center = jnp.where(under, -2 * field_half_size - center, center)
    velocity = jnp.where(over | under, -obstacles.velocity, obstacles.velocity)
    # A step longer than the field (never with sane speeds) must still stay inside.
    center = jnp.clip(center, -field_half_size, field_half_size)
    return obstacles.replace(center=center, velocity=velocity)
