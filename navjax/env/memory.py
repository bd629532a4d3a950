"""A map-like memory for ``state_space="memory"`` (ours): what the UAV has seen and
where it has been, in a grid that stays with the field and is read from the UAV.

The grid covers the field, ``memory_cells`` (static) cells a side, two channels:

- hits: a beam that ends before ``range_max`` marks the cell of its end with 1;
- visits: the UAV's own cell gains `VISIT_GAIN` a step, up to 1.

Every step both channels first fade by ``memory_decay`` (traced; moved obstacles leave
stale hits, and a fading trace says how long ago a place was visited). The policy
reads the grid around itself: `MEMORY_DIRECTIONS` directions over the full circle from
its heading, at each of `MEMORY_RADII`, the nearest cell of both channels; a point
outside the field reads as a hit (the edge ends an episode as an obstacle does). So the
observation turns and moves with the pose, and sees behind the UAV, where the LiDAR's
240 degrees do not reach. It adds `MEMORY_SIZE` (72) entries, each in [0, 1], after
the proposed state's 83.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

MEMORY_DIRECTIONS = 12
MEMORY_RADII = (1.5, 3.0, 5.0)
MEMORY_SIZE = 2 * MEMORY_DIRECTIONS * len(MEMORY_RADII)
VISIT_GAIN = 0.05  # a second in a cell at dt 0.1 s: half full


def _cells(points, params):
    """Integer cells (..., 2) of points (..., 2), and whether each lies in the field."""
    n = params.memory_cells
    h = params.field_half_size
    idx = jnp.floor((points + h) * (n / (2 * h))).astype(jnp.int32)
    inside = jnp.all((idx >= 0) & (idx < n), axis=-1)
    return jnp.clip(idx, 0, n - 1), inside


def _mark(grid, pos, yaw, beams, params):
    """``grid`` with this step's hits and visit added (no fading)."""
    ang = yaw + jnp.linspace(-params.fov / 2, params.fov / 2, params.num_beams)  # lidar's
    ends = pos + beams[:, None] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], axis=-1)
    idx, inside = _cells(ends, params)
    hit = inside & (beams < params.range_max - 1e-3)
    n = params.memory_cells
    # A beam that hit nothing, or ended outside the field, writes out of range: dropped.
    ix = jnp.where(hit, idx[:, 0], n)
    grid = grid.at[ix, idx[:, 1], 0].max(1.0, mode="drop")
    cell, _ = _cells(pos, params)
    visit = jnp.minimum(grid[cell[0], cell[1], 1] + VISIT_GAIN, 1.0)
    return grid.at[cell[0], cell[1], 1].set(visit)


def initial(pos, yaw, beams, params) -> jnp.ndarray:
    """An episode's first grid (n, n, 2): the first scan's hits and the start's visit."""
    n = params.memory_cells
    return _mark(jnp.zeros((n, n, 2), beams.dtype), pos, yaw, beams, params)


def update(grid, pos, yaw, beams, params) -> jnp.ndarray:
    """The grid after a step that ended at ``pos``, ``yaw`` with the scan ``beams``."""
    return _mark(grid * params.memory_decay, pos, yaw, beams, params)


def sample_offsets() -> jnp.ndarray:
    """The read points in the UAV's frame, (MEMORY_DIRECTIONS * len(MEMORY_RADII), 2)."""
    phi = jnp.arange(MEMORY_DIRECTIONS) * (2 * math.pi / MEMORY_DIRECTIONS)
    r = jnp.asarray(MEMORY_RADII)
    pts = r[None, :, None] * jnp.stack([jnp.cos(phi), jnp.sin(phi)], axis=-1)[:, None, :]
    return pts.reshape(-1, 2)


def read(grid, pos, yaw, params) -> jnp.ndarray:
    """What the policy sees, (MEMORY_SIZE,): hits then visits at each read point."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    off = sample_offsets()
    world = pos + jnp.stack([c * off[:, 0] - s * off[:, 1], s * off[:, 0] + c * off[:, 1]], -1)
    idx, inside = _cells(world, params)
    cells = grid[idx[:, 0], idx[:, 1]]
    hits = jnp.where(inside, cells[:, 0], 1.0)
    visits = jnp.where(inside, cells[:, 1], 0.0)
    return jnp.concatenate([hits, visits])
