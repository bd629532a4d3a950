"""A plain NumPy implementation of the same environment, one episode at a time.

This is what one would write without JAX: NumPy arrays, beams x obstacles
broadcasting, a Python loop over environments. It exists as the baseline of
``benchmarks/throughput.py`` and as an independent check of the JAX step in the tests
(same state and action in, same observation, reward and outcome out). It follows
`navjax.env.nav_env` step for step but shares none of its code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from navjax.env.params import MIX_FIELDS, EnvParams

RUNNING, SUCCESS, COLLISION, TIMEOUT = 0, 1, 2, 3


@dataclass
class NumpyState:
    pos: np.ndarray
    yaw: float
    goal: np.ndarray
    t: int
    center: np.ndarray  # (N, 2)
    kind: np.ndarray  # (N,)
    size: np.ndarray  # (N,)
    angle: np.ndarray  # (N,)
    velocity: np.ndarray  # (N, 2)
    active: np.ndarray  # (N,)
    v_lin: float = 0.0
    v_yaw: float = 0.0
    a_lin: float = 0.0
    a_yaw: float = 0.0
    beams: np.ndarray | None = None
    beam_delta: np.ndarray | None = None
    yaw_delta: float = 0.0
    half_length: np.ndarray | None = None  # (N,); None: squares

    def lengths(self) -> np.ndarray:
        """Each box's half extent along its axis."""
        return self.size if self.half_length is None else self.half_length

    @classmethod
    def from_jax(cls, state) -> NumpyState:
        """Copy a single-environment `EnvState` into NumPy."""
        o = state.obstacles
        f = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
        return cls(
            pos=f(state.pos),
            yaw=float(state.yaw),
            goal=f(state.goal),
            t=int(state.t),
            center=f(o.center),
            kind=np.asarray(o.kind),
            size=f(o.size),
            half_length=f(o.half_length),
            angle=f(o.angle),
            velocity=f(o.velocity),
            active=np.asarray(o.active),
            v_lin=float(state.v_lin),
            v_yaw=float(state.v_yaw),
            a_lin=float(state.a_lin),
            a_yaw=float(state.a_yaw),
            beams=f(state.beam_distances),
            beam_delta=f(state.beam_delta),
            yaw_delta=float(state.yaw_delta),
        )


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


class NumpyNavEnv:
    """The navigation environment in NumPy for one set of `EnvParams`."""

    def __init__(self, params: EnvParams):
        self.p = params
        n = params.num_beams
        self.theta = np.linspace(-params.fov / 2, params.fov / 2, n)

    # Geometry -------------------------------------------------------------------
    def lidar(self, pos, yaw, s: NumpyState) -> np.ndarray:
        p = self.p
        psi = yaw + self.theta
        u = np.stack([np.cos(psi), np.sin(psi)], axis=-1)  # (B, 2)
        rel = s.center - pos  # (N, 2)
        best = np.full(len(psi), np.inf)
        cyl = s.active & (s.kind == 0)
        if cyl.any():
            f, r = rel[cyl], s.size[cyl]
            b = u @ f.T  # (B, Nc)
            e = u[:, :1] * f[:, 1] - u[:, 1:] * f[:, 0]
            disc = r**2 - e**2
            root = np.sqrt(np.maximum(disc, 0.0))
            t = np.where((disc >= 0) & (b + root >= 0), np.maximum(b - root, 0.0), np.inf)
            best = np.minimum(best, t.min(axis=1))
        box = s.active & (s.kind == 1)
        if box.any():
            c, sn = np.cos(s.angle[box]), np.sin(s.angle[box])
            hx, h = s.lengths()[box], s.size[box]
            o = -rel[box]
            ox, oy = o[:, 0] * c + o[:, 1] * sn, o[:, 1] * c - o[:, 0] * sn
            vx = u[:, :1] * c + u[:, 1:] * sn
            vy = u[:, 1:] * c - u[:, :1] * sn
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (-hx - ox) / vx, (hx - ox) / vx
                t3, t4 = (-h - oy) / vy, (h - oy) / vy
            # A ray parallel to a slab is inside it for all t, or never.
            inx = np.abs(ox) <= hx
            iny = np.abs(oy) <= h
            lo_x = np.where(vx == 0, np.where(inx, -np.inf, np.inf), np.minimum(t1, t2))
            hi_x = np.where(vx == 0, np.where(inx, np.inf, -np.inf), np.maximum(t1, t2))
            lo_y = np.where(vy == 0, np.where(iny, -np.inf, np.inf), np.minimum(t3, t4))
            hi_y = np.where(vy == 0, np.where(iny, np.inf, -np.inf), np.maximum(t3, t4))
            near, far = np.maximum(lo_x, lo_y), np.minimum(hi_x, hi_y)
            t = np.where((near <= far) & (far >= 0), np.maximum(near, 0.0), np.inf)
            best = np.minimum(best, t.min(axis=1))
        return np.clip(best, p.range_min, p.range_max)

    @staticmethod
    def surface(point, center, kind, size, angle, half_length=None) -> np.ndarray:
        """Signed distance from ``point`` to each obstacle surface, (N,)."""
        rel = point - center
        d = np.linalg.norm(rel, axis=1) - size
        c, sn = np.cos(angle), np.sin(angle)
        hx = size if half_length is None else half_length
        qx = np.abs(rel[:, 0] * c + rel[:, 1] * sn) - hx
        qy = np.abs(rel[:, 1] * c - rel[:, 0] * sn) - size
        box = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
        return np.where(kind == 0, d, box)

    def clearance(self, pos, s: NumpyState) -> float:
        d = self.surface(pos, s.center, s.kind, s.size, s.angle, s.lengths())[s.active]
        return float(d.min()) if d.size else 1e3

    # Episode --------------------------------------------------------------------
    def reset(self, rng: np.random.Generator) -> tuple[np.ndarray, NumpyState]:
        p = self.p
        goals = np.asarray(p.goals, dtype=np.float64).reshape(-1, 2)
        if p.mix is not None:
            w = np.asarray(p.mix.weights, np.float64)
            k = rng.choice(len(w), p=w / w.sum())
            member = {name: np.asarray(getattr(p.mix.members, name))[k] for name in MIX_FIELDS}
            p = p.replace(**member)
            goals = np.asarray(p.goals, dtype=np.float64)[: int(p.mix.num_goals[k])]
        goal = goals[rng.integers(len(goals))]
        spread = float(p.start_heading_spread)
        yaw = _wrap(float(p.start_heading) + rng.uniform(-spread, spread))
        nc, nb = p.max_cylinders, p.max_boxes
        kind = np.r_[np.zeros(nc, int), np.ones(nb, int)]
        size = np.r_[np.full(nc, p.cylinder_radius), np.full(nb, p.box_half_size)]
        nums = np.array([p.num_cylinders, p.num_boxes])
        lows = np.ceil(p.min_active_fraction * nums).astype(int)
        counts = np.minimum(
            lows + np.floor(rng.uniform(size=2) * (nums - lows + 1)).astype(int), nums
        )
        active = np.r_[np.arange(nc) < counts[0], np.arange(nb) < counts[1]]
        angle = np.where(kind == 1, rng.uniform(0, p.box_angle_max, len(kind)), 0.0)
        x0, x1, y0, y1 = np.asarray(p.obstacle_region, dtype=np.float64)
        start = np.asarray(p.start, dtype=np.float64)
        s = NumpyState(
            pos=start,
            yaw=yaw,
            goal=goal,
            t=0,
            center=np.zeros((len(kind), 2)),
            kind=kind,
            size=size,
            angle=angle,
            velocity=np.zeros((len(kind), 2)),
            active=active.copy(),
        )
        placed = np.zeros(len(kind), bool)
        for _ in range(p.placement_rounds):
            todo = ~placed
            s.center[todo] = rng.uniform([x0, y0], [x1, y1], (todo.sum(), 2))
            geom = (s.center, kind, size, angle)
            placed = (self.surface(start, *geom) >= p.start_clearance) & (
                self.surface(goal, *geom) >= p.goal_clearance
            )
        s.active &= placed
        speed = p.obstacle_speed + max(p.obstacle_speed_max - p.obstacle_speed, 0) * rng.uniform()
        if p.obstacle_direction == "x":
            s.velocity[:, 0] = speed * rng.choice([-1.0, 1.0], len(kind))
        else:
            h = rng.uniform(-math.pi, math.pi, len(kind))
            s.velocity = speed * np.stack([np.cos(h), np.sin(h)], axis=1)
        s.beams = self.lidar(start, yaw, s)
        s.beam_delta = np.zeros(p.num_beams)
        return self.observe(s), s

    def step(self, s: NumpyState, action):
        p = self.p
        a = np.clip(np.nan_to_num(np.asarray(action, dtype=np.float64), nan=0.0), -1, 1)
        v_lin = 0.5 * p.max_speed * (a[0] + 1.0)
        v_yaw = p.max_yaw_rate * a[1]
        a_lin = 0.0 if s.t == 0 else (v_lin - s.v_lin) / p.dt
        a_yaw = 0.0 if s.t == 0 else (v_yaw - s.v_yaw) / p.dt
        yaw = _wrap(s.yaw + v_yaw * p.dt)
        pos = s.pos + v_lin * p.dt * np.array([math.cos(yaw), math.sin(yaw)])
        center, velocity = s.center, s.velocity
        if bool(p.may_move):
            h = p.field_half_size
            center = center + velocity * p.dt
            over, under = center > h, center < -h
            center = np.where(over, 2 * h - center, np.where(under, -2 * h - center, center))
            velocity = np.where(over | under, -velocity, velocity)
        new = replace(
            s,
            pos=pos,
            yaw=yaw,
            t=s.t + 1,
            center=center,
            velocity=velocity,
            v_lin=v_lin,
            v_yaw=v_yaw,
            a_lin=a_lin,
            a_yaw=a_yaw,
        )
        beams = self.lidar(pos, yaw, new)
        new.beam_delta = beams - s.beams
        new.beams = beams
        new.yaw_delta = _wrap(yaw - s.yaw)
        clearance = self.clearance(pos, new)
        d_prev = float(np.linalg.norm(s.goal - s.pos))
        d_goal = float(np.linalg.norm(s.goal - pos))
        left = bool(np.any(np.abs(pos) > p.field_half_size))
        collision = clearance < p.collision_clearance or left
        success = d_goal <= p.goal_radius and not collision
        timeout = new.t >= p.max_steps and not (collision or success)
        outcome = (
            COLLISION if collision else SUCCESS if success else TIMEOUT if timeout else RUNNING
        )

        eps1, eps2, eps3 = self.coefficients(float(p.episode))
        m = beams.min()
        crash = (
            p.collision_penalty
            if collision
            else p.near_penalty
            if m < p.near_distance
            else p.warn_penalty
            if m < p.warn_distance
            else 0.0
        )
        terms = {
            "r_dis": eps1 * (d_prev - d_goal),
            "r_arr": p.arrival_reward if success else 0.0,
            "r_cra": -eps2 * crash,
            "r_laser": -float(np.sum((1 - beams / p.range_max) ** 4)),
            "r_step": -eps3,
            "r_lin": -p.lin_accel_weight * abs(a_lin),
            "r_yaw": -p.yaw_accel_weight * abs(a_yaw),
        }
        info = {"outcome": outcome, "truncated": timeout, "clearance": clearance, **terms}
        return self.observe(new), new, sum(terms.values()), outcome != RUNNING, info

    def coefficients(self, episode: float):
        p = self.p
        mid = 0.5 * (p.r1 + p.r2)
        if p.reward_schedule == "dynamic":
            q = min(max(2 * episode / p.episode_budget, 0.0), 1.0)
            return p.r1 + (p.r2 - p.r1) * q, 0.5 + 0.5 * q, 1 - 0.5 * q
        if p.reward_schedule in ("model1", "fixed"):
            return mid, 1.0, 0.5
        return mid, 0.5, 1.0

    def observe(self, s: NumpyState, normalize: bool = True) -> np.ndarray:
        p = self.p
        rel = s.goal - s.pos
        d_goal = float(np.linalg.norm(rel))
        beta = _wrap(math.atan2(rel[1], rel[0]) - s.yaw)
        diag = 2 * math.sqrt(2) * p.field_half_size
        tail = np.array([s.v_lin, s.v_yaw, s.a_lin, s.a_yaw, d_goal, beta])
        tail_scale = np.array(
            [
                p.max_speed,
                p.max_yaw_rate,
                p.max_speed / p.dt,
                2 * p.max_yaw_rate / p.dt,
                diag,
                math.pi,
            ]
        )
        r, n = p.range_max, p.num_beams
        if p.state_space == "baseline":
            values = np.r_[s.beams, tail]
            scales = np.r_[np.full(n, r), tail_scale]
        else:
            pairs = np.stack([s.beams, self.theta], axis=1).ravel()
            pair_scale = np.tile([r, math.pi], n)
            values = np.r_[pairs, s.yaw, s.beam_delta, s.yaw_delta, tail]
            scales = np.r_[pair_scale, math.pi, np.full(n, r), math.pi, tail_scale]
        return values / scales if normalize else values
