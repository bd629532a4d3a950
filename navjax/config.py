"""Typed training configuration: YAML file + ``key=value`` overrides, validated.

The dataclasses below are the schema and their defaults are what
``python -m navjax.train`` trains: the paper's proposed model (SAC, proposed state,
dynamic reward) with navjax's fast recipe, stopped at a held-out success rate of 95%
(``configs/fast.yaml`` repeats them for reading). The paper's models train with the
settings of ``configs/ours.yaml``, which made ``results/``. OmegaConf checks keys and
types when a YAML file or an override is merged; `validate` then checks values and
the relations between them, including every environment override, before anything
is compiled or written. Every problem surfaces as a `ConfigError` whose message is a
single line that names the key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import MISSING, DictConfig, OmegaConf  # noqa: F401
from omegaconf.errors import OmegaConfBaseException

ALGOS = ("sac", "td3", "ddpg")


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


@dataclass
class TrainConfig:
    total_env_steps: int = 2_000_000
    # Stop at the end of the chunk in which this many episodes have ended (0: no limit).
    max_episodes: int = 0
    # Environment steps of uniformly random actions before the first update.
    learning_starts: int = 5000
    updates_per_iter: int = 2
    iters_per_chunk: int = 500
    # Checkpoint every this many chunks (and always at the end); 0: only at the end.
    checkpoint_every: int = 20
    eval_episodes: int = 1000
    eval_scenario: str = "train"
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


def _one_line(err: Exception) -> str:
    msg = str(err).strip().splitlines()
    head = msg[0] if msg else type(err).__name__
    key = getattr(err, "full_key", None)
    return f"{key}: {head}" if key and key not in head else head


def _yaml(path: Path):
    """A config file's YAML as OmegaConf reads it; ConfigError, one line, for a file
    that cannot be read, is not YAML (or uses a tag such as ``!!python/object``) or does
    not hold a mapping."""
    import yaml

    where = f"config file {str(path)!r}"
    try:
        data = OmegaConf.load(path)
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{where} cannot be read ({type(err).__name__}: {err})") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or type(err).__name__
        raise ConfigError(f"{where} is not valid YAML{at}: {problem}") from None
    if not isinstance(data, DictConfig):
        raise ConfigError(f"{where} must hold a mapping of keys (such as train: ...)")
    return data


def _read(path: Path, seen: tuple[Path, ...] = ()):
    """A YAML file's values over those of the file its ``base`` key names (a path
    relative to it), recursively."""
    if path.is_dir():
        raise ConfigError(f"config file {str(path)!r} is a directory")
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    if path.resolve() in seen:
        raise ConfigError(f"config file {str(path)!r}: its base files form a cycle")
    data = _yaml(path)
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"config file {str(path)!r}: base={base!r} must be a file name")
    parent = _read(path.parent / base, (*seen, path.resolve()))
    return OmegaConf.merge(parent, data)


def load(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """The config of a YAML file (or the defaults) with ``key=value`` overrides applied.
    A file may start from another: ``base: ours.yaml`` (relative to it) takes that
    file's values, and the file's own replace them.

    Raises ConfigError, naming the key, for an unknown key, a wrong type, or a bad value.
    """
    schema = OmegaConf.structured(Config)
    try:
        merged = schema
        if path is not None:
            merged = OmegaConf.merge(merged, _read(Path(path)))
        bad = [o for o in overrides if "=" not in o]
        if bad:
            raise ConfigError(f"override {bad[0]!r} is not of the form key=value")
        if overrides:
            merged = OmegaConf.merge(merged, OmegaConf.from_dotlist(list(overrides)))
        cfg = OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line(err)) from None
    except TypeError as err:  # e.g. a dotted override into a list
        raise ConfigError(f"{_one_line(err)} (a list, such as env.mix, is set whole)") from None
    validate(cfg)
    return cfg


def to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


def to_yaml(cfg: Config) -> str:
    return OmegaConf.to_yaml(OmegaConf.structured(cfg))


def from_dict(data: dict) -> Config:
    try:
        cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(Config), data))
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line(err)) from None
    validate(cfg)
    return cfg


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


def validate(cfg: Config) -> None:
    """Check values and relations; raise ConfigError naming the first bad key."""
    from navjax.env import SCENARIO_NAMES, make_mixed_params, make_params
    from navjax.env.params import DYNAMICS, REWARD_SCHEDULES, STATE_SPACES
    from navjax.env.scene_file import is_scene_file

    a, e, t = cfg.agent, cfg.env, cfg.train
    _require(bool(cfg.name) and "/" not in cfg.name, f"name={cfg.name!r} must be a plain name")
    _require(cfg.seed >= 0, f"seed={cfg.seed} must be >= 0")
    _require(e.num_envs >= 1, f"env.num_envs={e.num_envs} must be >= 1")
    _require(
        e.state_space in STATE_SPACES,
        f"env.state_space={e.state_space!r} must be one of {STATE_SPACES}",
    )
    _require(
        e.reward_schedule in REWARD_SCHEDULES,
        f"env.reward_schedule={e.reward_schedule!r} must be one of {REWARD_SCHEDULES}",
    )
    _require(e.episode_budget > 0, f"env.episode_budget={e.episode_budget} must be > 0")
    _require(e.dynamics in DYNAMICS, f"env.dynamics={e.dynamics!r} must be one of {DYNAMICS}")
    for key in _OWN_KEYS:
        _require(key not in e.params, f"env.params.{key}: set env.{key} instead")
    _require(a.algo in ALGOS, f"agent.algo={a.algo!r} must be one of {ALGOS}")
    _require(
        len(a.hidden) >= 1 and all(h >= 1 for h in a.hidden),
        f"agent.hidden={list(a.hidden)} must be a non-empty list of positive sizes",
    )
    for name in ("actor_lr", "critic_lr", "alpha_lr", "tau", "init_alpha", "reward_scale"):
        value = getattr(a, name)
        _require(value > 0, f"agent.{name}={value} must be > 0")
    _require(0 < a.gamma <= 1, f"agent.gamma={a.gamma} must be in (0, 1]")
    _require(a.tau <= 1, f"agent.tau={a.tau} must be <= 1")
    _require(a.batch_size >= 1, f"agent.batch_size={a.batch_size} must be >= 1")
    _require(a.buffer_size >= 1, f"agent.buffer_size={a.buffer_size} must be >= 1")
    _require(
        a.batch_size <= a.buffer_size,
        f"agent.batch_size={a.batch_size} exceeds agent.buffer_size={a.buffer_size}",
    )
    _require(1 <= a.n_step <= 64, f"agent.n_step={a.n_step} must be in [1, 64]")
    for name in ("crossq", "critic_bins"):
        _require(
            a.algo == "sac" or not getattr(a, name),
            f"agent.{name}={getattr(a, name)} is for agent.algo=sac, not {a.algo!r}",
        )
    _require(
        not (a.crossq and a.critic_layer_norm),
        "agent.crossq=true batch-renormalises the critics: set agent.critic_layer_norm=false",
    )
    _require(
        a.critic_bins == 0 or a.critic_bins >= 2,
        f"agent.critic_bins={a.critic_bins} must be 0 (scalar critics) or >= 2",
    )
    _require(
        a.value_min < a.value_max,
        f"agent.value_min={a.value_min} must be < agent.value_max={a.value_max}",
    )
    _require(a.policy_delay >= 1, f"agent.policy_delay={a.policy_delay} must be >= 1")
    for name in ("target_noise", "noise_clip", "explore_noise"):
        value = getattr(a, name)
        _require(value >= 0, f"agent.{name}={value} must be >= 0")
    _require(t.total_env_steps >= 1, f"train.total_env_steps={t.total_env_steps} must be >= 1")
    _require(t.max_episodes >= 0, f"train.max_episodes={t.max_episodes} must be >= 0")
    _require(t.learning_starts >= 0, f"train.learning_starts={t.learning_starts} must be >= 0")
    _require(t.updates_per_iter >= 0, f"train.updates_per_iter={t.updates_per_iter} must be >= 0")
    _require(t.iters_per_chunk >= 1, f"train.iters_per_chunk={t.iters_per_chunk} must be >= 1")
    _require(t.checkpoint_every >= 0, f"train.checkpoint_every={t.checkpoint_every} must be >= 0")
    _require(t.eval_episodes >= 0, f"train.eval_episodes={t.eval_episodes} must be >= 0")
    _require(t.heldout_every >= 0, f"train.heldout_every={t.heldout_every} must be >= 0")
    _require(t.heldout_episodes >= 1, f"train.heldout_episodes={t.heldout_episodes} must be >= 1")
    _require(
        0 <= t.target_success <= 100,
        f"train.target_success={t.target_success} must be a percentage in [0, 100]",
    )
    _require(
        not t.target_success or t.heldout_every > 0,
        f"train.target_success={t.target_success} needs train.heldout_every > 0 "
        "(it is judged on the held-out evaluation)",
    )
    _require(t.time_budget_s >= 0, f"train.time_budget_s={t.time_budget_s} must be >= 0")
    _require(t.devices >= 0, f"train.devices={t.devices} must be >= 0 (0: all devices)")
    if t.devices > 1:
        _check_split(cfg, t.devices)
    for where, scenario in (("env.scenario", e.scenario), ("train.eval_scenario", t.eval_scenario)):
        scene_file = is_scene_file(scenario)
        _require(
            scenario in SCENARIO_NAMES or scene_file,
            f"{where}={scenario!r} must be one of {', '.join(SCENARIO_NAMES)} "
            "or a scene file (.yaml)",
        )
        try:
            make_params(scenario, **env_overrides(cfg))
        except ValueError as err:
            raise ConfigError(f"{where}: {err}" if scene_file else f"env.params: {err}") from None
    if e.mix:
        try:
            make_mixed_params(e.mix, **env_overrides(cfg))
        except ValueError as err:
            raise ConfigError(f"env.{err}") from None


def _check_split(cfg: Config, devices: int) -> None:
    e, a = cfg.env, cfg.agent
    for key, value in (("env.num_envs", e.num_envs), ("agent.batch_size", a.batch_size)):
        _require(
            value % devices == 0,
            f"{key}={value} must divide by the {devices} devices of train.devices",
        )


def resolve_devices(cfg: Config) -> int:
    """The number of devices a run spreads over: train.devices, or for 0 the most of
    the devices JAX sees that env.num_envs and agent.batch_size divide by. ConfigError
    when there are not that many, or when the batch does not split over them."""
    import jax

    have = jax.device_count()
    if cfg.train.devices == 0:
        e, a = cfg.env, cfg.agent
        return max(d for d in range(1, have + 1) if e.num_envs % d == 0 == a.batch_size % d)
    want = cfg.train.devices
    _require(
        want <= have,
        f"train.devices={cfg.train.devices} exceeds the {have} devices JAX sees "
        f"({jax.default_backend()})",
    )
    if want > 1:
        _check_split(cfg, want)
    return want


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


def make_train_env(cfg: Config):
    """``env, params`` of the scenes the config trains on: its mix, or its scenario."""
    from navjax.env.scenarios import make_env, make_mixed_env

    if cfg.env.mix:
        return make_mixed_env(cfg.env.mix, **env_overrides(cfg))
    return make_env(cfg.env.scenario, **env_overrides(cfg))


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
