"""The navigation environment: gymnax-style ``reset`` and ``step`` for one episode.

    obs, state = env.reset(key, params)
    obs, state, reward, done, info = env.step(key, state, action, params)

``step`` is a pure transition and never resets; `navjax.env.wrappers.VecEnv` runs
many environments with auto-reset. ``info["outcome"]`` is RUNNING, SUCCESS, COLLISION
or TIMEOUT; ``done`` is success, collision or timeout, and ``info["truncated"]`` marks
the timeout, through which a learner should bootstrap.

Order of one step (SPEC 2): sanitise the action and map it to (v_lin, v_yaw); turn,
then move with the new heading (or, with ``dynamics="mjx"``, fly the command as a
rigid-body quadrotor for one period); move the obstacles (reflecting at the field edges);
cast the LiDAR and measure the exact clearance at the new pose; decide the outcome
(a collision, including leaving the field, beats reaching the goal on the same step;
the timeout applies only when neither happened); compute the reward terms.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from navjax.env import (
    dynamics,
    follower,
    geodesic,
    geometry,
    memory,
    observation,
    plan,
    reward,
    scene,
)
from navjax.env.lidar import beam_angles, lidar, sense
from navjax.env.params import MIX_FIELDS, EnvParams
from navjax.env.state import EnvState

RUNNING, SUCCESS, COLLISION, TIMEOUT = 0, 1, 2, 3
OUTCOMES = ("running", "success", "collision", "timeout")


def episode_params(key: jax.Array, params: EnvParams) -> tuple[EnvParams, jnp.ndarray]:
    """The params of one episode of a mix: a family drawn by its weight, its
    `MIX_FIELDS` copied over ``params``, and the number of its own goals."""
    mix = params.mix
    k = jax.random.choice(key, mix.num_families, p=mix.weights)
    fields = {name: getattr(mix.members, name)[k] for name in MIX_FIELDS}
    return params.replace(**fields), mix.num_goals[k]


def _memory_start(pos, yaw, goal, beams, params):
    """The state's memory field at an episode's start: the map-like memory's grid, the
    plan's (``plan``, ``carrot``), or None."""
    if params.state_space == "memory":
        return memory.initial(pos, yaw, beams, params)
    if params.state_space in ("plan", "carrot"):
        return plan.initial(pos, yaw, goal, beams, params)
    return None


def _memory_next(state, pos, yaw, beams, params):
    """The state's memory field after a step to ``pos``, ``yaw`` with ``beams``."""
    if params.state_space in ("plan", "carrot"):
        return plan.update(state.memory, pos, yaw, state.goal, beams, params)
    return memory.update(state.memory, pos, yaw, beams, params)


def _corrected(state, action, params):
    """The command: ``action`` itself, or with ``params.residual`` (static) > 0 the plan
    follower's command at ``state`` plus ``action`` times the weight, clipped to
    [-1, 1]^2. The weight is ``residual``; with ``residual_near`` > 0 it rises linearly
    to 1 as the nearest beam's hit comes from ``residual_near`` metres to none; with
    ``residual_max`` > 0 each component's rises with that component's size, to
    ``residual_max`` at 1 (`residual_weight`)."""
    if params.residual <= 0:
        return action
    action = dynamics.sanitize_action(action)
    weight = residual_weight(state.beam_distances, params, action)
    return jnp.clip(follow(state, params) + weight * action, -1.0, 1.0)


def follow(state, params):
    """The plan follower's command (2,) at one environment's ``state``, read from the
    plan that ``state_space`` "plan" or "carrot" keeps in ``state.memory``."""
    rise = plan.read(state.memory, state.pos, state.yaw, state.goal, params)
    rise = rise[: plan.PLAN_DIRECTIONS]
    numbers = follower.FOLLOWER_NUMBERS
    return follower.follow(beam_angles(params), state.beam_distances, rise, **numbers)


def residual_weight(beams, params, action=None):
    """The weight of the policy's correction at a scan ``beams`` (m): ``residual``, or
    with ``residual_near`` > 0 rising linearly to 1 as the nearest hit nears; with
    ``residual_near_speed``, the speed's weight alone rises, to 2 (enough to stop the
    follower's full speed), and the yaw rate's stays ``residual``. With
    ``residual_max`` > 0, each component's weight rises linearly with the size of
    ``action``'s component, from ``residual`` at 0 to ``residual_max`` at 1: a small
    correction stays small, and the policy takes the command over by pushing hard."""
    if params.residual_max > 0:
        return params.residual + (params.residual_max - params.residual) * jnp.abs(action)
    if params.residual_near <= 0:
        return params.residual
    near = jnp.clip(1.0 - jnp.min(beams) / params.residual_near, 0.0, 1.0)
    if params.residual_near_speed:
        speed = params.residual + (2.0 - params.residual) * near
        return jnp.stack([speed, jnp.full_like(speed, params.residual)])
    return params.residual + (1.0 - params.residual) * near


def _charged(total, correction, params):
    """The step's reward less ``residual_cost`` times the squared size of the policy's
    correction (static: off at 0)."""
    if params.residual_cost <= 0:
        return total
    return total - params.residual_cost * jnp.sum(jnp.square(dynamics.sanitize_action(correction)))


def _mover_clearance(pos, obstacles, params):
    """The distance (m) from ``pos`` to the nearest moving obstacle's surface (1e3 for
    none), for ``params.mover_penalty`` (static; None when it is off)."""
    if params.mover_penalty <= 0:
        return None
    return geometry.clearance(pos, obstacles.replace(active=obstacles.moving))


def _moved(obstacles, params):
    """The obstacles one period on; static scenes skip the motion update (a real branch
    unless the params are batched)."""
    return jax.lax.cond(
        params.may_move,
        lambda o: scene.advance(o, params.dt, params.field_half_size),
        lambda o: o,
        obstacles,
    )


def _ways(state, pos, d_goal, params):
    """The goal distances before and after the step to ``pos`` that r_dis reads: straight,
    or around the obstacles with a geodesic field in the state."""
    if state.geo is None:
        return observation.goal_distance(state), d_goal
    before = geodesic.distance(state.geo, state.pos, state.goal, params)
    return before, geodesic.distance(state.geo, pos, state.goal, params)


def _ending(t, pos, clearance, d_goal, params):
    """(collision, success, timeout, outcome code) of the step that ends at ``pos`` as
    step ``t``."""
    left_field = jnp.any(jnp.abs(pos) > params.field_half_size)
    collision = (clearance < params.collision_clearance) | left_field
    success = (d_goal <= params.goal_radius) & ~collision
    timeout = (t >= params.max_steps) & ~collision & ~success
    outcome = jnp.where(
        collision, COLLISION, jnp.where(success, SUCCESS, jnp.where(timeout, TIMEOUT, RUNNING))
    ).astype(jnp.int32)
    return collision, success, timeout, outcome


def _one_env(state) -> None:
    """Refuse a batched state where the functions of one environment expect one."""
    if not isinstance(state, EnvState):
        hint = ": take one environment with state.env(i)" if hasattr(state, "env") else ""
        raise TypeError(
            f"expected the EnvState of one environment, got {type(state).__name__}{hint}"
        )


class NavEnv:
    """2-D LiDAR navigation among cylinders and boxes. Stateless: all state is explicit."""

    num_actions = 2

    # Stateless: every NavEnv is interchangeable, so compiled programs keyed on the
    # environment are shared between make_env calls.
    def __eq__(self, other) -> bool:
        return type(self) is type(other)

    def __hash__(self) -> int:
        return hash(type(self))

    def observation_size(self, params: EnvParams) -> int:
        return params.observation_size

    def reset(self, key: jax.Array, params: EnvParams) -> tuple[jnp.ndarray, EnvState]:
        """Start an episode: draw the goal, the heading and the obstacles (or take
        them from ``params.scene`` when it is set)."""
        if params.scene is not None:
            return self.reset_to(params.scene, params)
        k_goal, k_heading, k_scene = jax.random.split(key, 3)
        if params.mix is None:
            goal = params.goals[jax.random.randint(k_goal, (), 0, params.goals.shape[0])]
        else:
            # A side stream, so that unmixed scenes draw exactly as they did.
            params, num_goals = episode_params(jax.random.fold_in(key, 103), params)
            goal = params.goals[jax.random.randint(k_goal, (), 0, num_goals)]
        heading = params.start_heading + jax.random.uniform(
            k_heading, minval=-params.start_heading_spread, maxval=params.start_heading_spread
        )
        yaw = dynamics.wrap_angle(heading)
        obstacles, misplaced = scene.sample_obstacles(k_scene, params, goal)
        start = geometry.Scene(jnp.asarray(params.start, yaw.dtype), yaw, goal, obstacles)
        return self._start(start, misplaced, params)

    def reset_to(self, start: geometry.Scene, params: EnvParams) -> tuple[jnp.ndarray, EnvState]:
        """Start an episode from a given `Scene` (a scene file's, a suite's episode)."""
        heading = jnp.asarray(start.heading, jnp.float32)
        # A heading already in [-pi, pi) stays bit for bit (wrapping it again would move
        # it by a rounding step, and a suite's episodes must start exactly as stored).
        inside = (heading >= -jnp.pi) & (heading < jnp.pi)
        yaw = jnp.where(inside, heading, dynamics.wrap_angle(heading))
        return self._start(start.replace(heading=yaw), jnp.zeros((), jnp.int32), params)

    def _start(self, start: geometry.Scene, misplaced, params: EnvParams):
        yaw = start.heading
        pos = jnp.asarray(start.start, yaw.dtype)
        obstacles = start.obstacles
        goal = start.goal
        zero = jnp.zeros((), yaw.dtype)
        beams = lidar(pos, yaw, obstacles, params)
        state = EnvState(
            pos=pos,
            yaw=yaw,
            goal=goal.astype(yaw.dtype),
            t=jnp.zeros((), jnp.int32),
            obstacles=obstacles,
            v_lin=zero,
            v_yaw=zero,
            a_lin=zero,
            a_yaw=zero,
            beam_distances=beams,
            beam_delta=jnp.zeros(params.num_beams, yaw.dtype),
            yaw_delta=zero,
            path_length=zero,
            misplaced=misplaced,
            body=dynamics.initial_body(pos, yaw, params),
            geo=(
                geodesic.distance_field(obstacles, goal, params)
                if params.reward_distance == "geodesic"
                else None
            ),
            memory=_memory_start(pos, yaw, goal.astype(yaw.dtype), beams, params),
        )
        return observation.observe(state, params), state

    def step(self, key: jax.Array, state: EnvState, action: jnp.ndarray, params: EnvParams):
        """Advance one control period dt. ``key`` is unused: the dynamics are
        deterministic; it keeps the gymnax signature. With ``params.dynamics="mjx"``
        the command is flown by the quadrotor's controller, ``params.substeps`` MJX
        steps, and the LiDAR and clearance are measured at the body's planar pose."""
        del key
        _one_env(state)
        correction = action
        action = _corrected(state, action, params)
        v_lin, v_yaw = dynamics.action_to_velocity(action, params)
        a_lin, a_yaw = dynamics.accelerations(
            v_lin, v_yaw, state.v_lin, state.v_yaw, state.t == 0, params.dt
        )
        pos, yaw, body, flown = dynamics.move(
            state.pos, state.yaw, state.body, v_lin, v_yaw, params
        )
        obstacles = _moved(state.obstacles, params)
        beams, clearance = sense(pos, yaw, obstacles, params)
        d_goal = jnp.linalg.norm(state.goal - pos)
        t = state.t + 1
        collision, success, timeout, outcome = _ending(t, pos, clearance, d_goal, params)
        way_prev, way = _ways(state, pos, d_goal, params)
        terms = reward.reward_terms(
            prev_goal_distance=way_prev,
            goal_distance=way,
            success=success,
            collision=collision,
            beam_distances=beams,
            a_lin=a_lin,
            a_yaw=a_yaw,
            params=params,
            mover_clearance=_mover_clearance(pos, obstacles, params),
        )
        new_state = state.replace(
            pos=pos,
            yaw=yaw,
            t=t,
            obstacles=obstacles,
            v_lin=v_lin,
            v_yaw=v_yaw,
            a_lin=a_lin,
            a_yaw=a_yaw,
            beam_distances=beams,
            beam_delta=beams - state.beam_distances,
            yaw_delta=dynamics.wrap_angle(yaw - state.yaw),
            path_length=state.path_length + flown,
            body=body,
        )
        if state.memory is not None:
            new_state = new_state.replace(memory=_memory_next(state, pos, yaw, beams, params))
        info = {
            "outcome": outcome,
            "truncated": timeout,
            "clearance": clearance,
            "goal_distance": d_goal,
            **{name: getattr(terms, name) for name in terms.__dataclass_fields__},
        }
        done = collision | success | timeout
        total = _charged(terms.total(), correction, params)
        return observation.observe(new_state, params), new_state, total, done, info

    def lidar(self, state: EnvState, params: EnvParams) -> jnp.ndarray:
        """Raw beam distances (m), (num_beams,), at the state's pose and obstacles."""
        _one_env(state)
        return lidar(state.pos, state.yaw, state.obstacles, params)

    def observation(self, state: EnvState, params: EnvParams, normalize: bool = True):
        """The observation of ``state``; raw (unnormalised) values with normalize=False."""
        _one_env(state)
        return observation.observe(state, params, normalize)
