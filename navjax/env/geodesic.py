"""The geodesic distance to the goal (ours): a privileged training signal.

With ``reward_distance="geodesic"`` the distance reward r_dis = eps1 (d_prev - d) reads
the length of the shortest collision-free way to the goal around the static
obstacles instead of the straight-line distance, so that a detour towards a wall's
opening is progress, not a loss (potential-based: the episode's sum is unchanged, the
order in which it is paid is not). It is computed once per episode, never enters the
observation, and success and collision stay as they are.

How. A grid of ``geodesic_cells`` cells a side over the field; a cell is free when the exact
clearance at its centre (`navjax.env.geometry.clearance`, the static obstacles only:
movers would make the field stale) is at least the collision clearance. From the cells
within the goal radius, 8-connected relaxation (a Bellman-Ford sweep of the whole grid
per iteration, in a `lax.while_loop` until nothing changes) gives each free cell its
distance. With ``geodesic_margin`` > 0 a step between two cells costs its length times
the mean of their weights, 1 + geodesic_margin_cost * (how far into the margin beyond
the collision clearance a cell lies, 0 to 1): the way then keeps to the middle of an
opening, and still passes one narrower than the margin, at a price.

At a position, the distance is the least over the 3 x 3 cells around it of
their distance plus the straight line to their centre; where none is reachable, the
straight-line distance to the goal.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from navjax.env.geometry import Obstacles, clearance

_FAR = 1e4  # m: unreachable


def cell(params) -> jnp.ndarray:
    """A cell's side, m."""
    return 2 * params.field_half_size / params.geodesic_cells


def _axis(params) -> jnp.ndarray:
    h = params.field_half_size
    return -h + cell(params) * (jnp.arange(params.geodesic_cells) + 0.5)


def distance_field(obstacles: Obstacles, goal: jnp.ndarray, params) -> jnp.ndarray:
    """The distance (m) from each cell's centre to the goal, (n, n) indexed [y, x];
    `_FAR` where no free path leads."""
    axis = _axis(params)
    still = obstacles.replace(active=obstacles.active & jnp.all(obstacles.velocity == 0, axis=-1))
    xs, ys = jnp.meshgrid(axis, axis)
    points = jnp.stack([xs.ravel(), ys.ravel()], -1)
    gap = jax.vmap(lambda p: clearance(p, still))(points).reshape(xs.shape)
    free = gap >= params.collision_clearance
    to_goal = jnp.sqrt((xs - goal[0]) ** 2 + (ys - goal[1]) ** 2)
    side = cell(params)
    start = jnp.where(to_goal <= params.goal_radius + side, to_goal, _FAR)
    start = jnp.where(free | (to_goal <= params.goal_radius), start, _FAR)
    step, diag = side, side * math.sqrt(2.0)
    margin = params.geodesic_margin
    if margin > 0:  # static: a plain field compiles as before
        into = jnp.clip((params.collision_clearance + margin - gap) / margin, 0.0, 1.0)
        weight = jnp.pad(1.0 + params.geodesic_margin_cost * into, 1, constant_values=1.0)

    def relax(carry):
        d, _, i = carry
        p = jnp.pad(d, 1, constant_values=_FAR)
        n = d.shape[0]
        best = d
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dy or dx:
                    shifted = p[1 + dy : 1 + dy + n, 1 + dx : 1 + dx + n]
                    length = diag if dy and dx else step
                    if margin > 0:
                        near = weight[1 + dy : 1 + dy + n, 1 + dx : 1 + dx + n]
                        length = length * 0.5 * (weight[1:-1, 1:-1] + near)
                    best = jnp.minimum(best, shifted + length)
        best = jnp.where(free, best, d)
        return best, jnp.any(best < d), i + 1

    limit = 4 * params.geodesic_cells
    d, _, _ = jax.lax.while_loop(
        lambda c: c[1] & (c[2] < limit), relax, (start, jnp.array(True), jnp.array(0))
    )
    return jnp.minimum(d, _FAR)


def distance(field: jnp.ndarray, pos: jnp.ndarray, goal: jnp.ndarray, params) -> jnp.ndarray:
    """The geodesic distance (m) at ``pos`` from its cell's neighbourhood; the
    straight-line distance where the field holds no way."""
    h, c = params.field_half_size, cell(params)
    n = field.shape[0]
    i = jnp.clip(jnp.floor((pos + h) / c).astype(jnp.int32), 0, n - 1)  # (x, y)
    block = jax.lax.dynamic_slice(jnp.pad(field, 1, constant_values=_FAR), (i[1], i[0]), (3, 3))
    offs = jnp.arange(-1, 2)
    cx = -h + c * (i[0] + offs + 0.5)
    cy = -h + c * (i[1] + offs + 0.5)
    line = jnp.sqrt((cx[None, :] - pos[0]) ** 2 + (cy[:, None] - pos[1]) ** 2)
    best = jnp.min(block + line)
    straight = jnp.linalg.norm(goal - pos)
    return jnp.where(best < _FAR / 2, best, straight)
