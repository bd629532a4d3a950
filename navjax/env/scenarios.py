"""Named scenarios (SPEC 1) and `make_env`.

train        75 cylinders + 75 boxes, goal one of (0, +-7), (+-7, 0), static.
density-k    k = 1..5: 90, 120, 150, 180, 210 obstacles, half of each kind, static.
dynamic-k    k = 1..5: start (0, -7), goal (0, 7), 15 + 15 obstacles in |y| <= 5
             moving along +-x at 0.01, 0.05, 0.10, 0.15, 0.20 m/s.

`make_mixed_env` builds params whose every episode is drawn from one of several such
scenes (ours, for training one policy on all of them).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from navjax.env import layouts
from navjax.env.geometry import Obstacles, Scene, clearance
from navjax.env.nav_env import NavEnv
from navjax.env.params import (
    DYNAMICS,
    MIX_FIELDS,
    OBSTACLE_DIRECTIONS,
    REWARD_DISTANCES,
    REWARD_SCHEDULES,
    STATE_SPACES,
    EnvParams,
    EpisodeMix,
    check_relations,
    required_placement_rounds,
)
from navjax.env.scene_file import FIXED_FIELDS, KINDS, SceneError, is_scene_file, read_scene

# The paper's test scenes (SPEC 1), defined here once.
DENSITY_OBSTACLES = (90, 120, 150, 180, 210)
DYNAMIC_SPEEDS = (0.01, 0.05, 0.10, 0.15, 0.20)
DYNAMIC_OBSTACLES = 30
DYNAMIC_BAND = 5.0  # ours: obstacle centres in |y| <= 5 m
DENSITY_SCENES = tuple(f"density-{k}" for k in range(1, len(DENSITY_OBSTACLES) + 1))
DYNAMIC_SCENES = tuple(f"dynamic-{k}" for k in range(1, len(DYNAMIC_SPEEDS) + 1))
PAPER_SCENES = DENSITY_SCENES + DYNAMIC_SCENES


def _scenario_defaults() -> dict[str, dict[str, Any]]:
    table: dict[str, dict[str, Any]] = {"train": {}}
    for name, n in zip(DENSITY_SCENES, DENSITY_OBSTACLES, strict=True):
        table[name] = {"num_cylinders": n // 2, "num_boxes": n - n // 2}
    for name, v in zip(DYNAMIC_SCENES, DYNAMIC_SPEEDS, strict=True):
        half = DYNAMIC_OBSTACLES // 2
        table[name] = {
            "num_cylinders": half,
            "num_boxes": DYNAMIC_OBSTACLES - half,
            "start": [0.0, -7.0],
            "goals": [[0.0, 7.0]],
            "obstacle_region": [-10.0, 10.0, -DYNAMIC_BAND, DYNAMIC_BAND],
            "obstacle_speed": v,
            "obstacle_direction": "x",
        }
    # Structured layouts (ours): walls, shelves, corridors, rooms, cups and dead ends,
    # each alone, with clutter and with movers (`navjax.env.layouts`).
    table.update(layouts.SCENARIOS)
    return table


SCENARIOS = _scenario_defaults()
SCENARIO_NAMES = tuple(SCENARIOS)

_FIELDS = {f.name: f for f in dataclasses.fields(EnvParams)}
_ARRAY_SHAPES = {"obstacle_region": (4,), "start": (2,), "goals": (None, 2)}
_CHOICES = {
    "state_space": STATE_SPACES,
    "reward_schedule": REWARD_SCHEDULES,
    "obstacle_direction": OBSTACLE_DIRECTIONS,
    "dynamics": DYNAMICS,
    "reward_distance": REWARD_DISTANCES,
}
_COUNTS = ("num_cylinders", "num_boxes", "max_cylinders", "max_boxes")
_POSITIVE = (
    "field_half_size",
    "geodesic_cells",
    "cylinder_radius",
    "box_half_size",
    "dt",
    "max_speed",
    "max_yaw_rate",
    "goal_radius",
    "collision_clearance",
    "fov",
    "range_max",
    "episode_budget",
    "num_beams",
    "max_steps",
    "placement_rounds",
    "substeps",
)
_NON_NEGATIVE = (
    "box_angle_max",
    "start_heading_spread",
    "start_clearance",
    "goal_clearance",
    "obstacle_speed",
    "range_min",
    "episode",
    "lin_accel_weight",
    "yaw_accel_weight",
    "arrival_reward",
    "collision_penalty",
    "near_penalty",
    "warn_penalty",
    "geodesic_margin",
    "geodesic_margin_cost",
)


def _convert(name: str, value: Any, scenario: str) -> Any:
    field = _FIELDS[name]
    where = f"{scenario}: {name}={value!r}"
    if name in _ARRAY_SHAPES:
        arr = np.asarray(value, dtype=np.float64)
        shape = _ARRAY_SHAPES[name]
        fits = arr.ndim == len(shape) and all(
            s is None or s == a for s, a in zip(shape, arr.shape, strict=True)
        )
        if not fits:
            raise ValueError(f"{where}: expected an array of shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{where}: must be finite")
        return jnp.asarray(arr, dtype=jnp.float32)
    if name == "layout":
        return layouts.layout_index(value, scenario)
    if name in _CHOICES:
        if value not in _CHOICES[name]:
            raise ValueError(f"{where}: must be one of {_CHOICES[name]}")
        return value
    if field.type in ("str", str):
        if not isinstance(value, str):
            raise ValueError(f"{where}: must be a string")
        return value
    if field.type in ("int", int):
        if isinstance(value, bool) or not float(value).is_integer():
            raise ValueError(f"{where}: must be an integer")
        return int(value)
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: must be a number") from None
    if not math.isfinite(out):
        raise ValueError(f"{where}: must be finite")
    return out


def make_params(scenario: str = "train", **overrides: Any) -> EnvParams:
    """The `EnvParams` of a named scenario with any field overridden by name.

    Raises ValueError naming the bad scenario, field or value. The obstacle slot maxima
    follow the counts unless given, and the placement rounds are derived (SPEC 1).
    A scenario ending in .yaml or .yml is a scene file (`navjax.env.scene_file`).
    """
    if is_scene_file(scenario):
        return scene_params(scenario, **overrides)
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid: {', '.join(SCENARIO_NAMES)}")
    unknown = sorted(set(overrides) - set(_FIELDS))
    if unknown:
        raise ValueError(
            f"unknown parameter {unknown[0]!r} for scenario {scenario!r}; valid: "
            + ", ".join(sorted(_FIELDS))
        )
    values = {**SCENARIOS[scenario], **overrides}
    values = {k: _convert(k, v, scenario) for k, v in values.items()}
    for kind in ("cylinders", "boxes"):
        num, cap = f"num_{kind}", f"max_{kind}"
        values.setdefault(num, _FIELDS[num].default)
        values.setdefault(cap, values[num])
        if values[num] > values[cap]:
            raise ValueError(
                f"{scenario}: {num}={values[num]} exceeds {cap}={values[cap]} (the slot count)"
            )
    for name in _COUNTS:
        if values.get(name, 0) < 0:
            raise ValueError(f"{scenario}: {name}={values[name]} must be >= 0")
    for name in _POSITIVE:
        if name in values and values[name] <= 0:
            raise ValueError(f"{scenario}: {name}={values[name]} must be > 0")
    for name in _NON_NEGATIVE:
        if name in values and values[name] < 0:
            raise ValueError(f"{scenario}: {name}={values[name]} must be >= 0")
    rounds = values.pop("placement_rounds", None)
    slots = layouts.LAYOUT_SLOTS if values.get("layout", 0) else 0
    if values.setdefault("layout_slots", slots) != slots:
        raise ValueError(
            f"{scenario}: layout_slots={values['layout_slots']} is derived from the layout "
            f"({slots} here); leave it out"
        )
    params = EnvParams(**values)
    check_relations(params, scenario)
    needed = required_placement_rounds(params)
    if rounds is not None and rounds < needed:
        raise ValueError(
            f"{scenario}: placement_rounds={rounds} is below the {needed} rounds needed for "
            f"a misplacement rate under {params.placement_failure_rate:g}"
        )
    return params.replace(placement_rounds=rounds or needed)


def make_env(scenario: str = "train", **overrides: Any) -> tuple[NavEnv, EnvParams]:
    """``env, params = make_env("density-3", state_space="baseline")``.

    Scenario names: train, density-1 ... density-5, dynamic-1 ... dynamic-5, or the
    path of a scene file (``*.yaml``: one fixed layout, `navjax.env.scene_file`). Any field
    of `EnvParams` can be overridden by name; unknown names or bad values raise
    ValueError naming the field and what is allowed.
    """
    return NavEnv(), make_params(scenario, **overrides)


# Fields that a mix's families may set differently: MIX_FIELDS, and the slot maxima
# and rejection rounds, which the mix takes as the largest over its families.
_PER_FAMILY = set(MIX_FIELDS) | {
    "max_cylinders",
    "max_boxes",
    "layout_slots",
    "placement_rounds",
    "mix",
}


def make_mixed_params(families: Sequence[Mapping[str, Any]], **common: Any) -> EnvParams:
    """Params whose episodes are each drawn from one of ``families`` (ours).

    A family is a mapping ``{"scenario": name, "weight": w, **overrides}``; ``common``
    overrides apply to every family (state space, reward schedule, ...). Each episode
    draws a family with probability weight / sum of weights and takes its start,
    goals, obstacle region, counts, speeds and clearances (`MIX_FIELDS`). Everything
    a step reads must agree between the families; ValueError says which field does not.
    """
    if not families:
        raise ValueError("mix: needs at least one family")
    members, weights = [], []
    for i, fam in enumerate(families):
        params, weight = _family(i, fam, common)
        members.append(params)
        weights.append(weight)
    first = members[0]
    for i, m in enumerate(members[1:], start=1):
        for f in dataclasses.fields(EnvParams):
            if f.name in _PER_FAMILY:
                continue
            a, b = getattr(first, f.name), getattr(m, f.name)
            if not np.array_equal(np.asarray(a), np.asarray(b)):
                raise ValueError(
                    f"mix[{i}] ({families[i]['scenario']}): {f.name}={b!r} differs from "
                    f"mix[0]'s {a!r}; only {', '.join(MIX_FIELDS)} may differ"
                )
    return _stacked(members, weights)


def _family(i: int, fam, common: Mapping[str, Any]) -> tuple[EnvParams, float]:
    """Family ``i`` of a mix: its params (with ``common``) and its weight."""
    if not isinstance(fam, Mapping):
        raise ValueError(f"mix[{i}]: expected a mapping with 'scenario' and 'weight', got {fam!r}")
    fam = dict(fam)
    scenario = fam.pop("scenario", None)
    if scenario is None:
        raise ValueError(f"mix[{i}]: missing 'scenario' (one of {', '.join(SCENARIO_NAMES)})")
    weight = fam.pop("weight", 1.0)
    if isinstance(weight, bool) or not isinstance(weight, (int, float)):
        raise ValueError(f"mix[{i}]: weight={weight!r} must be a number")
    if not (math.isfinite(weight) and weight > 0):
        raise ValueError(f"mix[{i}]: weight={weight!r} must be > 0")
    clash = sorted(set(fam) & set(common))
    if clash:
        raise ValueError(f"mix[{i}]: {clash[0]!r} is set both for the family and for all")
    if "mix" in fam or "mix" in common:
        raise ValueError(f"mix[{i}]: families cannot be mixes themselves")
    if is_scene_file(scenario):
        raise ValueError(f"mix[{i}]: a scene file ({scenario}) cannot be a family of a mix")
    try:
        return make_params(scenario, **fam, **common), float(weight)
    except ValueError as err:
        raise ValueError(f"mix[{i}]: {err}") from None


def _stacked(members: list[EnvParams], weights: list[float]) -> EnvParams:
    """The first family's params with every family's stacked in ``mix``, padded to the
    largest slot counts, placement rounds and goal lists."""
    caps = {
        "max_cylinders": max(m.max_cylinders for m in members),
        "max_boxes": max(m.max_boxes for m in members),
        "layout_slots": max(m.layout_slots for m in members),
        "placement_rounds": max(m.placement_rounds for m in members),
    }
    num_goals = [int(np.asarray(m.goals).shape[0]) for m in members]
    g = max(num_goals)
    padded = [
        m.replace(goals=jnp.asarray(np.resize(np.asarray(m.goals), (g, 2))), **caps)
        for m in members
    ]
    stacked = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *padded)
    total = sum(weights)
    mix = EpisodeMix(
        members=stacked,
        weights=jnp.asarray([w / total for w in weights], jnp.float32),
        num_goals=jnp.asarray(num_goals, jnp.int32),
    )
    return padded[0].replace(mix=mix)


def make_mixed_env(
    families: Sequence[Mapping[str, Any]], **common: Any
) -> tuple[NavEnv, EnvParams]:
    """``env, params = make_mixed_env([{"scenario": "density-5", "weight": 1},
    {"scenario": "dynamic-5", "weight": 1}])``: see `make_mixed_params`."""
    return NavEnv(), make_mixed_params(families, **common)


def scene_params(path: str | Path, **overrides: Any):
    """The `EnvParams` of a scene file: its base scenario with the file's ``params``
    and then ``overrides``, every episode starting from the file's layout."""
    spec = read_scene(path)
    fixed = sorted(set(overrides) & set(FIXED_FIELDS))
    if fixed:
        raise SceneError(f"{path}: {fixed[0]} is set by the scene file and cannot be overridden")
    if is_scene_file(spec["base"]):
        raise SceneError(f"{path}: base: must be a scenario name, not another scene file")
    rows = sorted(spec["obstacles"], key=lambda r: KINDS[r["kind"]])  # cylinders first
    nc = sum(r["kind"] == "cylinder" for r in rows)
    speed = max((math.hypot(*r["velocity"]) for r in rows), default=0.0)
    try:
        params = make_params(
            spec["base"],
            **{
                **spec["params"],
                **overrides,
                "num_cylinders": nc,
                "num_boxes": len(rows) - nc,
                "start": spec["start"],
                "goals": [spec["goal"]],
                "start_heading": spec["heading"],
                "start_heading_spread": 0.0,
                "obstacle_speed": speed,
                "obstacle_speed_max": 0.0,
                "min_active_fraction": 1.0,
            },
        )
    except ValueError as err:
        raise SceneError(f"{path}: {err}") from None
    return _with_scene(path, spec, rows, params)


def _with_scene(path, spec: dict, rows: list[dict], params: EnvParams) -> EnvParams:
    """``params`` with the scene file's layout as every episode's start; SceneError for
    an obstacle outside the field or a start within the collision clearance."""
    nc = sum(r["kind"] == "cylinder" for r in rows)
    default_size = (float(params.cylinder_radius), float(params.box_half_size))
    sizes = [r.get("size", default_size[KINDS[r["kind"]]]) for r in rows]
    lengths = [r.get("half_length", size) for r, size in zip(rows, sizes, strict=True)]
    h = float(params.field_half_size)
    for r, size, length in zip(rows, sizes, lengths, strict=True):
        reach = math.hypot(size, length) if r["kind"] == "box" else size
        if max(abs(c) for c in r["center"]) - reach > h:  # a wall may stick out of the field
            i = spec["obstacles"].index(r)
            where = f"{path}: obstacles[{i}].center={r['center']}"
            raise SceneError(f"{where} lies wholly outside the field [-{h}, {h}]^2")
    n = len(rows)
    obstacles = Obstacles.create(
        jnp.asarray(np.array([r["center"] for r in rows], np.float32).reshape(n, 2)),
        nc,
        jnp.asarray(np.array(sizes, np.float32)),
        jnp.asarray(np.array([r["angle"] for r in rows], np.float32)),
        jnp.asarray(np.array([r["velocity"] for r in rows], np.float32).reshape(n, 2)),
        half_length=jnp.asarray(np.array(lengths, np.float32)),
    )
    scene = Scene(
        start=jnp.asarray(spec["start"], jnp.float32),
        heading=jnp.asarray(spec["heading"], jnp.float32),
        goal=jnp.asarray(spec["goal"], jnp.float32),
        obstacles=obstacles,
    )
    gap = float(clearance(scene.start, obstacles))
    if gap < float(params.collision_clearance):
        raise SceneError(
            f"{path}: start={spec['start']} is {gap:.3f} m from an obstacle, within the "
            f"collision clearance of {float(params.collision_clearance)} m"
        )
    return params.replace(scene=scene)
