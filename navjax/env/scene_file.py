"""Scenes from files: one fixed episode layout, written by hand or saved from a draw.

A scene file (YAML) names the start, the heading, the goal and every obstacle:

    base: train                  # the scenario whose other parameters it takes
    params: {max_steps: 600}     # EnvParams overrides (optional)
    start: [0.0, -7.0]           # m
    heading: 1.5708              # rad, 0 along +x
    goal: [0.0, 7.0]             # m
    obstacles:
      - {kind: cylinder, center: [0.5, 0.0], size: 0.15}
      - {kind: box, center: [-1.0, 2.0], size: 0.1, angle: 0.4, velocity: [0.1, 0.0]}

``size`` is a cylinder's radius or a box's half side (default: the base scenario's);
a box with ``half_length`` is a rectangle, ``half_length`` along its yaw and ``size``
across it (a wall). ``angle`` is a box's yaw in rad (default 0), ``velocity`` in m/s
(default at rest; moving obstacles bounce off the field edges).
``navjax.make_env("my-scene.yaml")`` loads it as a scenario: every episode starts from
that layout, so training, evaluation and the Gymnasium environments take it wherever
they take a scenario name. A bad file raises
`SceneError` with one line naming the field.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from navjax.env.geometry import BOX, CYLINDER, Scene

SCENE_SUFFIXES = (".yaml", ".yml")
KINDS = {"cylinder": CYLINDER, "box": BOX}
_TOP = ("base", "params", "start", "heading", "goal", "obstacles")
_OBSTACLE = ("kind", "center", "size", "half_length", "angle", "velocity")
# What a scene fixes itself; a file's params may not set these.
FIXED_FIELDS = (
    "start",
    "goals",
    "start_heading",
    "start_heading_spread",
    "num_cylinders",
    "num_boxes",
    "max_cylinders",
    "max_boxes",
    "obstacle_speed",
    "obstacle_speed_max",
    "min_active_fraction",
    "mix",
    "scene",
)


class SceneError(ValueError):
    """A scene file that cannot be read or does not describe a scene; one line says why."""


def is_scene_file(name: Any) -> bool:
    return isinstance(name, (str, Path)) and str(name).endswith(SCENE_SUFFIXES)


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(f"{where}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise SceneError(f"{where}: must be finite, got {value!r}")
    return float(value)


def _point(value, where: str) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise SceneError(f"{where}: expected [x, y], got {value!r}")
    return [_number(v, where) for v in value]


def read_scene(path: str | Path) -> dict:
    """The parsed, checked contents of a scene file (plain Python values)."""
    path = Path(path)
    raw = _yaml(path)
    unknown = sorted(set(raw) - set(_TOP))
    if unknown:
        raise SceneError(f"{path}: unknown field {unknown[0]!r}; valid: {', '.join(_TOP)}")
    for name in ("start", "goal"):
        if name not in raw:
            raise SceneError(f"{path}: missing field {name!r}")
    out: dict = {
        "base": raw.get("base", "train"),
        "params": raw.get("params") or {},
        "start": _point(raw["start"], f"{path}: start"),
        "goal": _point(raw["goal"], f"{path}: goal"),
        "heading": _number(raw.get("heading", 0.0), f"{path}: heading"),
    }
    if not isinstance(out["base"], str):
        raise SceneError(f"{path}: base: expected a scenario name, got {out['base']!r}")
    if not isinstance(out["params"], dict):
        raise SceneError(f"{path}: params: expected a mapping, got {out['params']!r}")
    fixed = sorted(set(out["params"]) & set(FIXED_FIELDS))
    if fixed:
        raise SceneError(f"{path}: params.{fixed[0]}: the scene itself sets this")
    obstacles = raw.get("obstacles") or []
    if not isinstance(obstacles, list):
        raise SceneError(f"{path}: obstacles: expected a list, got {obstacles!r}")
    out["obstacles"] = [_obstacle(ob, f"{path}: obstacles[{i}]") for i, ob in enumerate(obstacles)]
    return out


def _yaml(path: Path) -> dict:
    """A scene file's YAML, a mapping; SceneError, one line, where it is not one."""
    import yaml

    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise SceneError(f"{path}: no such scene file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(f"{path}: cannot be read ({type(err).__name__}: {err})") from None
    except yaml.YAMLError as err:
        line = getattr(getattr(err, "problem_mark", None), "line", None)
        at = f" at line {line + 1}" if line is not None else ""
        raise SceneError(f"{path}: not valid YAML{at}") from None
    if not isinstance(raw, dict):
        raise SceneError(f"{path}: expected a mapping with start, heading, goal, obstacles")
    return raw


def _obstacle(ob, where: str) -> dict:
    """One obstacle of a scene file, checked: kind, center, size, angle, velocity."""
    if not isinstance(ob, dict):
        raise SceneError(f"{where}: expected a mapping with kind and center, got {ob!r}")
    bad = sorted(set(ob) - set(_OBSTACLE))
    if bad:
        raise SceneError(f"{where}: unknown field {bad[0]!r}; valid: {', '.join(_OBSTACLE)}")
    if ob.get("kind") not in KINDS:
        raise SceneError(f"{where}.kind: expected cylinder or box, got {ob.get('kind')!r}")
    if "center" not in ob:
        raise SceneError(f"{where}: missing field 'center'")
    row = {"kind": ob["kind"], "center": _point(ob["center"], f"{where}.center")}
    if "size" in ob:
        row["size"] = _number(ob["size"], f"{where}.size")
        if row["size"] <= 0:
            raise SceneError(f"{where}.size: must be > 0, got {ob['size']!r}")
    if "half_length" in ob:
        if row["kind"] != "box":
            raise SceneError(f"{where}.half_length: only a box has one")
        row["half_length"] = _number(ob["half_length"], f"{where}.half_length")
        if row["half_length"] <= 0:
            raise SceneError(f"{where}.half_length: must be > 0, got {ob['half_length']!r}")
    row["angle"] = _number(ob.get("angle", 0.0), f"{where}.angle")
    if row["kind"] == "cylinder" and row["angle"] != 0.0:
        raise SceneError(f"{where}.angle: a cylinder has no angle")
    row["velocity"] = _point(ob.get("velocity", [0.0, 0.0]), f"{where}.velocity")
    return row


def _f(x) -> float:
    """A float32 as the shortest decimal that reads back as the same float32."""
    return float(str(np.float32(x)))


def scene_to_dict(scene: Scene, base: str = "train", params: dict | None = None) -> dict:
    """A scene file's contents for ``scene`` (one episode; inactive slots left out)."""
    ob = scene.obstacles
    kinds = np.asarray(ob.kind)
    rows = []
    for i in np.flatnonzero(np.asarray(ob.active)):
        row: dict = {
            "kind": "cylinder" if kinds[i] == CYLINDER else "box",
            "center": [_f(x) for x in np.asarray(ob.center[i])],
            "size": _f(ob.size[i]),
        }
        if kinds[i] == BOX:
            if _f(ob.half_length[i]) != row["size"]:
                row["half_length"] = _f(ob.half_length[i])
            row["angle"] = _f(ob.angle[i])
        v = [_f(x) for x in np.asarray(ob.velocity[i])]
        if any(v):
            row["velocity"] = v
        rows.append(row)
    out = {"base": base}
    if params:
        out["params"] = dict(params)
    out.update(
        start=[_f(x) for x in np.asarray(scene.start)],
        heading=_f(scene.heading),
        goal=[_f(x) for x in np.asarray(scene.goal)],
        obstacles=rows,
    )
    return out


def write_scene(path: str | Path, scene: Scene, base: str = "train", params=None) -> Path:
    """Write ``scene`` as a scene file; it loads back to the same float32 values."""
    import yaml

    path = Path(path)
    spec = scene_to_dict(scene, base, params)
    rows = spec.pop("obstacles")
    text = yaml.safe_dump(spec, sort_keys=False, default_flow_style=None, width=100)
    lines = [
        "  - " + yaml.safe_dump(r, sort_keys=False, default_flow_style=True, width=1000).strip()
        for r in rows
    ]
    text += "obstacles:" + (" []\n" if not rows else "\n" + "\n".join(lines) + "\n")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("# navjax scene\n" + text)
    tmp.replace(path)
    return path
