"""navjax as a Gymnasium environment (the optional ``gym`` extra: ``pip install
navjax[gym]``).

    import gymnasium as gym
    import navjax.gym  # registers the ids below

    env = gym.make("navjax/density-3-v0", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

One episode of the JAX environment (`navjax.env.NavEnv`), its ``reset`` and ``step``
jitted: the same observation (float32, the config's state space), action ((v, yaw
rate) commands in [-1, 1]^2), reward and episode end. ``terminated`` is a success or a
collision, ``truncated`` the timeout (through which a learner should bootstrap), and
``info["outcome"]`` names which. The reward's dynamic coefficients follow the
episodes ended so far (``env.episodes``, the counter E that navjax's trainer keeps;
``episode_budget=`` sets E_max), so a learner on this face sees the reward navjax
trains with. `NavJaxVectorEnv` steps ``num_envs`` of them as one
jitted batch (`navjax.env.VecEnv`) with Gymnasium's same-step autoreset: an episode
that ends returns the next one's first observation, its own last one in
``info["final_obs"]`` (where ``info["_final_obs"]``); ``gym.make_vec(id, num_envs=N)``
makes one. Ids: ``navjax/train-v0`` and one per paper scene
(``navjax/density-1-v0`` ... ``navjax/dynamic-5-v0``); ``navjax/nav-v0`` takes any
``scenario=`` name, and every id takes `EnvParams` overrides as keyword arguments
(``gym.make("navjax/train-v0", num_cylinders=10, state_space="baseline")``).
"""

from __future__ import annotations

from typing import Any

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as err:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "navjax.gym needs gymnasium: pip install 'navjax[gym]' (or gymnasium>=1.0)"
    ) from err

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from navjax.env.nav_env import COLLISION, OUTCOMES, SUCCESS, TIMEOUT
from navjax.env.observation import observation_bounds
from navjax.env.scenarios import PAPER_SCENES, make_env
from navjax.env.wrappers import VecEnv

_RESET = jax.jit(lambda env, key, params: env.reset(key, params), static_argnums=0)
_STEP = jax.jit(
    lambda env, key, state, action, params: env.step(key, state, action, params),
    static_argnums=0,
)


def _keys(np_random) -> tuple[jax.Array, jax.Array]:
    """The JAX keys of a reset, drawn from Gymnasium's seeded generator (the same seed,
    the same scenes and noise): the key the steps split from, and the reset's."""
    return jax.random.split(jax.random.key(int(np_random.integers(0, 2**31 - 1))))


class NavJaxEnv(gymnasium.Env):
    """One navjax episode at a time behind Gymnasium's API (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str = "train", render_mode: str | None = None, **overrides):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} must be one of {self.metadata['render_modes']}"
            )
        self.scenario = scenario
        self.render_mode = render_mode
        self._env, self._params = make_env(scenario, **overrides)
        if self._params.mix is not None:
            raise ValueError("navjax.gym: a mix of scene families is not supported")
        low, high = observation_bounds(self._params)
        self.observation_space = spaces.Box(np.asarray(low), np.asarray(high), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self._env.num_actions,), np.float32)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / float(self._params.dt))}
        self._key = None
        self._state = None
        self.episodes = 0  # episodes ended so far: the reward schedule's counter E

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._key, k = _keys(self.np_random)
        obs, self._state = _RESET(self._env, k, self._params)
        return np.asarray(obs, np.float32), {"outcome": OUTCOMES[0]}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action of shape {action.shape}, expected {self.action_space.shape}")
        self._key, k = jax.random.split(self._key)
        params = self._params.replace(episode=jnp.float32(self.episodes))
        obs, self._state, reward, _, info = _STEP(
            self._env, k, self._state, jnp.asarray(action), params
        )
        outcome = int(info["outcome"])
        terminated = outcome in (SUCCESS, COLLISION)
        truncated = outcome == TIMEOUT
        self.episodes += terminated or truncated
        return (
            np.asarray(obs, np.float32),
            float(reward),
            terminated,
            truncated,
            {"outcome": OUTCOMES[outcome]},
        )

    def render(self):
        if self.render_mode != "rgb_array" or self._state is None:
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib import patches

        from navjax.evaluation.plots import draw_scene

        state = jax.device_get(self._state)
        fig, ax = plt.subplots(figsize=(4, 4), dpi=64)
        draw_scene(ax, state.obstacles, float(self._params.field_half_size), show_motion=False)
        ax.add_patch(patches.Circle(np.asarray(state.pos), 0.25, fill=False, color="k"))
        ax.plot(*np.asarray(state.goal), marker="*", color="gold", mec="k", ms=10)
        ax.set_axis_off()
        fig.canvas.draw()
        frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        plt.close(fig)
        return frame


class NavJaxVectorEnv(VectorEnv):
    """``num_envs`` navjax episodes as one jitted batch, same-step autoreset."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 8, scenario: str = "train", **overrides):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs={num_envs} must be >= 1")
        single = NavJaxEnv(scenario, **overrides)
        self.scenario = scenario
        self.num_envs = int(num_envs)
        self._params = single._params
        self._vec = VecEnv(single._env, self.num_envs)
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._reset = jax.jit(self._vec.reset)
        self._step = jax.jit(self._vec.step)
        self._key = None
        self._state = None
        self.episodes = 0  # episodes ended so far, in all environments: the counter E

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._key, k = _keys(self.np_random)
        obs, self._state = self._reset(k, self._params)
        return np.asarray(obs, np.float32), {}

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, np.float32)
        if actions.shape != self.action_space.shape:
            raise ValueError(
                f"actions of shape {actions.shape}, expected {self.action_space.shape}"
            )
        self._key, k = jax.random.split(self._key)
        params = self._params.replace(episode=jnp.float32(self.episodes))
        obs, self._state, reward, done, info = self._step(
            k, self._state, jnp.asarray(actions), params
        )
        outcome = np.asarray(info["outcome"])
        done = np.asarray(done, bool)
        self.episodes += int(done.sum())
        infos = {
            "outcome": np.array([OUTCOMES[o] for o in outcome]),
            "_outcome": np.ones(self.num_envs, bool),
            "final_obs": np.asarray(info["next_obs"], np.float32),
            "_final_obs": done,
        }
        return (
            np.asarray(obs, np.float32),
            np.asarray(reward, np.float64),
            (outcome == SUCCESS) | (outcome == COLLISION),
            outcome == TIMEOUT,
            infos,
        )


def _register() -> None:
    for scenario in ("train", *PAPER_SCENES):
        env_id = f"navjax/{scenario}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(
                env_id,
                entry_point=NavJaxEnv,
                vector_entry_point=NavJaxVectorEnv,
                kwargs={"scenario": scenario},
            )
    if "navjax/nav-v0" not in gymnasium.registry:
        gymnasium.register(
            "navjax/nav-v0", entry_point=NavJaxEnv, vector_entry_point=NavJaxVectorEnv
        )


_register()
