"""The config's schema: typed dataclasses whose defaults are the default run, and what a
config says about the program it compiles and the environment overrides it asks for."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

ALGOS = ("sac", "td3", "ddpg")
# train.eval_scenario that evaluates on episodes of the training mix itself.
MIX = "mix"


class ConfigError(ValueError):
    """A bad configuration; the message is one line naming the key."""


@dataclass
class EnvConfig:
    scenario: str = "train"
    num_envs: int = 32
    state_space: str = "proposed"
    reward_schedule: str = "dynamic"
    # E_max of the reward schedules, in episodes over all environments (ours for the
    # default run: about the number of episodes it completes; the paper used 400).
    episode_budget: float = 8000.0
    # How the UAV executes its command (ours): "kinematic" (exactly, SPEC 2) or "mjx" (a
    # rigid-body quadrotor in MuJoCo MJX under a velocity controller; navjax.mjx).
    dynamics: str = "kinematic"
    # Any further EnvParams field, by name (e.g. {max_steps: 300}).
    params: dict[str, Any] = field(default_factory=dict)
    # ours: train on a mix of scene families instead of `scenario`, e.g.
    # [{scenario: density-5, weight: 1}, {scenario: dynamic-5, weight: 1}]; each family
    # takes further EnvParams overrides of its own (see navjax.env.make_mixed_params).
    mix: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class AgentConfig:
    algo: str = "sac"
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    alpha_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    batch_size: int = 256
    buffer_size: int = 1_000_000
    init_alpha: float = 1.0
    target_entropy: float = -2.0
    policy_delay: int = 2
    target_noise: float = 0.2
    noise_clip: float = 0.5
    explore_noise: float = 0.1
    reward_scale: float = 1.0
    # ours: LayerNorm before each ReLU of the critics.
    critic_layer_norm: bool = False
    # ours: n-step returns (1: the one-step targets of SPEC 6).
    n_step: int = 5
    # ours, SAC only: CrossQ's critics (batch-normalised, no target network).
    crossq: bool = False
    # ours, SAC only: distributional critics, a histogram over this many bins of
    # [value_min, value_max] (reward-scaled return units) trained by HL-Gauss
    # cross-entropy; 0: scalar critics.
    critic_bins: int = 0
    value_min: float = -500.0
    value_max: float = 1500.0
    # ours, SAC only: a recurrent learner (navjax.agents.recurrent), a GRU of this many
    # units that the actor and the critics read; 0: feed-forward.
    gru: int = 0
    # With gru: positions trained per sampled sequence, and steps unrolled before them
    # without gradient from the hidden state stored in the replay.
    seq_len: int = 16
    burn_in: int = 8
    # ours, feed-forward SAC with train.guide only: the actor also imitates the guided
    # flights' actions, a behaviour-cloning term of this weight (in units of the batch's
    # mean |Q|; 0: off). With imitation_filter, only where the critics value the
    # guide's action above the actor's own (Nair et al. 2018's Q-filter).
    imitation: float = 0.0
    imitation_filter: bool = True


@dataclass
class TrainConfig:
    total_env_steps: int = 2_000_000
    # Stop at the end of the chunk in which this many episodes have ended (0: no limit).
    max_episodes: int = 0
    # Environment steps of uniformly random actions before the first update.
    learning_starts: int = 5000
    # Guided flights (ours): this share of the environments fly the plan follower
    # (navjax.env.nav_env.follow) instead of the policy, their transitions stored in the
    # replay like any other; the share falls linearly to none over the run's first
    # guide_steps env steps (0: it stays). Needs env.state_space "plan" or "carrot" and
    # no env.params.residual.
    guide: float = 0.0
    guide_steps: int = 0
    guide_movers: bool = True  # False: only episodes whose obstacles stand still
    # A curriculum of the proximity penalties (ours, navjax.training.curriculum): the
    # env's near_penalty and warn_penalty times penalty_from at the start, rising
    # linearly to their own values over the first penalty_steps env steps (0: none).
    penalty_from: float = 1.0
    penalty_steps: int = 0
    updates_per_iter: int = 2
    iters_per_chunk: int = 500
    # ours: the fresh episodes of a chunk's auto-resets (and of a fresh run's first
    # episodes) are drawn before it, this many (at most num_envs x (iters_per_chunk + 1)),
    # by a program of their own, and taken in order; a chunk that ends more episodes
    # starts the pool again. 0: each reset draws its episode inside the chunk.
    reset_pool: int = 512
    # Checkpoint every this many chunks (and always at the end); 0: only at the end.
    checkpoint_every: int = 20
    eval_episodes: int = 1000
    eval_scenario: str = "train"  # or "mix": episodes of the training mix (env.mix)
    eval_seed: int = 1_000_003
    # Held-out evaluation during training: every this many chunks (0: never), the
    # deterministic policy of each seed flies the same heldout_episodes episodes of
    # eval_scenario, drawn from eval_key(heldout_seed) (a stream apart from the final
    # evaluation's, which then confirms on fresh episodes).
    heldout_every: int = 4
    heldout_episodes: int = 200
    heldout_seed: int = 2_000_003
    # Stop once every seed's held-out Rs (%) reaches this (0: train to the end; needs
    # heldout_every > 0), or once training has run this many seconds (0: no budget).
    target_success: float = 95.0
    time_budget_s: float = 0.0
    # Data parallel over this many devices (environments and replay split, gradients
    # averaged; env.num_envs and agent.batch_size must divide by it); 0: as many of the
    # devices as divide both.
    devices: int = 1


@dataclass
class Config:
    name: str = "fast"
    seed: int = 0
    run_dir: str = "runs"
    env: EnvConfig = field(default_factory=EnvConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


# Fields that do not change the compiled training program or the state it carries: a
# run may be resumed with other values of these (a longer run, other evaluation).
_NOT_PROGRAM = (
    "name",
    "run_dir",
    "seed",
    "train.total_env_steps",
    "train.max_episodes",
    "train.checkpoint_every",
    "train.eval_episodes",
    "train.eval_scenario",
    "train.eval_seed",
    "train.heldout_every",
    "train.heldout_episodes",
    "train.heldout_seed",
    "train.target_success",
    "train.time_budget_s",
)


def program_identity(cfg: Config) -> dict:
    """The part of a config that decides the training program and its state: two
    configs that agree here compile the same program, and a checkpoint of one can be
    continued by the other."""
    data = to_dict(cfg)
    for dotted in _NOT_PROGRAM:
        *parents, leaf = dotted.split(".")
        node = data
        for p in parents:
            node = node[p]
        node.pop(leaf)
    return data


def observation_size(cfg: Config) -> int:
    """Length of the observation the config's agent sees."""
    from navjax.env.params import observation_size as size

    return size(cfg.env.state_space, int(cfg.env.params.get("num_beams", 25)))


# EnvParams fields that have a key of their own in EnvConfig.
_OWN_KEYS = ("state_space", "reward_schedule", "episode_budget", "dynamics")


def env_overrides(cfg: Config) -> dict[str, Any]:
    """The EnvParams overrides a config asks for (its scenario is separate)."""
    e = cfg.env
    return {
        **dict(e.params),
        "state_space": e.state_space,
        "reward_schedule": e.reward_schedule,
        "episode_budget": e.episode_budget,
        "dynamics": e.dynamics,
    }
