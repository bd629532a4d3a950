"""Structured layouts (ours): walls, rows of shelves, corridors, rooms and cups, drawn
in JAX per episode and laid over the clutter of any scenario.

A layout is up to `LAYOUT_SLOTS` rectangles in box slots of their own, after the
clutter's (`EnvParams.layout_slots`). It is drawn in the episode's *path frame*: the
origin midway between the start and the goal, ``u`` the unit vector from the start
to the goal, ``v`` it turned by +90 degrees, ``D`` their distance. The family's
numbers (all `EnvParams` fields, traced, so that families of one mix share a program):

wall      one wall across the path at u = layout_offset, as long as the field, with
          one opening of layout_opening m whose centre is uniform in v within
          +-layout_spread.
shelves   layout_count (1-4) such walls, layout_spacing m apart, centred on
          layout_offset, each with its own opening.
corridor  two walls along the path, layout_spacing m apart (inner), as long as the
          field, and layout_count (1-6) boxes jutting in from alternate sides (the
          first side random), evenly spaced between 2 m after the start and 2 m before
          the goal with a jitter, each leaving a gap of layout_opening m.
rooms     a square room of layout_spacing m (inner side) around the goal, and with
          layout_count = 2 one around the start too; each with one door of
          layout_opening m in a side drawn uniformly, at an offset uniform within half
          the room.
cup       a U of inner width layout_spacing m and depth layout_depth m with its mouth
          towards the start (open away from the goal), the mouth's centre at u =
          layout_offset and v uniform within +-layout_spread. A deep, narrow cup is a
          dead end.

Every layout turns about its anchor (the wall or cup's centre, the corridor's
middle, each room's centre) by an angle uniform in +-layout_tilt. Walls are
2 * layout_thickness m thick. Each opening, door and gap is a keep-out: no clutter
surface comes within layout_opening / 2 of its centre, so clutter cannot close it.
`check_layout` refuses numbers that admit no path, in one line naming the field.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

LAYOUTS = ("none", "wall", "shelves", "corridor", "rooms", "cup")
LAYOUT_SLOTS = 10  # the most rectangles of any layout (two rooms of five)
KEEP_OUTS = 6  # the most openings, doors and gaps of any layout
_COUNT_RANGE = {"shelves": (1, 4), "corridor": (1, 6), "rooms": (1, 2)}
_JUT_ROOM = 2.0  # m kept free of juts after the start and before the goal


@struct.dataclass
class Layout:
    """One episode's layout in world coordinates: rectangles (S = `LAYOUT_SLOTS`) with
    centre (S, 2), half_length (S,) along their axis, half_width (S,) across it,
    angle (S,) and active (S,); keep-out centres (K = `KEEP_OUTS`, 2) and their mask."""

    center: jnp.ndarray
    half_length: jnp.ndarray
    half_width: jnp.ndarray
    angle: jnp.ndarray
    active: jnp.ndarray
    keep_out: jnp.ndarray
    keep_out_active: jnp.ndarray


# In a builder's frame the rectangles are six arrays of one length, (a, b, half_u,
# half_v, angle, on), and the keep-outs three, (a, b, on); a and b are coordinates along
# u and v. Each builder works on whole arrays: built a rectangle at a time, the draw
# was thousands of scalar operations (seconds of compiling in every program that resets
# a layout scene).


def _rot(a, b, angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    return a * c - b * s, a * s + b * c


def _columns(n, *cols):
    """Columns of n rectangles (or keep-outs), each broadcast to (n,)."""
    return tuple(jnp.broadcast_to(jnp.asarray(c), (n,)) for c in cols)


def _join(*parts):
    """Rectangles (or keep-outs) of several builders, one after another."""
    return tuple(jnp.concatenate(cols) for cols in zip(*parts, strict=True))


def _placed(rects, keeps, anchor, angle):
    """Rectangles and keep-outs of a builder's frame, turned by ``angle`` about its
    origin and moved to ``anchor`` (a, b) of the path frame."""
    a, b, hu, hv, ang, on = rects
    x, y = _rot(a, b, angle)
    out = (x + anchor[0], y + anchor[1], hu, hv, ang + angle, on)
    if keeps is None:
        return out, None
    ka, kb, kon = keeps
    kx, ky = _rot(ka, kb, angle)
    return out, (kx + anchor[0], ky + anchor[1], kon)


def _row(c, o, w, t, far, on):
    """Walls across u = c, from v = -far to far, each with an opening of w centred at
    v = o: two rectangles each (left then right, row by row) and the openings'
    keep-outs."""
    lo, hi = o - w / 2, o + w / 2
    n = jnp.shape(c)[0]
    left = _columns(n, c, (lo - far) / 2, t, (lo + far) / 2, 0.0, on)
    right = _columns(n, c, (hi + far) / 2, t, (far - hi) / 2, 0.0, on)
    pairs = zip(left, right, strict=True)
    rects = tuple(jnp.stack(pair, axis=1).reshape(2 * n) for pair in pairs)
    return rects, _columns(n, c, o, on)


def _walls(key, p, far):
    """wall and shelves: rows of walls across u, each with one opening."""
    n = jnp.where(p.layout == LAYOUTS.index("wall"), 1, jnp.clip(p.layout_count, 1, 4))
    openings = jax.random.uniform(key, (4,), minval=-1.0, maxval=1.0) * p.layout_spread
    k = jnp.arange(4)
    c = (k - (n - 1) / 2) * p.layout_spacing
    return _row(c, openings, p.layout_opening, p.layout_thickness, far, k < n)


def _corridor(key, p, far, length):
    """corridor: two walls along u and juts from alternate sides, centred at 0."""
    k_side, k_jit = jax.random.split(key)
    t, half = p.layout_thickness, p.layout_spacing / 2
    sides = _columns(2, 0.0, jnp.array([-1.0, 1.0]) * (half + t), far, t, 0.0, True)
    n = jnp.clip(p.layout_count, 1, 6)
    span = jnp.maximum(length - 2 * _JUT_ROOM, 0.0)
    step = span / n
    jitter = 0.25 * jnp.minimum(step, 2.0) * jax.random.uniform(k_jit, (6,), minval=-1, maxval=1)
    first = jnp.where(jax.random.bernoulli(k_side), 1.0, -1.0)
    depth = p.layout_spacing - p.layout_opening
    j = jnp.arange(6)
    a = -span / 2 + (j + 0.5) * step + jitter
    side = first * jnp.array([1.0, -1.0] * 3)
    juts = _columns(6, a, side * (half - depth / 2), t, depth / 2, 0.0, j < n)
    return _join(sides, juts), _columns(6, a, -side * (half - p.layout_opening / 2), j < n)


def _room(key, p, on):
    """A room of inner side layout_spacing centred at 0 with one door in a side drawn
    uniformly: the door wall's two pieces and three whole walls."""
    k_side, k_at = jax.random.split(key)
    t, r, w = p.layout_thickness, p.layout_spacing / 2, p.layout_opening
    side = jax.random.randint(k_side, (), 0, 4).astype(jnp.float32) * (jnp.pi / 2)
    at = jax.random.uniform(k_at, minval=-1.0, maxval=1.0) * jnp.maximum(r - w / 2, 0.0) / 2
    pieces, hole = _row(jnp.reshape(r + t, (1,)), at, w, t, r + 2 * t, on)
    whole = _columns(3, r + t, 0.0, t, r + 2 * t, 0.0, on)
    turns = jnp.asarray([0.0, 0.0] + [q * jnp.pi / 2 for q in (1, 2, 3)], jnp.float32)
    rects = _join(pieces, whole)
    rects, _ = _placed(rects, None, (0.0, 0.0), side + turns)
    ka, kb = _rot(hole[0], hole[1], side)  # the door turns with its wall
    return rects, (ka, kb, hole[2])


def _cup(p):
    """cup: a U with its mouth's centre at 0, open towards -u."""
    t, half, d = p.layout_thickness, p.layout_spacing / 2, p.layout_depth
    arms = _columns(2, d / 2 + t, jnp.array([-1.0, 1.0]) * (half + t), d / 2 + t, t, 0.0, True)
    return _join(arms, _columns(1, d + t, 0.0, t, half + 2 * t, 0.0, True)), None


def _padded(rects, keeps, dtype):
    """Builder arrays padded to the slot counts (path frame), the masks boolean."""

    def pad(cols, width):
        *vals, on = cols
        gap = width - on.shape[0]
        vals = [jnp.pad(jnp.asarray(v, dtype), (0, gap)) for v in vals]
        return [*vals, jnp.pad(jnp.asarray(on, bool), (0, gap))]

    empty = (jnp.zeros(0, dtype),) * 2 + (jnp.zeros(0, bool),)
    return pad(rects, LAYOUT_SLOTS), pad(empty if keeps is None else keeps, KEEP_OUTS)


def draw(key: jax.Array, params, start: jnp.ndarray, goal: jnp.ndarray) -> Layout:
    """The layout of one episode (`Layout`), every slot inactive for layout "none"."""
    k_open, k_tilt, k_side, k_rooms = jax.random.split(key, 4)
    dtype = jnp.asarray(start).dtype
    p = params
    rel = goal - start
    length = jnp.sqrt(rel[0] ** 2 + rel[1] ** 2)
    heading = jnp.arctan2(rel[1], rel[0])
    far = 2.0 * math.sqrt(2.0) * p.field_half_size  # a wall leaves the field at any angle
    turns = p.layout_tilt * jax.random.uniform(k_tilt, (3,), minval=-1.0, maxval=1.0)
    side = jax.random.uniform(k_side, minval=-1.0, maxval=1.0) * p.layout_spread
    k_goal, k_start = jax.random.split(k_rooms)
    goal_room = _placed(*_room(k_goal, p, True), (length / 2, 0.0), turns[1])
    start_room = _placed(*_room(k_start, p, p.layout_count >= 2), (-length / 2, 0.0), turns[2])
    families = {
        "wall": _placed(*_walls(k_open, p, far), (p.layout_offset, 0.0), turns[0]),
        "corridor": _placed(*_corridor(k_open, p, far, length), (0.0, 0.0), turns[0]),
        "rooms": (_join(goal_room[0], start_room[0]), _join(goal_room[1], start_room[1])),
        "cup": _placed(*_cup(p), (p.layout_offset, side), turns[0]),
    }
    which = jnp.asarray(p.layout)
    picked = _padded(_columns(0, *[0.0] * 5, False), None, dtype)
    for name, (rects, keeps) in families.items():
        arrays = _padded(rects, keeps, dtype)
        chosen = which == LAYOUTS.index(name)
        if name == "wall":  # shelves are walls in rows: one builder serves both
            chosen |= which == LAYOUTS.index("shelves")
        picked = jax.tree.map(lambda x, y, c=chosen: jnp.where(c, y, x), picked, arrays)
    (a, b, hu, hv, ang, on), (ka, kb, kon) = picked
    x, y = _rot(a, b, heading)
    kx, ky = _rot(ka, kb, heading)
    mid = (start + goal) / 2
    return Layout(
        center=(mid + jnp.stack([x, y], -1)).astype(dtype),
        half_length=hu,
        half_width=hv,
        angle=(ang + heading).astype(dtype),
        active=on & (which > 0),
        keep_out=(mid + jnp.stack([kx, ky], -1)).astype(dtype),
        keep_out_active=kon & (which > 0),
    )


def keep_outs(params) -> int:
    """How many keep-outs (openings, doors, gaps) the params' layout has at most."""
    name = LAYOUTS[int(params.layout)]
    count = int(params.layout_count)
    return {"none": 0, "wall": 1, "shelves": count, "corridor": count, "rooms": count, "cup": 0}[
        name
    ]


def layout_index(value, where: str) -> int:
    """A layout given by name or index, as its index; ValueError naming the choices."""
    if isinstance(value, str) and value in LAYOUTS:
        return LAYOUTS.index(value)
    if not isinstance(value, bool) and isinstance(value, (int, np.integer)):
        if 0 <= int(value) < len(LAYOUTS):
            return int(value)
    raise ValueError(f"{where}: layout={value!r} must be one of {LAYOUTS}")


def check_layout(p, scenario: str) -> None:
    """Refuse layout numbers that admit no path or break the start's and goal's
    clearances; ValueError naming the field. Bounds hold for every draw: each is
    taken at the worst tilt, offset and spread."""
    name = LAYOUTS[int(p.layout)]
    where = f"{scenario}: layout {name!r}"
    t, w, cc = float(p.layout_thickness), float(p.layout_opening), float(p.collision_clearance)
    tilt = float(p.layout_tilt)
    if t <= 0:
        raise ValueError(f"{where}: layout_thickness={t} must be > 0")
    if not 0 <= tilt < math.pi / 2:
        raise ValueError(f"{where}: layout_tilt={tilt} must be in [0, pi/2)")
    if float(p.layout_spread) < 0:
        raise ValueError(f"{where}: layout_spread={float(p.layout_spread)} must be >= 0")
    if name in _COUNT_RANGE:
        lo, hi = _COUNT_RANGE[name]
        if not lo <= int(p.layout_count) <= hi:
            raise ValueError(f"{where}: layout_count={int(p.layout_count)} must be in [{lo}, {hi}]")
    if name != "cup" and w <= 2 * cc:
        raise ValueError(
            f"{where}: layout_opening={w} must exceed twice the collision clearance ({2 * cc:g} m)"
        )
    start = np.asarray(p.start, np.float64)
    for goal in np.asarray(p.goals, np.float64).reshape(-1, 2):
        _check_path(p, name, where, start, goal)


def _check_path(p, name, where, start, goal) -> None:
    """`check_layout` for one start-goal pair."""
    t, w, cc = float(p.layout_thickness), float(p.layout_opening), float(p.collision_clearance)
    tilt, spacing = float(p.layout_tilt), float(p.layout_spacing)
    half = float(np.linalg.norm(goal - start)) / 2
    near = {"start": float(p.start_clearance), "goal": float(p.goal_clearance)}
    offset = float(p.layout_offset)
    if name in ("wall", "shelves"):
        n = 1 if name == "wall" else int(p.layout_count)
        if n > 1 and spacing - 2 * t <= 2 * cc:
            raise ValueError(
                f"{where}: layout_spacing={spacing} leaves no room between the rows "
                f"(needs more than {2 * t + 2 * cc:g} m)"
            )
        rows = (n - 1) / 2 * spacing + t
        for end, sign in (("start", -1.0), ("goal", 1.0)):
            gap = (half - sign * offset) * math.cos(tilt) - rows
            if gap < near[end]:
                raise ValueError(
                    f"{where}: the rows reach {gap:.2f} m from the {end} "
                    f"({end}_clearance={near[end]}); move layout_offset or narrow "
                    "layout_spacing, layout_count or layout_tilt"
                )
        _check_openings_inside(p, where, start, goal, rows - t)
    elif name == "corridor":
        if spacing <= w:
            raise ValueError(f"{where}: layout_spacing={spacing} must exceed layout_opening={w}")
        if spacing / 2 - half * math.sin(tilt) < max(near.values()):
            raise ValueError(
                f"{where}: layout_tilt={tilt} brings the corridor's walls within the "
                "start's or goal's clearance"
            )
        step = max(2 * half - 2 * _JUT_ROOM, 0.0) / int(p.layout_count)
        if step - 0.5 * min(step, 2.0) - 2 * t <= 2 * cc:
            raise ValueError(
                f"{where}: layout_count={int(p.layout_count)} juts leave no room between "
                f"them over the {2 * half:g} m path"
            )
    elif name == "rooms":
        r = spacing / 2
        if r - t < max(near.values()) or r <= w / 2:
            raise ValueError(
                f"{where}: layout_spacing={spacing} is too small a room (its inner half "
                f"side must exceed the clearances and half of layout_opening={w})"
            )
        if int(p.layout_count) == 2 and 2 * half < 2 * math.sqrt(2) * (r + 2 * t) + 2 * cc:
            raise ValueError(f"{where}: the start's and the goal's rooms overlap")
    elif name == "cup":
        reach = math.hypot(float(p.layout_depth) + 2 * t, spacing / 2 + 2 * t)
        if float(p.layout_depth) <= 0 or spacing <= 2 * cc:
            raise ValueError(f"{where}: layout_depth must be > 0 and layout_spacing > {2 * cc:g} m")
        gap = half - abs(offset) - float(p.layout_spread) - reach
        if gap < max(near.values()):
            raise ValueError(
                f"{where}: the cup reaches within {gap:.2f} m of the start or goal; move "
                "layout_offset or shrink layout_spread, layout_spacing or layout_depth"
            )


def _check_openings_inside(p, where, start, goal, rows) -> None:
    """Every opening of a wall or shelves lies inside the field, clear of its edges by
    the collision clearance, at every tilt, offset and spread."""
    h, cc = float(p.field_half_size), float(p.collision_clearance)
    u = (goal - start) / max(float(np.linalg.norm(goal - start)), 1e-9)
    v = np.array([-u[1], u[0]])
    mid = (start + goal) / 2
    reach = float(p.layout_spread) + float(p.layout_opening) / 2
    for angle in (-float(p.layout_tilt), 0.0, float(p.layout_tilt)):
        c, s = math.cos(angle), math.sin(angle)
        for a in (-rows, rows):
            for b in (-reach, reach):
                x, y = a * c - b * s + float(p.layout_offset), a * s + b * c
                point = mid + x * u + y * v
                if np.any(np.abs(point) > h - cc):
                    raise ValueError(
                        f"{where}: layout_spread={float(p.layout_spread)} puts an opening "
                        f"outside the field (at {np.round(point, 2).tolist()})"
                    )


def _scenarios() -> dict[str, dict]:
    """The structured scenarios (ours): start (0, -7), goal (0, 7), each layout alone,
    with clutter, and with movers."""
    path = {"start": [0.0, -7.0], "goals": [[0.0, 7.0]]}
    alone = {"num_cylinders": 0, "num_boxes": 0}
    clutter = {"num_cylinders": 40, "num_boxes": 20}
    movers = {
        "num_cylinders": 15,
        "num_boxes": 15,
        "obstacle_region": [-10.0, 10.0, -5.0, 5.0],
        "obstacle_speed": 0.1,
    }
    shapes = {
        "wall": {"layout": "wall"},
        "shelves": {"layout": "shelves", "layout_count": 3, "layout_spacing": 3.0},
        "corridor": {
            "layout": "corridor",
            "layout_count": 4,
            "layout_spacing": 3.0,
            "layout_opening": 1.2,
        },
        "rooms": {
            "layout": "rooms",
            "layout_count": 2,
            "layout_spacing": 4.0,
            "layout_opening": 1.2,
        },
        "cup": {"layout": "cup", "layout_spacing": 3.0, "layout_depth": 2.0, "layout_spread": 0.5},
        "dead-end": {
            "layout": "cup",
            "layout_spacing": 1.6,
            "layout_depth": 4.0,
            "layout_spread": 0.5,
            "layout_offset": -1.0,
        },
    }
    table = {}
    for name, shape in shapes.items():
        table[name] = {**path, **alone, **shape}
        table[f"{name}-clutter"] = {**path, **clutter, **shape}
        table[f"{name}-movers"] = {**path, **movers, **shape}
    return table


SCENARIOS = _scenarios()
