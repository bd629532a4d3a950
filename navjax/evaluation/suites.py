"""Evaluation suites: fixed episodes, drawn once and saved, evaluated exactly as stored.

A suite file (``.npz``, NumPy's zip of arrays) holds E episodes of N obstacle slots:

    start (E, 2), heading (E,), goal (E, 2)        float32, m and rad
    center (E, N, 2), size (E, N), angle (E, N)     float32; slots [0, C) cylinders
    velocity (E, N, 2) float32 m/s, active (E, N) bool
    meta    a JSON string: format, version, cylinder_slots C, scenario, seed, the
            episodes' parameters (dt, limits, LiDAR, clearances, timeout, reward), and
            the navjax version that drew them

Because the episodes are stored rather than re-drawn, a suite's results compare
across navjax versions and with other projects (read the arrays with NumPy alone).
A suite drawn with ``--seed S`` holds the same episodes as ``python -m navjax.evaluate
--scenario NAME --seed S``, so both give the same figures today.

The command is `navjax.suite` (``make`` and ``show``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import navjax
from navjax.env import EnvParams, NavEnv, make_params
from navjax.env.geometry import Obstacles, Scene
from navjax.evaluation.metrics import metrics
from navjax.evaluation.rollouts import batch_keys, eval_key, run_scenes
from navjax.policy import flight_fields

FORMAT = "navjax-suite"


VERSION = 1


ARRAYS = ("start", "heading", "goal", "center", "size", "angle", "velocity", "active")
# Arrays a suite may hold: a box's half extent along its axis (absent: squares).
OPTIONAL_ARRAYS = ("half_length",)


# Fields that describe how a draw is made or how a policy sees it, not an episode.
_NOT_STORED = (
    "mix",
    "scene",
    "state_space",
    "ablate",
    "episode",
    "placement_rounds",
    "dynamics",
    "substeps",
)


class SuiteError(ValueError):
    """A suite file that is missing, torn or not a suite; one line says why."""


@dataclasses.dataclass(frozen=True)
class Suite:
    """Fixed episodes: ``scenes``, a batched `Scene` of NumPy arrays, and ``params``,
    the `EnvParams` they run under (obstacle slots sized for them)."""

    scenes: Scene
    params: EnvParams
    meta: dict

    def __len__(self) -> int:
        return int(np.shape(self.scenes.heading)[0])

    @property
    def name(self) -> str:
        return str(self.meta.get("scenario", "suite"))

    def scene(self, i: int) -> Scene:
        """Episode ``i``'s scene."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"episode {i} of a suite of {len(self)}")
        return jax.tree.map(lambda x: jnp.asarray(x[i]), self.scenes)

    def first(self, n: int) -> Suite:
        """The suite of its first ``n`` episodes (all of them if it holds fewer)."""
        n = max(0, min(int(n), len(self)))
        scenes = jax.tree.map(lambda x: x[:n], self.scenes)
        return Suite(scenes=scenes, params=self.params, meta={**self.meta, "episodes": n})

    def with_timeout(self, steps: int) -> Suite:
        """The same episodes, flown for at most ``steps`` steps instead."""
        if int(steps) < 1:
            raise ValueError(f"a timeout of {steps} steps: at least 1")
        return Suite(self.scenes, self.params.replace(max_steps=int(steps)), self.meta)

    def params_for(self, state_space: str, dynamics: str = "kinematic") -> EnvParams:
        """The params a policy of ``state_space`` flies the episodes under, with the UAV's
        ``dynamics`` ("kinematic" or "mjx")."""
        from navjax.env.params import DYNAMICS

        if dynamics not in DYNAMICS:
            raise ValueError(f"dynamics={dynamics!r} must be one of {DYNAMICS}")
        return self.params.replace(state_space=state_space, dynamics=dynamics)


def stored_params(params: EnvParams) -> dict[str, Any]:
    """The fields of ``params`` that a suite keeps, as JSON values."""
    out = {}
    for f in dataclasses.fields(EnvParams):
        if f.name in _NOT_STORED:
            continue
        v = getattr(params, f.name)
        out[f.name] = np.asarray(v).tolist() if hasattr(v, "shape") else v
    return out


def draw(scenario: str, seed: int, episodes: int, batch: int = 1000, **overrides) -> Suite:
    """The ``episodes`` episodes that `navjax.evaluate.run_episodes` draws from
    ``eval_key(seed)`` on ``scenario`` (same batch size, same keys), as a suite."""

    env, params = navjax.make_env(scenario, **overrides)
    if params.scene is not None:
        raise SuiteError(
            f"{scenario}: a scene file is one episode already; draw suites from a scenario"
        )
    return _draw(env, params, eval_key(seed), episodes, batch, scenario, seed)


@functools.lru_cache(maxsize=4)
def _reset_batch(env: NavEnv):
    """The compiled batched reset (one per environment class: every draw shares it)."""
    return jax.jit(jax.vmap(env.reset, in_axes=(0, None)))


def _draw(env: NavEnv, params: EnvParams, key, episodes: int, batch: int, scenario, seed):
    if episodes < 1:
        raise SuiteError(f"episodes={episodes} must be >= 1")
    batch = max(1, min(batch, episodes))

    reset = _reset_batch(env)
    parts = []
    for i, start in enumerate(range(0, episodes, batch)):
        n = min(batch, episodes - start)
        _, state = reset(batch_keys(key, i, batch), params)
        drawn = Scene(
            start=state.pos, heading=state.yaw, goal=state.goal, obstacles=state.obstacles
        )
        parts.append({k: np.asarray(v)[:n] for k, v in _arrays(jax.device_get(drawn)).items()})
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "scenario": str(scenario),
        "seed": seed,
        "episodes": episodes,
        "cylinder_slots": int(params.max_cylinders),
        "params": stored_params(params),
        "navjax": navjax.__version__,
    }
    return from_arrays(arrays, meta)


def _arrays(scenes: Scene) -> dict:
    """The stored arrays (`ARRAYS`) of a batched scene."""
    ob = scenes.obstacles
    return dict(
        start=scenes.start,
        heading=scenes.heading,
        goal=scenes.goal,
        center=ob.center,
        size=ob.size,
        angle=ob.angle,
        velocity=ob.velocity,
        active=ob.active,
        half_length=ob.half_length,
    )


def from_arrays(arrays: dict[str, np.ndarray], meta: dict, where: str = "suite") -> Suite:
    """A `Suite` from its arrays and meta, checked (SuiteError names what is wrong)."""
    if meta.get("format") != FORMAT:
        raise SuiteError(f"{where}: not a navjax suite (meta.format={meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise SuiteError(
            f"{where}: suite format version {meta.get('version')!r}; this navjax reads {VERSION}"
        )
    missing = [k for k in ARRAYS if k not in arrays]
    if missing:
        raise SuiteError(f"{where}: missing array {missing[0]!r}")
    n = _check_arrays(arrays, where)
    c = meta.get("cylinder_slots")
    if not isinstance(c, int) or not 0 <= c <= n:
        raise SuiteError(f"{where}: meta.cylinder_slots={c!r} must be an integer in [0, {n}]")
    stored = meta.get("params")
    if not isinstance(stored, dict):
        raise SuiteError(f"{where}: meta.params is missing")
    layout = stored.get("layout_slots", 0)
    if not isinstance(layout, int) or not 0 <= layout <= n - c:
        raise SuiteError(f"{where}: meta.params.layout_slots={layout!r} must be in [0, {n - c}]")
    values = {
        **stored,
        "num_cylinders": c,
        "max_cylinders": c,
        "num_boxes": n - c - layout,
        "max_boxes": n - c - layout,
        "min_active_fraction": 1.0,
    }
    try:
        params = make_params("train", **values)
    except ValueError as err:
        raise SuiteError(f"{where}: meta.params: {err}") from None
    # The box axes from XLA's cos and sin, as a draw computes them (NumPy's differ in
    # the last bit, enough to change a marginal flight).
    ob = Obstacles.create(
        jnp.asarray(arrays["center"]),
        c,
        jnp.asarray(arrays["size"]),
        jnp.asarray(arrays["angle"]),
        jnp.asarray(arrays["velocity"]),
        jnp.asarray(arrays["active"]),
        jnp.asarray(arrays["half_length"]) if "half_length" in arrays else None,
    )
    if params.box_slots != n - c:
        raise SuiteError(
            f"{where}: meta.params.layout_slots={layout} does not match the layout "
            f"{stored.get('layout')!r} ({params.layout_slots} slots)"
        )
    obstacles = jax.tree.map(np.asarray, ob)
    scenes = Scene(
        start=arrays["start"], heading=arrays["heading"], goal=arrays["goal"], obstacles=obstacles
    )
    return Suite(scenes=scenes, params=params, meta=dict(meta))


def _check_arrays(arrays: dict[str, np.ndarray], where: str) -> int:
    """The slot count of a suite's arrays, after checking their shapes, dtypes and
    values."""
    e = arrays["heading"].shape[0] if arrays["heading"].ndim == 1 else -1
    n = arrays["size"].shape[-1] if arrays["size"].ndim == 2 else -1
    shapes = {
        "start": (e, 2),
        "heading": (e,),
        "goal": (e, 2),
        "center": (e, n, 2),
        "size": (e, n),
        "angle": (e, n),
        "velocity": (e, n, 2),
        "active": (e, n),
        "half_length": (e, n),
    }
    for k, want in shapes.items():
        if k not in arrays:
            continue
        if arrays[k].shape != want or e < 1:
            raise SuiteError(f"{where}: array {k!r} has shape {arrays[k].shape}, expected {want}")
        kind = np.bool_ if k == "active" else np.float32
        if arrays[k].dtype != kind:
            raise SuiteError(
                f"{where}: array {k!r} is {arrays[k].dtype}, expected {np.dtype(kind)}"
            )
        if kind is np.float32 and not np.all(np.isfinite(arrays[k])):
            raise SuiteError(f"{where}: array {k!r} holds NaN or infinite values")
    return n


def save(suite: Suite, path: str | Path) -> Path:
    """Write ``suite`` to ``path`` (compressed; written whole, then moved into place)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = _arrays(suite.scenes)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(
                f,
                meta=np.array(json.dumps(suite.meta)),
                **{k: np.asarray(v) for k, v in arrays.items()},
            )
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load(path: str | Path) -> Suite:
    """The suite stored at ``path``; SuiteError for a missing, torn or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise SuiteError(f"{path}: no such suite file")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, EOFError, ValueError, OSError) as err:
        raise SuiteError(f"{path}: not a readable suite file ({type(err).__name__})") from None
    if "meta" not in arrays:
        raise SuiteError(f"{path}: not a navjax suite (no meta)")
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except ValueError:
        raise SuiteError(f"{path}: its meta is not JSON") from None
    if not isinstance(meta, dict):
        raise SuiteError(f"{path}: its meta is not a JSON object")
    return from_arrays(arrays, meta, str(path))


def run(
    policy, suite: Suite, batch: int = 1000, dynamics: str = "kinematic"
) -> dict[str, np.ndarray]:
    """Per-episode results (`navjax.evaluate.run_episodes`'s) of a JAX policy with a
    ``state_space`` attribute (a `navjax.Policy`) on the suite's episodes, flown with
    ``dynamics``."""

    params = suite.params_for(policy.state_space, dynamics).replace(**flight_fields(policy))
    return run_scenes(policy, NavEnv(), params, suite.scenes, batch)


def evaluate(policy, suite: Suite, batch: int = 1000, dynamics: str = "kinematic") -> dict:
    """Metrics (`navjax.evaluate.metrics`) of ``policy`` on the suite."""

    res = run(policy, suite, batch, dynamics)
    out = metrics(res["outcome"], res["length"], res["path_length"])
    out["scenario"] = suite.name
    return out
