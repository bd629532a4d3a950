"""The 25-beam LiDAR: exact ray casts against circles and oriented boxes (SPEC 3).

Beam i points at theta_i = -fov/2 + i * fov / (num_beams - 1) from the heading
(-120 deg ... +120 deg, 10 deg apart) and returns the distance to the first obstacle
surface it meets, clipped to [range_min, range_max]; a beam that meets nothing reads
range_max. A beam cast from inside an obstacle reads range_min. Field edges are not
seen (ours).

How it is computed. Under ``jax.vmap`` a custom batching rule takes over, so that the
layout suits a CPU: beam directions (num_beams, B) from one cos/sin of each heading;
obstacle arrays obstacle-major, (N, B); cylinders and boxes (fixed slot ranges) each
with their own intersection, never both; inactive slots moved out of range instead of
masked per pair. The environments are cut into chunks of CHUNK and all
(slot, beam, environment) pairs of a chunk are reduced in one fused kernel that stays
in cache. On 2 CPU cores this is several times faster than plain vmap of a
per-environment loop. The single-environment function is the same kernel with a
batch of one. The clearance (exact distance to the nearest surface, for collisions)
comes out of the same pass.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from navjax.env.geometry import Obstacles, box_distance, to_box_frame
from navjax.env.params import EnvParams


def beam_angles(params: EnvParams) -> jnp.ndarray:
    """Beam angles relative to the heading, rad, (num_beams,)."""
    return jnp.linspace(-params.fov / 2, params.fov / 2, params.num_beams)


def ray_circle(fx, fy, radius_sq, ux, uy):
    """Distance along the unit ray (ux, uy) to a circle, or inf.

    (fx, fy) is the circle centre relative to the ray origin and ``radius_sq`` its
    squared radius. With b the projection of the centre on the ray and e its
    perpendicular offset, the ray meets the circle at b -+ sqrt(r^2 - e^2); an origin
    inside the circle gives 0.
    """
    b = fx * ux + fy * uy
    e = fx * uy - fy * ux
    disc = radius_sq - e * e
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    hit = (disc >= 0.0) & (b + root >= 0.0)
    return jnp.where(hit, jnp.maximum(b - root, 0.0), jnp.inf)


def ray_box(ox, oy, half_x, half_y, c, s, ux, uy):
    """Distance along the unit ray (ux, uy) to a box of half extents ``half_x`` (along
    its axis) and ``half_y``, or inf.

    (ox, oy) is the ray origin in the box's frame (centre at 0, axes rotated by the
    box's yaw, whose cosine and sine are c and s). Slab test without per-pair
    division: each axis is flipped so that the ray runs towards +, the slab is entered
    at n / |v| and left at f / |v|; comparisons are cross-multiplied and only the
    entering distance is divided. An origin inside the box gives 0.
    """
    vx = ux * c + uy * s
    vy = uy * c - ux * s
    ax, ay = jnp.abs(vx), jnp.abs(vy)
    px = jnp.where(vx >= 0.0, ox, -ox)
    py = jnp.where(vy >= 0.0, oy, -oy)
    nx, fx = -half_x - px, half_x - px
    ny, fy = -half_y - py, half_y - py
    hit = (fx >= 0.0) & (fy >= 0.0) & (nx * ay <= fy * ax) & (ny * ax <= fx * ay)
    use_x = nx * ay >= ny * ax
    num = jnp.maximum(jnp.where(use_x, nx, ny), 0.0)
    den = jnp.maximum(jnp.where(use_x, ax, ay), jnp.finfo(ax.dtype).tiny)
    return jnp.where(hit, num / den, jnp.inf)


# An inactive slot is moved this far away (m) instead of being masked per beam: it can
# only be "hit" beyond range_max, which the final clip removes.
_FAR = 1e6
# Environments per chunk: all (slot, beam, environment) pairs of a chunk are evaluated
# in one fused kernel that stays in cache; chunks run one after the other.
CHUNK = 64


def _nearest_hits(rows, hit, ux, uy):
    """min over slots of hit(slot, beam, env): rows are (N, b) arrays, ux/uy (beams, b)."""
    t = jax.vmap(lambda *r: hit(*(v[None, :] for v in r), ux, uy))(*rows)
    return t.min(axis=0)


def _chunked_nearest_hits(rows, hit, ux, uy):
    """`_nearest_hits` over chunks of CHUNK environments (the last axis)."""
    b = ux.shape[-1]
    if b <= CHUNK:
        return _nearest_hits(rows, hit, ux, uy)
    pad = -b % CHUNK
    if pad:
        rows = tuple(jnp.pad(r, ((0, 0), (0, pad)), constant_values=_FAR) for r in rows)
        ux, uy = (jnp.pad(u, ((0, 0), (0, pad))) for u in (ux, uy))

    def chunk(i):
        take = lambda x: jax.lax.dynamic_slice_in_dim(x, i * CHUNK, CHUNK, axis=-1)  # noqa: E731
        return _nearest_hits(tuple(map(take, rows)), hit, take(ux), take(uy))

    d = jax.lax.map(chunk, jnp.arange((b + pad) // CHUNK))  # (chunks, beams, CHUNK)
    return jnp.moveaxis(d, 0, 1).reshape(ux.shape[0], -1)[:, :b]


def _sense_batched(pos, yaw, center, size, length, axis, active, angles, num_cylinders):
    """Batched kernel. pos (B, 2), yaw (B,), obstacle arrays (B, N[, 2]) with cylinders
    in slots [0, num_cylinders) and boxes after, angles (num_beams,) or (B, num_beams).

    Returns first-hit distances (B, num_beams), inf where nothing is hit (or beyond
    range for inactive slots), and the clearance (B,), the distance to the nearest
    active obstacle surface (inf if none).
    """
    nc = num_cylinders
    # Beam directions by angle addition, cos/sin of the heading once per environment.
    # A (2, beams, 2) x (B, 2) contraction materialises the heading; as an elementwise
    # product XLA would fuse the (B,) trig into the (beams, B) result and evaluate it
    # once per beam.
    heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)], axis=-1)  # (B, 2)
    if angles.ndim == 1:
        ca, sa = jnp.cos(angles), jnp.sin(angles)
        rot = jnp.stack([jnp.stack([ca, -sa], -1), jnp.stack([sa, ca], -1)])
        ux, uy = jnp.einsum("kbj,nj->kbn", rot, heading)  # (num_beams, B) each
    else:  # per-environment beam angles (batched params)
        ca, sa = jnp.cos(angles.T), jnp.sin(angles.T)
        ux = heading[:, 0] * ca - heading[:, 1] * sa
        uy = heading[:, 1] * ca + heading[:, 0] * sa

    # Obstacle-major (N, B) views: each loop step reads one row per array.
    rel = jnp.moveaxis(center, 1, 0) - pos[None, :, :]  # centre - UAV
    rx, ry = rel[..., 0], rel[..., 1]
    size, active, length = size.T, active.T, length.T[nc:]
    axis = jnp.moveaxis(axis, 1, 0)[nc:]
    c, s = axis[..., 0], axis[..., 1]
    # The UAV in each box frame: R(-angle) (pos - centre).
    ox, oy = to_box_frame(-rel[nc:], axis)

    surface = jnp.concatenate(
        [jnp.sqrt(rx[:nc] ** 2 + ry[:nc] ** 2) - size[:nc], box_distance(ox, oy, length, size[nc:])]
    )
    clearance = jnp.min(jnp.where(active, surface, jnp.inf), axis=0, initial=jnp.inf)

    cylinders = (
        jnp.where(active[:nc], rx[:nc], _FAR),
        jnp.where(active[:nc], ry[:nc], _FAR),
        size[:nc] ** 2,
    )
    boxes = (
        jnp.where(active[nc:], ox, _FAR),
        jnp.where(active[nc:], oy, _FAR),
        length,
        size[nc:],
        c,
        s,
    )
    d = jnp.full(ux.shape, jnp.inf, pos.dtype)
    for rows, hit in ((cylinders, ray_circle), (boxes, ray_box)):
        if rows[0].shape[0]:
            d = jnp.minimum(d, _chunked_nearest_hits(rows, hit, ux, uy))
    return d.T, clearance


@functools.cache
def _sense(num_cylinders: int):
    """The single-environment kernel for a slot layout, with its batching rule."""

    @jax.custom_batching.custom_vmap
    def sense(pos, yaw, center, size, length, axis, active, angles):
        per_env = (a[None] for a in (pos, yaw, center, size, length, axis, active))
        hits, clearance = _sense_batched(*per_env, angles, num_cylinders)
        return hits[0], clearance[0]

    @sense.def_vmap
    def sense_vmap(axis_size, in_batched, *args):
        per_env = [
            a if b else jnp.broadcast_to(a, (axis_size,) + a.shape)
            for a, b in zip(args[:7], in_batched[:7], strict=False)
        ]
        return _sense_batched(*per_env, args[7], num_cylinders), (True, True)

    return sense


def sense(pos: jnp.ndarray, yaw: jnp.ndarray, obstacles: Obstacles, params: EnvParams):
    """LiDAR and clearance at a pose, in one pass over the obstacles.

    Returns beam distances (num_beams,) in metres, clipped to [range_min, range_max],
    and the clearance (), the exact distance from ``pos`` to the nearest active
    obstacle surface (1e3 m when there is none).
    """
    o = obstacles
    hits, clearance = _sense(o.cylinder_slots)(
        pos, yaw, o.center, o.size, o.half_length, o.axis, o.active, beam_angles(params)
    )
    return jnp.clip(hits, params.range_min, params.range_max), jnp.minimum(clearance, 1e3)


def lidar(pos: jnp.ndarray, yaw: jnp.ndarray, obstacles: Obstacles, params: EnvParams):
    """Beam distances (m), (num_beams,), for a UAV at ``pos`` (2,) with heading ``yaw``."""
    return sense(pos, yaw, obstacles, params)[0]
