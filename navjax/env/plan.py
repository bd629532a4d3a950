"""A way planned on what has been seen, for ``state_space="plan"`` (ours).

The UAV keeps a grid of the field, ``plan_cells`` (static) cells a side, two channels:

- seen: 1 where a beam has ended in the cell, 0 where a beam has passed through it
  since, and 0 where nothing has been seen (unknown counts as free: an optimistic
  map, so that the plan leads on towards what has not been seen yet);
- way: the length of the shortest way from the cell's centre to the goal that avoids
  the seen cells grown by ``plan_inflate`` (static) cells (so that the way keeps off
  what it passes), in steps to the 8 neighbours and the 8 knight's moves (a step may
  not cut the corner of a seen cell). With ``plan_inflate_cost`` > 0 (static) the
  grown ring is not closed but costs 1 + ``plan_inflate_cost`` times a step's length
  out of a cell in it: the way still keeps off what it passes where it can, and passes
  an opening narrower than the ring where it cannot.

Each step re-reads the scan in a window of ``plan_window`` (static) cells a side
around the UAV (a cell within the LiDAR's sector is seen where the beam nearest its
bearing ends in it, and free where that beam passes through it at least
`FREE_MARGIN` before its end), then runs ``plan_sweeps`` (static) Bellman sweeps of
the way, warm-started from the last step's. The first way is the straight-line
distance, a lower bound of every way; a sweep only raises a value towards its way
around what has been seen, or lowers it where a cell was seen free again (a mover
that passed on), so that a sweep a step keeps the way in step with the map while the
UAV moves a fifth of a cell.

With ``state_space="carrot"`` (ours) the policy reads the proposed state, its goal
moved onto the way: `carrot` walks `CARROT_STEPS` steps of `PLAN_RADIUS` down the way
from the UAV, so that a policy that flies to a goal among obstacles follows the plan
round walls and out of dead ends.

With ``state_space="plan"`` the policy reads how the way falls around it: in
`PLAN_DIRECTIONS` directions over the full circle from its heading, at `PLAN_RADIUS` m,
the way there less the least of them, over twice the radius and clipped to [0, 1] (0:
the way down; 1: a way at least twice the radius longer, or a seen cell on the segment
out to the point); then how far the way exceeds the straight line, over `DETOUR_SCALE`
m, in [0, 1]. It adds `PLAN_SIZE` (17) entries after the proposed state's 83. Nothing
privileged enters either: the grid is built from the LiDAR alone, the field's size and
the goal, which the proposed state already holds.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

# The plan's own fields of `EnvParams`: what a policy or the plan follower flies under.
PLAN_FIELDS = ("plan_cells", "plan_window", "plan_sweeps", "plan_inflate", "plan_inflate_cost")
PLAN_DIRECTIONS = 16
PLAN_RADIUS = 0.75  # m
DETOUR_SCALE = 10.0  # m
FREE_MARGIN = 1.0  # m: a cell this close before a beam's hit is not seen free
PLAN_SIZE = PLAN_DIRECTIONS + 1
CARROT_STEPS = 4  # steps of PLAN_RADIUS down the way to the carrot (3 m, inside the range)
_FAR = 1e4  # m: no way
_SIGHT_POINTS = 6  # along each read direction, out to PLAN_RADIUS


def _side(params) -> float:
    return 2 * params.field_half_size / params.plan_cells


def _centres(params) -> jnp.ndarray:
    """Cell centres along an axis, (n,)."""
    h, c = params.field_half_size, _side(params)
    return -h + c * (jnp.arange(params.plan_cells) + 0.5)


def window_needed(field_half_size: float, range_max: float, cells: int) -> int:
    """The least scan window (cells a side) that holds the LiDAR's range around the
    UAV's cell: what ``plan_window`` must be at least (or the whole grid)."""
    c = 2 * field_half_size / cells
    return min(cells, 2 * math.ceil(range_max / c) + 3)


def check_plan(p, scenario: str) -> None:
    """The plan's fields and those of the correction (``residual``, ``residual_near``,
    ``residual_near_speed``, ``residual_max``, ``residual_cost``); ValueError naming the
    first that is wrong."""
    for name, lo, hi in (("plan_cells", 2, 400), ("plan_sweeps", 1, 64),
                         ("plan_inflate", 0, 8), ("plan_inflate_cost", 0, 100),
                         ("residual", 0, 2),
                         ("residual_near", 0, 10), ("residual_max", 0, 2),
                         ("residual_cost", 0, 100)):  # fmt: skip
        if not lo <= getattr(p, name) <= hi:
            raise ValueError(f"{scenario}: {name}={getattr(p, name)} must be in [{lo}, {hi}]")
    if p.residual > 0 and p.state_space != "plan":
        raise ValueError(
            f"{scenario}: residual={p.residual} corrects the plan follower, which reads "
            f"state_space='plan', not {p.state_space!r}"
        )
    if p.residual_near_speed and p.residual_near <= 0:
        raise ValueError(
            f"{scenario}: residual_near_speed=True raises the speed's weight near obstacles: "
            f"it needs residual_near > 0, not {p.residual_near}"
        )
    if p.residual_near > 0 and not 0 < p.residual <= 1:
        raise ValueError(
            f"{scenario}: residual_near={p.residual_near} raises the weight of a correction "
            f"to 1: it needs 0 < residual <= 1, not {p.residual}"
        )
    if p.residual_max > 0 and not 0 < p.residual < p.residual_max:
        raise ValueError(
            f"{scenario}: residual_max={p.residual_max} raises the weight of a correction "
            f"with its size: it needs 0 < residual < residual_max, not {p.residual}"
        )
    if p.residual_cost > 0 and p.residual <= 0:
        raise ValueError(
            f"{scenario}: residual_cost={p.residual_cost} charges the policy's correction "
            f"to the plan follower: it needs residual > 0"
        )
    if p.residual_max > 0 and p.residual_near > 0:
        raise ValueError(
            f"{scenario}: residual_max={p.residual_max} and residual_near="
            f"{p.residual_near} both set the correction's weight: choose one"
        )
    need = window_needed(float(p.field_half_size), float(p.range_max), p.plan_cells)
    if p.state_space in ("plan", "carrot") and min(p.plan_window, p.plan_cells) < need:
        raise ValueError(
            f"{scenario}: plan_window={p.plan_window} must be at least {need} cells: the "
            f"LiDAR's {float(p.range_max)} m at plan_cells={p.plan_cells}"
        )


def _window(params) -> int:
    return min(params.plan_cells, params.plan_window)


def _scan(seen, pos, yaw, beams, params):
    """``seen`` (n, n), indexed [x, y], with this scan's hits and free cells written."""
    n, h, c, w = params.plan_cells, params.field_half_size, _side(params), _window(params)
    centre = jnp.floor((pos + h) / c).astype(jnp.int32)
    origin = jnp.clip(centre - w // 2, 0, n - w)
    block = jax.lax.dynamic_slice(seen, (origin[0], origin[1]), (w, w))
    ids = jnp.arange(w)
    vx = (-h + c * (origin[0] + ids + 0.5))[:, None] - pos[0]
    vy = (-h + c * (origin[1] + ids + 0.5))[None, :] - pos[1]
    r = jnp.sqrt(vx**2 + vy**2)
    cos, sin = jnp.cos(yaw), jnp.sin(yaw)
    bearing = jnp.arctan2(cos * vy - sin * vx, cos * vx + sin * vy)  # from the heading
    spacing = params.fov / (params.num_beams - 1)
    k = jnp.clip(jnp.round((bearing + params.fov / 2) / spacing), 0, params.num_beams - 1)
    within = jnp.abs(bearing) <= params.fov / 2 + spacing / 2
    b = beams[k.astype(jnp.int32)]
    ended = b < params.range_max - 1e-3
    # Free only where the beam passes within half a cell of the centre, and, for a beam
    # that hit something, `FREE_MARGIN` short of the hit: a beam that grazes a wall
    # passes close to the wall's cells just before it ends on it. A hit fills the arc
    # between beams, so that a wall seen far off has no holes.
    off_beam = r * jnp.abs(jnp.sin(bearing - (k * spacing - params.fov / 2)))
    free = within & (off_beam <= c / 2) & (r < b - jnp.where(ended, FREE_MARGIN, c / 2))
    hit = within & ended & (jnp.abs(r - b) <= c / 2)
    block = jnp.where(hit, 1.0, jnp.where(free, 0.0, block))
    return jax.lax.dynamic_update_slice(seen, block.astype(seen.dtype), (origin[0], origin[1]))


def _goal_cells(goal, params):
    """Cells whose centre lies within the goal radius and a cell, and their distance."""
    axis = _centres(params)
    to_goal = jnp.sqrt((axis[:, None] - goal[0]) ** 2 + (axis[None, :] - goal[1]) ** 2)
    return to_goal, to_goal <= params.goal_radius + _side(params)


# The steps of a sweep: the 8 neighbours and the 8 knight's moves (a way within 2.7% of
# the straight line in the open, against 8% with 8 neighbours), each with the cells it
# crosses, which must be open (no corner cut).
_MOVES = (
    [(dx, dy, ()) for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))]
    + [(dx, dy, ((dx, 0), (0, dy))) for dx in (-1, 1) for dy in (-1, 1)]
    + [(2 * sx, sy, ((sx, 0), (sx, sy))) for sx in (-1, 1) for sy in (-1, 1)]
    + [(sx, 2 * sy, ((0, sy), (sx, sy))) for sx in (-1, 1) for sy in (-1, 1)]
)


def _inflated(seen, k: int):
    """``seen`` (n, n) bool grown by ``k`` (static) cells, within a disc."""
    if k <= 0:
        return seen
    n = seen.shape[0]
    p = jnp.pad(seen, k, constant_values=False)
    out = seen
    for dx in range(-k, k + 1):
        for dy in range(-k, k + 1):
            if (dx or dy) and dx * dx + dy * dy <= k * k + k:
                out = out | p[k + dx : k + dx + n, k + dy : k + dy + n]
    return out


def _sweeps(way, seen, goal, params):
    """``plan_sweeps`` Bellman sweeps of the way around the seen cells."""
    n, c = params.plan_cells, _side(params)
    to_goal, at_goal = _goal_cells(goal, params)
    grown = _inflated(seen > 0.5, params.plan_inflate)
    if params.plan_inflate_cost > 0:  # the ring costs more; only the seen cells close
        step = c * (1.0 + params.plan_inflate_cost * (grown & (seen <= 0.5)))
        blocked = (seen > 0.5) & ~at_goal
    else:
        step, blocked = c, grown & ~at_goal
    base = jnp.where(at_goal, to_goal, _FAR)
    open_ = jnp.pad(~blocked, 2, constant_values=False)

    def shift(a, dx, dy):  # a[x + dx, y + dy] of an array padded by 2
        return a[2 + dx : 2 + dx + n, 2 + dy : 2 + dy + n]

    passable = {}
    for dx, dy, crossed in _MOVES:
        ok = None
        for cx, cy in crossed:
            o = shift(open_, cx, cy)
            ok = o if ok is None else ok & o
        passable[dx, dy] = ok

    def sweep(_, d):
        p = jnp.pad(d, 2, constant_values=_FAR)
        best = base
        for dx, dy, _crossed in _MOVES:
            there = shift(p, dx, dy)
            if passable[dx, dy] is not None:
                there = jnp.where(passable[dx, dy], there, _FAR)
            best = jnp.minimum(best, there + step * math.hypot(dx, dy))
        return jnp.minimum(jnp.where(blocked, _FAR, best), _FAR)

    return jax.lax.fori_loop(0, params.plan_sweeps, sweep, way, unroll=True)


def initial(pos, yaw, goal, beams, params) -> jnp.ndarray:
    """An episode's first grid (n, n, 2): the first scan, and the way after the sweeps
    from the straight-line distance."""
    n = params.plan_cells
    seen = _scan(jnp.zeros((n, n), beams.dtype), pos, yaw, beams, params)
    to_goal, _ = _goal_cells(goal, params)
    way = _sweeps(to_goal.astype(beams.dtype), seen, goal, params)
    return jnp.stack([seen, way], axis=-1)


def update(grid, pos, yaw, goal, beams, params) -> jnp.ndarray:
    """The grid after a step that ended at ``pos``, ``yaw`` with the scan ``beams``."""
    seen = _scan(grid[..., 0], pos, yaw, beams, params)
    return jnp.stack([seen, _sweeps(grid[..., 1], seen, goal, params)], axis=-1)


def _at(way, points, params):
    """The way at ``points`` (..., 2), bilinear between the centres of the cells around
    them that are not seen (weights renormalised); `_FAR` outside the field or where
    all four are seen."""
    n, h, c = params.plan_cells, params.field_half_size, _side(params)
    u = (points + h) / c - 0.5
    i = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, n - 2)
    f = jnp.clip(u - i, 0.0, 1.0)
    x0, y0 = i[..., 0], i[..., 1]
    fx, fy = f[..., 0], f[..., 1]
    corners = jnp.stack(
        [way[x0, y0], way[x0 + 1, y0], way[x0, y0 + 1], way[x0 + 1, y0 + 1]], axis=-1
    )
    weights = jnp.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=-1)
    weights = jnp.where(corners < _FAR / 2, weights, 0.0)  # seen cells do not count
    total = jnp.sum(weights, axis=-1)
    v = jnp.sum(weights * corners, axis=-1) / jnp.maximum(total, 1e-6)
    inside = jnp.all(jnp.abs(points) < h, axis=-1) & (total > 0)
    return jnp.where(inside, v, _FAR)


def _crosses_seen(seen, pos, directions, params):
    """(PLAN_DIRECTIONS,) whether the segment from ``pos`` out to `PLAN_RADIUS` along
    each direction (angles, rad) passes a seen cell, checked at `_SIGHT_POINTS` points
    (every half cell of the default grid)."""
    n, h, c = params.plan_cells, params.field_half_size, _side(params)
    t = PLAN_RADIUS * (jnp.arange(1, _SIGHT_POINTS + 1) / _SIGHT_POINTS)
    unit = jnp.stack([jnp.cos(directions), jnp.sin(directions)], axis=-1)
    points = pos + t[None, :, None] * unit[:, None, :]
    idx = jnp.clip(jnp.floor((points + h) / c).astype(jnp.int32), 0, n - 1)
    return jnp.any(seen[idx[..., 0], idx[..., 1]] > 0.5, axis=-1)


def read(grid, pos, yaw, goal, params) -> jnp.ndarray:
    """What the policy sees, (PLAN_SIZE,): the way's rise in each direction, then the
    detour. A direction whose segment out to the read point crosses a seen cell reads 1:
    the way beyond a wall is not the way from here."""
    phi = yaw + jnp.arange(PLAN_DIRECTIONS) * (2 * math.pi / PLAN_DIRECTIONS)
    points = pos + PLAN_RADIUS * jnp.stack([jnp.cos(phi), jnp.sin(phi)], axis=-1)
    ways = _at(grid[..., 1], points, params)
    ways = jnp.where(_crosses_seen(grid[..., 0], pos, phi, params), _FAR, ways)
    least = jnp.min(ways)
    rise = jnp.where(ways < _FAR / 2, jnp.clip((ways - least) / (2 * PLAN_RADIUS), 0, 1), 1.0)
    straight = jnp.linalg.norm(goal - pos)
    detour = jnp.clip((least + PLAN_RADIUS - straight) / DETOUR_SCALE, 0.0, 1.0)
    return jnp.concatenate([rise, detour[None]])


def carrot(grid, pos, goal, params) -> jnp.ndarray:
    """The point (2,) that ``state_space="carrot"`` reads as its goal: from ``pos``,
    `CARROT_STEPS` steps of `PLAN_RADIUS`, each to the read point of least way whose
    segment crosses no seen cell. The walk ends at the goal once within a step of it,
    and stays where the way no longer falls (the plan not yet settled, or every read
    point seen); the goal itself where the walk cannot leave ``pos``."""
    phi = jnp.arange(PLAN_DIRECTIONS) * (2 * math.pi / PLAN_DIRECTIONS)
    offsets = PLAN_RADIUS * jnp.stack([jnp.cos(phi), jnp.sin(phi)], axis=-1)
    p, last, stopped = pos, jnp.asarray(_FAR, pos.dtype), jnp.zeros((), bool)
    for _ in range(CARROT_STEPS):
        ways = _at(grid[..., 1], p + offsets, params)
        ways = jnp.where(_crosses_seen(grid[..., 0], p, phi, params), _FAR, ways)
        k = jnp.argmin(ways)
        near = jnp.linalg.norm(goal - p) <= PLAN_RADIUS
        stuck = (ways[k] >= jnp.minimum(last, _FAR / 2)) & ~near
        p = jnp.where(stopped | stuck, p, jnp.where(near, goal, p + offsets[k]))
        stopped = stopped | near | stuck
        last = ways[k]
    return jnp.where(jnp.all(p == pos), goal, p)
