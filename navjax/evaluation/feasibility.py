"""Feasibility: whether any flight from an episode's start can reach its goal at all,
and how short the shortest one is (static fields).

A flight succeeds when the UAV's centre comes within ``goal_radius`` of the goal while
its clearance (the exact distance to the nearest obstacle surface) stays at least
``collision_clearance`` and it stays inside the field (SPEC 2). Whether such a path
exists is decided on a grid of cells of side ``h`` over the field, from the exact
clearance at each cell's centre (`navjax.env.geometry.clearance`, computed in JAX):

- clearance is 1-Lipschitz, so every point of a cell is within ``h / sqrt(2)`` of its
  centre. A cell whose centre has clearance at least ``c - h / sqrt(2)`` may hold a
  point of a feasible path; a path that exists passes through 8-connected such cells.
  So a start and a goal disconnected among them have **no** path: ``possible`` is an
  upper bound on the success rate of any policy.
- a chain of 8-connected centres of clearance at least ``c + h / sqrt(2)`` is itself a
  path that keeps the clearance (every point of a segment between neighbouring centres
  lies within ``h / sqrt(2)`` of one of them): ``certain`` says a path exists.
- ``shortest`` is the length of the shortest 8-connected path among the ``possible``
  cells, from the start to the first cell within ``goal_radius`` of the goal, plus the
  exact first segment: an estimate of the shortest path's length, within the grid's
  resolution and at most 8.3% longer than the shortest path through those cells.
- `in_time`: a flight covers at most ``max_speed * dt * max_steps`` m before its
  timeout (25 m in the paper's settings). An episode whose ``shortest`` is more than
  `GRID_EXCESS` times that cannot succeed in time, however it flies; ``possible`` and
  not that is the tighter upper bound on Rs.

Fields with moving obstacles get no exact bound (a space-time search at the UAV's
speed limit would give one); their episodes are marked ``static == False``. With
``movers="drop"`` their static part is searched instead (the field without its
moving obstacles): a path there is needed for any flight, so that too bounds the
success rate from above, if loosely. With ``movers="skip"`` (the default) they are
left out.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from navjax.env import EnvParams
from navjax.env.geometry import Scene, clearance

RESOLUTION = 0.05  # m: 400 x 400 cells over the paper's 20 m field
# An 8-connected grid path is at most this much longer than the shortest path through
# the same cells (1 / cos 22.5 degrees).
GRID_EXCESS = 1.0 / math.cos(math.pi / 8)


@dataclasses.dataclass
class Feasibility:
    """Per episode (E,): ``static`` (no moving obstacle: the bound applies),
    ``possible`` (a path may exist; False is a proof that none does), ``certain`` (a
    path exists), ``shortest`` (m, the estimate above; NaN where not possible or not
    static) and ``straight`` (m, the start's distance to the goal disc)."""

    static: np.ndarray
    possible: np.ndarray
    certain: np.ndarray
    shortest: np.ndarray
    straight: np.ndarray
    resolution: float

    def in_time(self, params: EnvParams) -> np.ndarray:
        """(E,) whether a path may exist that a flight can cover before its timeout."""
        return in_time(self.possible, self.shortest, params)

    def summary(self) -> dict:
        """Fractions over the static episodes, and the mean ratio of the shortest path
        to the straight line."""
        s = self.static
        n = int(s.sum())
        ratio = self.shortest[s & self.possible] / np.maximum(
            self.straight[s & self.possible], 1e-9
        )
        return {
            "episodes": int(s.size),
            "static": n,
            "possible": float(self.possible[s].mean()) if n else None,
            "certain": float(self.certain[s].mean()) if n else None,
            "shortest_over_straight": float(np.mean(ratio)) if ratio.size else None,
            "resolution_m": self.resolution,
            # With movers="drop": the static part's bound over the moving episodes.
            "possible_static_part": float(self.possible[~s].mean()) if n < s.size else None,
        }


def in_time(possible: np.ndarray, shortest: np.ndarray, params: EnvParams) -> np.ndarray:
    """(E,) ``possible`` and a ``shortest`` (NaN: not searched) no more than
    `GRID_EXCESS` times what a flight covers before its timeout."""
    reach = float(params.max_speed) * float(params.dt) * int(params.max_steps)
    return np.asarray(possible) & ~(np.asarray(shortest) > GRID_EXCESS * reach)


def cell_centres(field_half_size: float, h: float) -> np.ndarray:
    """The grid's cell centres along one axis (the field is [-H, H])."""
    n = int(math.ceil(2 * field_half_size / h))
    return (-field_half_size + h * (np.arange(n) + 0.5)).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _clearance_program(n: int):
    """Clearance at every cell centre of an n x n grid, one episode's obstacles."""

    def grid(axis, obstacles):
        def row(y):
            points = jnp.stack([axis, jnp.full_like(axis, y)], -1)
            return jax.vmap(lambda p: clearance(p, obstacles))(points)

        return jax.lax.map(row, axis)  # (y, x)

    return jax.jit(grid)


def clearance_grid(obstacles, field_half_size: float, h: float) -> np.ndarray:
    """The exact clearance (m) at each cell centre, indexed [y, x]."""
    axis = cell_centres(field_half_size, h)
    return np.asarray(_clearance_program(axis.size)(jnp.asarray(axis), obstacles))


def _cell(point, field_half_size: float, h: float, n: int) -> tuple[int, int]:
    x, y = (np.clip(((np.asarray(point) + field_half_size) / h).astype(int), 0, n - 1)).tolist()
    return y, x


def _connected(free: np.ndarray, start: tuple[int, int], goal: np.ndarray) -> bool:
    """Whether ``start`` reaches any ``goal`` cell through 8-connected ``free`` cells."""
    from scipy import ndimage

    if not free[start]:
        return False
    labels, _ = ndimage.label(free, structure=np.ones((3, 3), bool))
    return bool(np.any(labels[goal & free] == labels[start]))


def _shortest(free: np.ndarray, start: tuple[int, int], goal: np.ndarray, h: float) -> float:
    """Length of the shortest 8-connected path over ``free`` from ``start`` to a
    ``goal`` cell (m), or inf."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    n_y, n_x = free.shape
    index = np.arange(free.size).reshape(free.shape)
    ys, xs = np.nonzero(free)
    rows, cols, weights = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        y2, x2 = ys + dy, xs + dx
        ok = (y2 >= 0) & (y2 < n_y) & (x2 >= 0) & (x2 < n_x)
        ok[ok] &= free[y2[ok], x2[ok]]
        a, b = index[ys[ok], xs[ok]], index[y2[ok], x2[ok]]
        rows += [a, b]
        cols += [b, a]
        weights.append(np.full(2 * a.size, h * math.hypot(dx, dy)))
    graph = coo_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(free.size, free.size),
    ).tocsr()
    dist = dijkstra(graph, indices=index[start], min_only=True)
    reached = dist.reshape(free.shape)[goal & free]
    return float(reached.min()) if reached.size else math.inf


def episode(scene: Scene, params: EnvParams, h: float = RESOLUTION, lengths: bool = True):
    """(possible, certain, shortest) of one episode of a static field (see above)."""
    H = float(params.field_half_size)
    c, r = float(params.collision_clearance), float(params.goal_radius)
    grid = clearance_grid(scene.obstacles, H, h)
    axis = cell_centres(H, h)
    n = axis.size
    half_diagonal = h / math.sqrt(2)
    to_goal = np.hypot(axis[None, :] - float(scene.goal[0]), axis[:, None] - float(scene.goal[1]))
    start = _cell(scene.start, H, h, n)
    possible = _connected(grid >= c - half_diagonal, start, to_goal <= r + half_diagonal)
    certain = possible and _connected(
        grid >= c + half_diagonal, start, to_goal <= r - half_diagonal
    )
    shortest = math.nan
    if possible and lengths:
        centre = np.array([axis[start[1]], axis[start[0]]])
        first = float(np.hypot(*(centre - np.asarray(scene.start))))
        free = grid >= c - half_diagonal
        shortest = first + _shortest(free, start, to_goal <= r + half_diagonal, h)
    return possible, certain, shortest


def feasibility(
    scenes: Scene,
    params: EnvParams,
    h: float = RESOLUTION,
    lengths: bool = True,
    say=None,
    movers: str = "skip",
) -> Feasibility:
    """`Feasibility` of a batch of episodes (a suite's ``scenes``, or a drawn batch)
    under ``params`` (the field, the clearance, the goal radius); ``movers``: "skip"
    the episodes with moving obstacles or search their static part ("drop")."""
    if h <= 0 or h > float(params.collision_clearance):
        raise ValueError(f"resolution h={h} must be in (0, collision_clearance]")
    if movers not in ("skip", "drop"):
        raise ValueError(f"movers={movers!r} must be 'skip' or 'drop'")
    scenes = jax.tree.map(np.asarray, scenes)
    e = int(scenes.heading.shape[0])
    ob = scenes.obstacles
    movers_of = (np.abs(ob.velocity) > 0).any(-1) & ob.active
    moving = np.any(movers_of, axis=1)
    out = {k: np.zeros(e, bool) for k in ("possible", "certain")}
    shortest = np.full(e, np.nan)
    for i in range(e):
        if moving[i] and movers == "skip":
            continue
        one = jax.tree.map(lambda x, i=i: x[i], scenes)
        if moving[i]:
            still = one.obstacles.replace(active=one.obstacles.active & ~movers_of[i])
            one = one.replace(obstacles=still)
        out["possible"][i], out["certain"][i], shortest[i] = episode(one, params, h, lengths)
        if say is not None and (i + 1) % 100 == 0:
            say(f"{i + 1}/{e} episodes")
    straight = np.maximum(
        np.hypot(*(scenes.goal - scenes.start).T) - float(params.goal_radius), 0.0
    )
    return Feasibility(~moving, out["possible"], out["certain"], shortest, straight, h)
