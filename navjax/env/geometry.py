"""Obstacles and scenes as data, and exact distances to them (SPEC 1).

A scene has a fixed number of obstacle slots. Slots [0, max_cylinders) hold cylinders
and slots [max_cylinders, max_cylinders + max_boxes) hold square boxes; the first
``num_cylinders`` cylinder slots and the first ``num_boxes`` box slots are active.
Box slots may also hold rectangles (``half_length`` differing from ``size``): the walls,
rows and rooms of the structured layouts (`navjax.env.layouts`) sit after the clutter.
`Obstacles` carries this layout, and the LiDAR reads it to use the right intersection
for each slot without computing both. `navjax.env.scene` draws and moves them.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

CYLINDER = 0
BOX = 1


@struct.dataclass
class Obstacles:
    """Obstacle arrays of one scene, N = cylinder_slots + box_slots slots.

    center (N, 2) m; size (N,) radius, or a box's half extent across its axis, m;
    angle (N,) box yaw, rad (0 for cylinders); velocity (N, 2) m/s; active (N,) bool;
    half_length (N,) a box's half extent along its axis (equal to size for a square and
    for a cylinder), m; axis (N, 2) = (cos angle, sin angle), kept so that a step needs
    no trigonometry per obstacle (boxes do not rotate). Slots [0, cylinder_slots)
    hold cylinders and the rest boxes: ``kind`` derives from that layout, and
    ``axis`` from ``angle`` (``replace(angle=...)`` recomputes it and refuses
    ``axis`` itself), so neither can fall out of step. Build with `Obstacles.create`.
    """

    center: jnp.ndarray
    size: jnp.ndarray
    angle: jnp.ndarray
    velocity: jnp.ndarray
    active: jnp.ndarray
    half_length: jnp.ndarray
    axis: jnp.ndarray
    cylinder_slots: int = struct.field(pytree_node=False, default=0)
    box_slots: int = struct.field(pytree_node=False, default=0)

    @classmethod
    def create(
        cls, center, kind, size, angle, velocity=None, active=None, half_length=None
    ) -> Obstacles:
        """Obstacles from their arrays; velocity defaults to 0, active to all and
        half_length to size (squares).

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
        size = jnp.broadcast_to(jnp.asarray(size, center.dtype), center.shape[:-1])
        return cls(
            center=center,
            size=size,
            angle=angle,
            velocity=jnp.zeros_like(center) if velocity is None else jnp.asarray(velocity),
            active=jnp.ones(center.shape[:-1], bool) if active is None else jnp.asarray(active),
            half_length=size if half_length is None else jnp.asarray(half_length, center.dtype),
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

    @property
    def moving(self) -> jnp.ndarray:
        """Which slots hold an active obstacle that moves, the shape of ``active``."""
        return self.active & jnp.any(self.velocity != 0, axis=-1)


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


def box_distance(qx, qy, half_x, half_y):
    """Signed distance from the point (qx, qy), given in a box's own frame, to the
    surface of that box of half extents ``half_x`` (along its axis) and ``half_y``;
    negative inside."""
    dx, dy = jnp.abs(qx) - half_x, jnp.abs(qy) - half_y
    mx, my = jnp.maximum(dx, 0.0), jnp.maximum(dy, 0.0)
    outside = jnp.sqrt(mx * mx + my * my)  # field-sized values: no hypot scaling needed
    return outside + jnp.minimum(jnp.maximum(dx, dy), 0.0)


def to_box_frame(rel, axis):
    """A vector ``rel`` (..., 2) in the frame of a box whose axis is (cos, sin) (..., 2)."""
    c, s = axis[..., 0], axis[..., 1]
    return rel[..., 0] * c + rel[..., 1] * s, rel[..., 1] * c - rel[..., 0] * s


def surface_distance(point: jnp.ndarray, obstacles: Obstacles) -> jnp.ndarray:
    """Signed distance (m) from ``point`` (2,) to each obstacle's surface, (N,).

    Negative inside an obstacle. Exact for circles and for oriented boxes.
    """
    rel = point - obstacles.center
    circle = jnp.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2) - obstacles.size
    box = box_distance(*to_box_frame(rel, obstacles.axis), obstacles.half_length, obstacles.size)
    return jnp.where(obstacles.kind == CYLINDER, circle, box)


def clearance(point: jnp.ndarray, obstacles: Obstacles, far: float = 1e3) -> jnp.ndarray:
    """Distance (m) from ``point`` to the nearest active obstacle surface, ().

    ``far`` is returned when no obstacle is active.
    """
    d = surface_distance(point, obstacles)
    return jnp.min(jnp.where(obstacles.active, d, far), initial=far)
