"""A classical reference: DistBug (Kamon and Rivlin, 1997) on the same LiDAR, in JAX.

It flies what a learned policy flies: it reads the same observation (the beams, the
goal's distance and bearing), commands the same action in [-1, 1]^2 under the same
velocity limits, and keeps a small memory between steps. No map, no pose.

    bug = navjax.classical.bug(params)        # params: the scenario's EnvParams
    navjax.evaluate(bug, "wall", eval_key(0), 200)

Modes (``memory["mode"]``):

go       turn towards the goal and fly at it. When an obstacle lies on the way (a beam
         within ``sector`` of the goal's bearing reads under ``blocked`` m and under the
         goal's distance), follow its boundary, on the side where the beams read
         farther.
follow   keep the nearest surface at ``wall`` m on that side, moving along it; when
         nothing is in range, turn back towards the lost surface. Leave for go when the
         way to the goal is free up to the goal, or when d_goal - F <= best -
         ``step_back`` (DistBug's rule: F the free distance along the goal's bearing
         beyond the ``blocked`` stand-off, best the least goal distance seen since the
         boundary was met). A boundary followed ``detour`` m farther from the goal
         than the best is followed the other way, with twice the allowance: the
         field's edge is not seen, and a wall may run into it.

Bug algorithms with a range sensor reach every reachable goal given time; with a
240-degree LiDAR and a 500-step timeout this one does not always, and the measured
rates say how often it does (`benchmarks/generalise.py`).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

from navjax.env import EnvParams
from navjax.env.dynamics import wrap_angle
from navjax.env.follower import FOLLOWER_NUMBERS, follow, steer
from navjax.env.lidar import beam_angles
from navjax.env.observation import goal_index, observation_scales
from navjax.env.params import observation_size
from navjax.env.plan import PLAN_DIRECTIONS, PLAN_FIELDS, check_plan

GO, FOLLOW = 0, 1
# Fields that `bug` sets from the params, not from its numbers.
_SET = {"scales", "angles", "max_speed", "max_yaw_rate", "state_space", "num_beams", "name"}


@struct.dataclass
class Bug:
    """DistBug as a policy with memory: ``initial_carry(n)`` and ``step(carry, obs)``.
    Its numbers (m, rad) are pytree leaves; the layout of the observation is static."""

    scales: jnp.ndarray
    angles: jnp.ndarray
    max_speed: float
    max_yaw_rate: float
    blocked: float = 0.9
    wall: float = 0.6
    step_back: float = 0.3
    sector: float = 0.35
    turn_gain: float = 2.0
    detour: float = 3.0
    slow_turn: float = 2.0
    slow_ahead: float = 0.5
    state_space: str = struct.field(pytree_node=False, default="proposed")
    num_beams: int = struct.field(pytree_node=False, default=25)
    name: str = struct.field(pytree_node=False, default="bug")

    def initial_carry(self, n: int) -> dict:
        zeros = jnp.zeros(n)
        return {
            "mode": jnp.zeros(n, jnp.int32),
            "side": zeros + 1.0,
            "best": zeros + 1e3,
            "detour": zeros + self.detour,
        }

    def _read(self, obs):
        """Beams (n, B), goal distance (n,) and bearing (n,) from observations."""
        raw = obs * self.scales
        b = self.num_beams
        beams = raw[..., :b] if self.state_space == "baseline" else raw[..., 0 : 2 * b : 2]
        g = goal_index(self.state_space, b)
        return beams, raw[..., g], raw[..., g + 1]

    def step(self, carry: dict, obs: jnp.ndarray):
        """Actions (n, 2) and the new memory for observations (n, obs_size)."""
        beams, goal_dist, bearing = self._read(obs)
        theta = self.angles
        near_goal = jnp.abs(wrap_angle(theta[None, :] - bearing[:, None])) <= self.sector
        in_view = jnp.abs(bearing) <= theta[-1]
        free = jnp.where(in_view, jnp.min(jnp.where(near_goal, beams, 1e3), axis=-1), 0.0)
        free = jnp.minimum(free, 1e3)
        close = jnp.min(jnp.where(jnp.abs(theta) <= 1.0, beams, 1e3), axis=-1) < 0.75 * self.wall
        blocked = (in_view & (free < jnp.minimum(self.blocked, goal_dist))) | close
        mode, side, best, detour = carry["mode"], carry["side"], carry["best"], carry["detour"]
        # go -> follow, on the more open side of the goal's bearing.
        left = jnp.mean(jnp.where(theta[None, :] > bearing[:, None], beams, 0.0), axis=-1)
        right = jnp.mean(jnp.where(theta[None, :] < bearing[:, None], beams, 0.0), axis=-1)
        start = (mode == GO) & blocked
        side = jnp.where(start, jnp.where(left >= right, 1.0, -1.0), side)
        best = jnp.where(start, goal_dist, jnp.minimum(best, goal_dist))
        detour = jnp.where(start, self.detour, detour)
        # A boundary followed ``detour`` m farther from the goal than the best: follow it
        # the other way, with twice the allowance (the field's edge is not seen).
        back = (mode == FOLLOW) & (goal_dist > best + detour)
        side = jnp.where(back, -side, side)
        detour = jnp.where(back, 2.0 * detour, detour)
        # follow -> go: DistBug's leaving rule.
        # F counts beyond the stand-off at which a boundary is met (DistBug's F is the
        # free distance from the boundary; this one keeps ``blocked`` m from it).
        ahead = free - self.blocked
        leave = (
            (mode == FOLLOW)
            & in_view
            & ((free >= goal_dist) | (goal_dist - ahead <= best - self.step_back))
        )
        mode = jnp.where(start, FOLLOW, jnp.where(leave, GO, mode))
        target = jnp.where(mode == GO, bearing, self._along(beams, side))
        action = self._command(beams, target)
        return action, {"mode": mode, "side": side, "best": best, "detour": detour}

    def _along(self, beams, side):
        """Heading change that keeps the nearest surface at ``wall`` m on ``side``'s
        hand (+1: the surface on the right, turning left)."""
        theta = self.angles
        # Only that hand's half and the front: a surface on the other hand is not the one
        # being followed.
        mine = (side[:, None] * theta[None, :]) <= 0.35
        masked = jnp.where(mine, beams, 1e3)
        i = jnp.argmin(masked, axis=-1)
        nearest = jnp.minimum(jnp.take_along_axis(masked, i[:, None], -1)[:, 0], self.scales[0])
        phi = theta[i]
        err = jnp.clip((nearest - self.wall) * 1.5, -0.8, 0.8)
        tangent = wrap_angle(phi + side * (jnp.pi / 2 - err))
        lost = nearest >= self.scales[0] * 0.999  # nothing in range: turn back to it
        return jnp.where(lost, -side * 0.6, tangent)

    def _command(self, beams, target):
        """The action that turns by ``target`` and flies as fast as the way ahead allows."""
        return steer(self.angles, beams, target, self.turn_gain, self.slow_turn, self.slow_ahead)


def _plan_value(name: str, value, params: EnvParams):
    """A plan field's value as its type in ``params``; ValueError where it is not."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"plan_follower: {name}={value!r} is not a number") from None
    if isinstance(getattr(params, name), int):
        if not number.is_integer():
            raise ValueError(f"plan_follower: {name}={value!r} must be a whole number")
        return int(number)
    return number


def _numbers(who: str, numbers: dict, names) -> dict:
    """``numbers`` as floats; ValueError naming the first that ``who`` does not have."""
    unknown = sorted(set(numbers) - set(names))
    if unknown:
        raise ValueError(f"{who}: unknown number {unknown[0]!r}")
    return {k: float(v) for k, v in numbers.items()}


def bug(params: EnvParams, **numbers) -> Bug:
    """DistBug for the observation and limits of ``params``; ``numbers`` override its
    thresholds by name (blocked, wall, step_back, sector, turn_gain, detour, slow_turn,
    slow_ahead)."""
    names = [f.name for f in dataclasses.fields(Bug) if f.name not in _SET]
    return Bug(
        scales=observation_scales(params),
        angles=beam_angles(params),
        max_speed=float(params.max_speed),
        max_yaw_rate=float(params.max_yaw_rate),
        state_space=params.state_space,
        num_beams=int(params.num_beams),
        **_numbers("bug", numbers, names),
    )


@struct.dataclass
class PlanFollower:
    """A classical reference on ``state_space="plan"``: turn along the way planned on
    the map the LiDAR has built (`navjax.env.plan`) and fly as fast as the way ahead
    allows, turned off (by up to ``push`` rad) and slowed by a surface in front nearer
    than ``keep`` m. Feed-forward: the memory is the environment's map. Its numbers
    (m, rad) are pytree leaves."""

    scales: jnp.ndarray
    angles: jnp.ndarray
    keep: float = FOLLOWER_NUMBERS["keep"]
    push: float = FOLLOWER_NUMBERS["push"]
    turn_gain: float = FOLLOWER_NUMBERS["turn_gain"]
    slow_turn: float = FOLLOWER_NUMBERS["slow_turn"]
    slow_ahead: float = FOLLOWER_NUMBERS["slow_ahead"]
    num_beams: int = struct.field(pytree_node=False, default=25)
    state_space: str = struct.field(pytree_node=False, default="plan")
    name: str = struct.field(pytree_node=False, default="plan follower")
    env_fields: tuple = struct.field(pytree_node=False, default=())  # the plan's, by name

    def __call__(self, obs: jnp.ndarray) -> jnp.ndarray:
        """Actions (..., 2) for observations (..., 100)."""
        raw = obs * self.scales
        b = self.num_beams
        start = observation_size("proposed", b)
        rise = raw[..., start : start + PLAN_DIRECTIONS]
        numbers = {k: getattr(self, k) for k in FOLLOWER_NUMBERS}
        return follow(self.angles, raw[..., 0 : 2 * b : 2], rise, **numbers)


def plan_follower(params: EnvParams, **numbers) -> PlanFollower:
    """The plan follower for ``params`` (``state_space="plan"``); ``numbers`` override
    keep, push, turn_gain, slow_turn and slow_ahead by name, and the plan's own fields
    (`PLAN_FIELDS`), which it then flies under, as a policy flies under its run's."""
    if params.state_space != "plan":
        raise ValueError(f"plan_follower reads state_space='plan', not {params.state_space!r}")
    plan = {k: _plan_value(k, numbers.pop(k), params) for k in PLAN_FIELDS if k in numbers}
    checked = params.replace(**plan)
    check_plan(checked, "plan_follower")  # as the environment checks them
    return PlanFollower(
        scales=observation_scales(params),
        angles=beam_angles(params),
        num_beams=int(params.num_beams),
        env_fields=tuple((k, getattr(checked, k)) for k in plan),
        **_numbers("plan_follower", numbers, FOLLOWER_NUMBERS),
    )
