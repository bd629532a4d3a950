"""The config's values and the relations between them, checked before anything is
compiled or written: the first bad key raises `ConfigError` with one line naming it."""

from __future__ import annotations

from navjax.config.schema import _OWN_KEYS, ALGOS, MIX, Config, ConfigError, env_overrides


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


def validate(cfg: Config) -> None:
    """Check values and relations; raise ConfigError naming the first bad key."""
    _require(bool(cfg.name) and "/" not in cfg.name, f"name={cfg.name!r} must be a plain name")
    _require(cfg.seed >= 0, f"seed={cfg.seed} must be >= 0")
    _check_env(cfg)
    _check_agent(cfg)
    _check_train(cfg)
    _check_scenes(cfg)


def _check_env(cfg: Config) -> None:
    from navjax.env.params import DYNAMICS, REWARD_SCHEDULES, STATE_SPACES

    e = cfg.env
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


def _check_agent(cfg: Config) -> None:
    a = cfg.agent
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
    _check_sac_only(cfg)
    _check_recurrent(cfg)
    _require(a.policy_delay >= 1, f"agent.policy_delay={a.policy_delay} must be >= 1")
    for name in ("target_noise", "noise_clip", "explore_noise"):
        value = getattr(a, name)
        _require(value >= 0, f"agent.{name}={value} must be >= 0")


def _check_sac_only(cfg: Config) -> None:
    a = cfg.agent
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


def _check_recurrent(cfg: Config) -> None:
    a = cfg.agent
    _require(a.gru >= 0, f"agent.gru={a.gru} must be >= 0 (0: feed-forward)")
    if not a.gru:
        return
    _require(a.algo == "sac", f"agent.gru={a.gru} is for agent.algo=sac, not {a.algo!r}")
    for name, off in (("crossq", "false"), ("critic_bins", "0")):
        _require(
            not getattr(a, name),
            f"agent.gru={a.gru} takes scalar critics with targets: set agent.{name}={off}",
        )
    _require(a.seq_len >= 1, f"agent.seq_len={a.seq_len} must be >= 1")
    _require(a.burn_in >= 0, f"agent.burn_in={a.burn_in} must be >= 0")
    _require(
        a.batch_size >= a.seq_len,
        f"agent.batch_size={a.batch_size} must be >= agent.seq_len={a.seq_len} "
        "(a batch is batch_size // seq_len sequences)",
    )
    length = a.burn_in + a.seq_len + a.n_step - 1
    per_env = a.buffer_size // max(cfg.env.num_envs, 1)
    _require(
        per_env >= length,
        f"agent.buffer_size={a.buffer_size} holds {per_env} steps per environment, fewer "
        f"than a sampled sequence's {length} (burn_in + seq_len + n_step - 1)",
    )
    _require(
        cfg.train.devices == 1,
        f"agent.gru={a.gru} trains on one device: set train.devices=1",
    )


def _check_train(cfg: Config) -> None:
    t = cfg.train
    for name in ("total_env_steps", "iters_per_chunk", "heldout_episodes"):
        value = getattr(t, name)
        _require(value >= 1, f"train.{name}={value} must be >= 1")
    for name in (
        "max_episodes",
        "learning_starts",
        "guide_steps",
        "penalty_from",
        "penalty_steps",
        "reset_pool",
        "updates_per_iter",
        "checkpoint_every",
        "eval_episodes",
        "heldout_every",
        "time_budget_s",
    ):
        value = getattr(t, name)
        _require(value >= 0, f"train.{name}={value} must be >= 0")
    _require(
        0 <= t.target_success <= 100,
        f"train.target_success={t.target_success} must be a percentage in [0, 100]",
    )
    _require(
        not t.target_success or t.heldout_every > 0,
        f"train.target_success={t.target_success} needs train.heldout_every > 0 "
        "(it is judged on the held-out evaluation)",
    )
    _require(t.devices >= 0, f"train.devices={t.devices} must be >= 0 (0: all devices)")
    _require(
        t.penalty_from == 1 or t.penalty_steps > 0,
        f"train.penalty_from={t.penalty_from} starts a curriculum: set train.penalty_steps > 0",
    )
    _check_guide(cfg)
    if t.devices > 1:
        _check_split(cfg, t.devices)


def _check_guide(cfg: Config) -> None:
    t, a = cfg.train, cfg.agent
    _require(0 <= t.guide <= 1, f"train.guide={t.guide} must be a share in [0, 1]")
    _require(a.imitation >= 0, f"agent.imitation={a.imitation} must be >= 0")
    if a.imitation:
        _require(
            t.guide > 0,
            f"agent.imitation={a.imitation} imitates the guided flights: set train.guide > 0",
        )
        _require(
            a.algo == "sac" and not a.gru,
            f"agent.imitation={a.imitation} is for the feed-forward SAC: set agent.imitation=0",
        )
    if not t.guide:
        return
    _require(
        cfg.env.state_space in ("plan", "carrot"),
        f"train.guide={t.guide} flies the plan follower, which reads the plan: set "
        f"env.state_space to plan or carrot, not {cfg.env.state_space!r}",
    )
    _require(
        not env_overrides(cfg).get("residual"),
        f"train.guide={t.guide}: with env.params.residual the policy's zero action already "
        "flies the plan follower: set train.guide=0",
    )


def _check_scenes(cfg: Config) -> None:
    """Every scenario, scene file and mix the config names builds with its overrides."""
    from navjax.env import SCENARIO_NAMES, make_mixed_params, make_params
    from navjax.env.scene_file import is_scene_file

    e, t = cfg.env, cfg.train
    named = [("env.scenario", e.scenario), ("train.eval_scenario", t.eval_scenario)]
    if t.eval_scenario == MIX:
        _require(bool(e.mix), f"train.eval_scenario={MIX!r} needs env.mix (the families to draw)")
        named.pop()
    for where, scenario in named:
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
