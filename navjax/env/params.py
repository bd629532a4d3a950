"""Scenario parameters: everything about a scene that stays fixed for an episode.

`EnvParams` is a flax struct dataclass. Its array-valued and float fields are pytree
leaves (traced), so scenes that differ only in them (obstacle counts below the slot
maxima, speeds, clearances, reward coefficients, the training episode counter) share
one compiled program. Fields marked static decide array shapes or code paths; changing
them compiles a new program.

SPEC n refers to section n of docs/method.md; (ours) marks a choice the paper leaves open.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np
from flax import struct

from navjax.env.layouts import check_layout, keep_outs
from navjax.env.memory import MEMORY_SIZE
from navjax.env.plan import PLAN_SIZE, check_plan

if TYPE_CHECKING:
    from navjax.env.geometry import Scene

STATE_SPACES = ("baseline", "proposed", "memory", "plan", "carrot")
REWARD_SCHEDULES = ("dynamic", "model1", "model2", "fixed")
OBSTACLE_DIRECTIONS = ("x", "any")
ABLATIONS = ("beam_angles", "yaw", "deltas")
DYNAMICS = ("kinematic", "mjx")
REWARD_DISTANCES = ("euclidean", "geodesic")

_TRAIN_GOALS = ((0.0, 7.0), (0.0, -7.0), (7.0, 0.0), (-7.0, 0.0))

# What a scene family sets for its episodes; everything else is shared by the mix.
MIX_FIELDS = (
    "start",
    "start_heading",
    "start_heading_spread",
    "goals",
    "obstacle_region",
    "num_cylinders",
    "num_boxes",
    "min_active_fraction",
    "obstacle_speed",
    "obstacle_speed_max",
    "start_clearance",
    "goal_clearance",
    "layout",
    "layout_count",
    "layout_opening",
    "layout_offset",
    "layout_spread",
    "layout_spacing",
    "layout_depth",
    "layout_tilt",
    "layout_thickness",
)


@struct.dataclass
class EpisodeMix:
    """Scene families that episodes are drawn from (ours).

    members: an `EnvParams` whose leaves carry a leading (K,) axis, one row per family;
      only its `MIX_FIELDS` are read. Goals are padded to a common count by repeating
      the family's own, and ``num_goals`` says how many are its own.
    weights: (K,) probability of each family per episode, summing to 1.
    num_goals: (K,) int32.
    """

    members: EnvParams
    weights: jnp.ndarray
    num_goals: jnp.ndarray

    @property
    def num_families(self) -> int:
        return int(self.weights.shape[-1])


@struct.dataclass
class EnvParams:
    """Parameters of one scenario. Units: metres, seconds, radians.

    World (SPEC 1)
      field_half_size: the field is [-field_half_size, field_half_size]^2.
      num_cylinders, num_boxes: active obstacles of each kind (<= the slot maxima).
      cylinder_radius, box_half_size: obstacle sizes (0.15 m radius, 0.2 m side).
      box_angle_max: box yaw uniform in [0, box_angle_max) (ours: pi/2; 0: axis-aligned).
      obstacle_region: (x_min, x_max, y_min, y_max) of the uniform placement of centres.
      start: start position; start_heading, start_heading_spread: heading uniform in
        [start_heading - spread, start_heading + spread) (ours: uniform in [-pi, pi)).
      goals: (G, 2) candidate goals, one drawn uniformly per episode.
      start_clearance, goal_clearance: no obstacle surface within these distances of
        the start and the goal at placement (ours: 1.0 and 0.8 m).
      obstacle_speed: speed of every active obstacle (m/s), 0 for a static scene.
      obstacle_speed_max: if above obstacle_speed, each episode draws its speed
        uniformly in [obstacle_speed, obstacle_speed_max] (ours, for mixed training).
      min_active_fraction: below 1, each episode draws the active count of each kind
        uniformly in [ceil(fraction * num), num] (ours, for mixed training).
      placement_failure_rate: the chance, per obstacle, that it is still misplaced
        after the last rejection round (it is then deactivated and counted).
      mix: None, or an `EpisodeMix`: each episode then draws one of several scene
        families and takes the fields of `MIX_FIELDS` from it (ours, for training
        one policy on several kinds of scene; built by `navjax.env.make_mixed_env`).
      scene: None, or a `navjax.env.geometry.Scene`: every episode then starts from that
        fixed layout instead of drawing one (a scene file, `navjax.env.scene_params`).
      layout: a structured layout laid over the clutter (ours), an index into
        `navjax.env.layouts.LAYOUTS` ("none", "wall", "shelves", "corridor", "rooms",
        "cup"; configs give the name); layout_count, layout_opening, layout_offset,
        layout_spread, layout_spacing, layout_depth, layout_tilt, layout_thickness:
        its numbers, described in `navjax.env.layouts`.
      layout_slots (static): box slots after the clutter's that hold the layout's
        rectangles (`navjax.env.layouts.LAYOUT_SLOTS` when a layout is set, else 0;
        derived when the params are built).

    UAV (SPEC 2)
      dt: control period (ours: 0.1 s); max_speed, max_yaw_rate: action limits.
      dynamics (static): "kinematic", the command executed exactly (SPEC 2), or "mjx",
        a rigid-body quadrotor in MuJoCo MJX flown by a controller that tracks the
        command (`navjax.mjx.quadrotor`; ours); substeps (static): MJX physics steps
        per control period (ours: 20, a 5 ms timestep at dt = 0.1 s).
      goal_radius: success distance; collision_clearance: collision threshold.
      max_steps: timeout (ours: 500).

    LiDAR (SPEC 3)
      fov: field of view (4 pi / 3); range_min, range_max: clip range.

    Reward (SPEC 5)
      r1, r2, episode_budget: the distance-reward range and E_max of the schedules.
      arrival_reward, collision_penalty, near_penalty, warn_penalty: 100, 100, 25, 10;
      near_distance, warn_distance: 0.5 and 0.7 m. mover_penalty (static; ours, 0: off):
        within them of a moving obstacle's surface, the penalties are this many times.
      lin_accel_weight, yaw_accel_weight: eps4, eps5 (ours: 0.02, 0.01).
      reward_distance (static): the distance r_dis reads, "euclidean" (SPEC 5) or
        "geodesic", the shortest collision-free way around the static obstacles on a
        grid of geodesic_cells (static) cells a side (ours: 80, 0.25 m cells;
        `navjax.env.geodesic`; training only: it never enters the observation).
        geodesic_margin, geodesic_margin_cost (static; ours: 0 and 2): a way within
        geodesic_margin m beyond the collision clearance costs up to
        1 + geodesic_margin_cost times its length (linearly, the most at the collision
        clearance), so that the way keeps to the middle of openings rather than
        brushing their edges; 0 is the plain shortest way.
      episode: the training episode counter E that the schedules read. The learner
        sets it (``params.replace(episode=E)``) inside the compiled loop.

    Static fields (shapes and code paths)
      max_cylinders, max_boxes: obstacle slots; slots [0, max_cylinders) hold
        cylinders and the rest boxes. num_beams: LiDAR beams (25).
      state_space: "baseline" (31), "proposed" (83), "memory" (ours: 155,
        `navjax.env.memory`), "plan" (ours: 100, `navjax.env.plan`) or "carrot" (ours: 83,
        the goal moved onto the plan, `plan.carrot`). memory_cells (40: 0.5 m cells);
        plan_cells (80: 0.25 m), plan_sweeps (1), plan_window (31), plan_inflate (1),
        plan_inflate_cost (0): the plan's grid, sweeps a step, scan window, growth of seen
        cells and its cost a metre instead of closed (`navjax.env.plan`). residual,
        residual_near(_speed), residual_max, residual_cost (ours): the policy's action as
        a correction to the plan follower's command, its weight
        (`navjax.env.nav_env.residual_weight`) and its cost a step; 0 and False: off.
      ablate: parts of the proposed state to zero, comma-separated from "beam_angles",
        "yaw", "deltas" (ablation studies; the observation keeps its size).
      reward_schedule: "dynamic", "model1", "model2" or "fixed".
      obstacle_direction: "x" (along +-x, random sign) or "any" (uniform heading).
      placement_rounds: rejection rounds, set from the clearances and placement_failure_rate.
    """

    # World.
    field_half_size: float = 10.0
    num_cylinders: int = 75
    num_boxes: int = 75
    cylinder_radius: float = 0.15
    box_half_size: float = 0.1
    box_angle_max: float = math.pi / 2
    obstacle_region: jnp.ndarray = struct.field(
        default_factory=lambda: jnp.array([-10.0, 10.0, -10.0, 10.0])
    )
    start: jnp.ndarray = struct.field(default_factory=lambda: jnp.zeros(2))
    start_heading: float = 0.0
    start_heading_spread: float = math.pi
    goals: jnp.ndarray = struct.field(default_factory=lambda: jnp.array(_TRAIN_GOALS))
    start_clearance: float = 1.0
    goal_clearance: float = 0.8
    obstacle_speed: float = 0.0
    obstacle_speed_max: float = 0.0
    min_active_fraction: float = 1.0
    placement_failure_rate: float = 1e-6
    mix: EpisodeMix | None = None
    scene: Scene | None = None
    layout: int = 0
    layout_count: int = 1
    layout_opening: float = 2.0
    layout_offset: float = 0.0
    layout_spread: float = 7.0
    layout_spacing: float = 3.0
    layout_depth: float = 2.0
    layout_tilt: float = 0.0
    layout_thickness: float = 0.1
    # UAV.
    dt: float = 0.1
    max_speed: float = 0.5
    max_yaw_rate: float = 1.0
    goal_radius: float = 0.4
    collision_clearance: float = 0.25
    max_steps: int = 500
    # LiDAR.
    fov: float = 4 * math.pi / 3
    range_min: float = 0.14
    range_max: float = 3.5
    # Reward.
    r1: float = 200.0
    r2: float = 300.0
    episode_budget: float = 400.0
    arrival_reward: float = 100.0
    collision_penalty: float = 100.0
    near_penalty: float = 25.0
    warn_penalty: float = 10.0
    near_distance: float = 0.5
    warn_distance: float = 0.7
    lin_accel_weight: float = 0.02
    yaw_accel_weight: float = 0.01
    episode: float = 0.0
    # Memory (state_space="memory").
    memory_decay: float = 0.995
    # Static.
    max_cylinders: int = struct.field(pytree_node=False, default=75)
    max_boxes: int = struct.field(pytree_node=False, default=75)
    num_beams: int = struct.field(pytree_node=False, default=25)
    state_space: str = struct.field(pytree_node=False, default="proposed")
    ablate: str = struct.field(pytree_node=False, default="")
    reward_schedule: str = struct.field(pytree_node=False, default="dynamic")
    obstacle_direction: str = struct.field(pytree_node=False, default="x")
    placement_rounds: int = struct.field(pytree_node=False, default=4)
    dynamics: str = struct.field(pytree_node=False, default="kinematic")
    substeps: int = struct.field(pytree_node=False, default=20)
    layout_slots: int = struct.field(pytree_node=False, default=0)
    reward_distance: str = struct.field(pytree_node=False, default="euclidean")
    geodesic_cells: int = struct.field(pytree_node=False, default=80)
    geodesic_margin: float = struct.field(pytree_node=False, default=0.0)
    geodesic_margin_cost: float = struct.field(pytree_node=False, default=2.0)
    memory_cells: int = struct.field(pytree_node=False, default=40)
    plan_cells: int = struct.field(pytree_node=False, default=80)
    plan_sweeps: int = struct.field(pytree_node=False, default=1)
    plan_window: int = struct.field(pytree_node=False, default=31)
    plan_inflate: int = struct.field(pytree_node=False, default=1)
    plan_inflate_cost: float = struct.field(pytree_node=False, default=0.0)
    residual: float = struct.field(pytree_node=False, default=0.0)
    residual_near: float = struct.field(pytree_node=False, default=0.0)
    residual_near_speed: bool = struct.field(pytree_node=False, default=False)
    residual_max: float = struct.field(pytree_node=False, default=0.0)
    residual_cost: float = struct.field(pytree_node=False, default=0.0)
    mover_penalty: float = struct.field(pytree_node=False, default=0.0)

    @property
    def may_move(self) -> jnp.ndarray:
        """Whether obstacles can move in some episode, () bool (traced)."""
        src = self if self.mix is None else self.mix.members
        return jnp.any(jnp.asarray(src.obstacle_speed) > 0) | jnp.any(
            jnp.asarray(src.obstacle_speed_max) > 0
        )

    @property
    def box_slots(self) -> int:
        """Box slots: the clutter's, then the layout's."""
        return self.max_boxes + self.layout_slots

    @property
    def max_obstacles(self) -> int:
        return self.max_cylinders + self.box_slots

    @property
    def observation_size(self) -> int:
        return observation_size(self.state_space, self.num_beams)


def observation_size(state_space: str, num_beams: int = 25) -> int:
    """Length of the observation: 31, 83 (and carrot), 155 or 100 for 25 beams."""
    if state_space == "baseline":
        return num_beams + 6
    if state_space in ("proposed", "carrot"):
        return 2 * num_beams + 1 + num_beams + 1 + 6
    if state_space == "memory":
        return observation_size("proposed", num_beams) + MEMORY_SIZE
    if state_space == "plan":
        return observation_size("proposed", num_beams) + PLAN_SIZE
    raise ValueError(f"state_space={state_space!r} is not one of {STATE_SPACES}")


def required_placement_rounds(params: EnvParams) -> int:
    """Rejection rounds needed so that an obstacle is misplaced with probability
    below ``params.placement_failure_rate``.

    One round draws a centre uniformly over ``obstacle_region``; it fails when the
    obstacle's surface comes within the start or goal clearance. The failing fraction
    of the region is measured on a fine grid for the largest obstacle (a box counts
    with its circumscribed radius, which over-estimates the failure and so errs on the
    safe side), then rounds = ceil(log(rate) / log(fraction)).

    Raises ValueError when no centre in the region is valid, or when the rounds would
    exceed 64 (the region is almost covered by the clearances).
    """
    extents = []
    if int(params.num_cylinders) > 0:
        extents.append(float(params.cylinder_radius))
    if int(params.num_boxes) > 0:
        extents.append(float(params.box_half_size) * math.sqrt(2.0))
    if not extents:
        return 1
    return _placement_rounds(
        tuple(np.asarray(params.obstacle_region, dtype=np.float64).tolist()),
        tuple(np.asarray(params.start, dtype=np.float64).tolist()),
        tuple(map(tuple, np.asarray(params.goals, dtype=np.float64).reshape(-1, 2).tolist())),
        max(extents),
        float(params.start_clearance),
        float(params.goal_clearance),
        float(params.placement_failure_rate),
        _keep_out_area(params, max(extents)),
    )


def _keep_out_area(params: EnvParams, extent: float) -> float:
    """The area (m^2) where a centre fails the layout's keep-outs (openings, doors, gaps)
    wherever they fall, on top of the start's and goal's (an upper bound)."""
    holes = keep_outs(params)
    return holes * math.pi * (float(params.layout_opening) / 2 + extent) ** 2


@functools.lru_cache(maxsize=256)
def _placement_rounds(
    region, start, goals, extent, start_clearance, goal_clearance, rate, keep_out=0.0
):
    """`required_placement_rounds` of plain values (a grid of 641k points: cached, since
    every `make_params` asks and the answer depends on these alone)."""
    region = np.asarray(region)
    x0, x1, y0, y1 = region
    n = 801
    xs, ys = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    centres = np.stack([xs.ravel(), ys.ravel()], axis=-1)
    start = np.asarray(start)
    bad = np.linalg.norm(centres - start, axis=-1) - extent < start_clearance
    # The goal is drawn per episode; the worst candidate goal sets the rounds.
    worst = 0.0
    for goal in np.asarray(goals):
        near_goal = np.linalg.norm(centres - goal, axis=-1) - extent < goal_clearance
        worst = max(worst, float(np.mean(bad | near_goal)))
    worst = min(1.0, worst + keep_out / ((x1 - x0) * (y1 - y0)))
    if worst >= 1.0:
        raise ValueError(
            "start_clearance/goal_clearance leave no valid place for an obstacle in "
            f"obstacle_region={region.tolist()}"
        )
    if worst == 0.0:
        return 1
    rounds = math.ceil(math.log(rate) / math.log(worst))
    if rounds > 64:
        raise ValueError(
            f"start_clearance/goal_clearance cover {worst:.1%} of obstacle_region="
            f"{region.tolist()}: placement would need {rounds} rejection rounds (max 64)"
        )
    return max(rounds, 1)


def check_relations(p: EnvParams, scenario: str) -> None:
    """Relations between fields; ValueError naming the first that does not hold."""
    bad = [a for a in filter(None, p.ablate.split(",")) if a not in ABLATIONS]
    if bad:
        raise ValueError(f"{scenario}: ablate={p.ablate!r}: {bad[0]!r} is not one of {ABLATIONS}")
    if p.ablate and p.state_space == "baseline":
        raise ValueError(
            f"{scenario}: ablate={p.ablate!r} applies to the proposed state (and to memory"
            " and plan, which extend it) only"
        )
    for name, lo, hi in (("min_active_fraction", 0, 1), ("memory_decay", 0, 1),
                         ("memory_cells", 2, 400), ("mover_penalty", 0, 100)):  # fmt: skip
        if not lo <= getattr(p, name) <= hi:
            raise ValueError(f"{scenario}: {name}={getattr(p, name)} must be in [{lo}, {hi}]")
    if not 0 < p.placement_failure_rate < 1:
        raise ValueError(f"{scenario}: placement_failure_rate must be in (0, 1)")
    check_plan(p, scenario)
    if p.range_min >= p.range_max:
        raise ValueError(f"{scenario}: range_min={p.range_min} must be below range_max")
    if p.num_beams < 2:
        raise ValueError(f"{scenario}: num_beams={p.num_beams} must be >= 2")
    region = np.asarray(p.obstacle_region)
    h = p.field_half_size
    if not (region[0] < region[1] and region[2] < region[3]):
        raise ValueError(f"{scenario}: obstacle_region={region.tolist()} must have min < max")
    if np.any(np.abs(region) > h):
        raise ValueError(
            f"{scenario}: obstacle_region={region.tolist()} leaves the field [-{h}, {h}]^2"
        )
    for name in ("start", "goals"):
        pts = np.asarray(getattr(p, name)).reshape(-1, 2)
        if np.any(np.abs(pts) >= h):
            raise ValueError(f"{scenario}: {name}={pts.tolist()} must lie inside the field")
    if p.r1 > p.r2:
        raise ValueError(f"{scenario}: r1={p.r1} must not exceed r2={p.r2}")
    if int(p.layout):
        check_layout(p, scenario)
