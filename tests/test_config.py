"""Configs: the shipped YAML files, overrides, and one-line errors for bad values."""

from pathlib import Path

import pytest

from navjax import config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


RESULTS = CONFIGS.parent / "results" / "configs"
# What the settings added after results/ was made do when they are off: the behaviour
# of the code that made it.
ADDED_OFF = {
    ("agent", "critic_layer_norm"): False,
    ("agent", "n_step"): 1,
    ("agent", "crossq"): False,
    ("agent", "critic_bins"): 0,
    ("agent", "value_min"): -500.0,
    ("agent", "value_max"): 1500.0,
    ("train", "heldout_every"): 0,
    ("train", "heldout_episodes"): 200,
    ("train", "heldout_seed"): 2_000_003,
    ("train", "target_success"): 0,
    ("train", "time_budget_s"): 0,
    ("train", "devices"): 1,
    ("env", "dynamics"): "kinematic",
}


@pytest.mark.parametrize("name", sorted(p.stem for p in CONFIGS.glob("*.yaml")))
def test_shipped_configs_load(name):
    cfg = config.load(CONFIGS / f"{name}.yaml")
    assert cfg.name == name


def test_the_near_weight_generalist_is_the_residual_one_with_the_weight():
    near = config.to_dict(config.load(CONFIGS / "generalist-near.yaml"))
    base = config.to_dict(config.load(CONFIGS / "generalist-residual.yaml"))
    assert near["env"]["params"].pop("residual_near") == 1.0
    assert {**near, "name": "generalist-residual"} == base


def test_the_max_weight_generalist_is_the_residual_one_with_the_weight():
    grown = config.to_dict(config.load(CONFIGS / "generalist-max.yaml"))
    base = config.to_dict(config.load(CONFIGS / "generalist-residual.yaml"))
    assert grown["env"]["params"].pop("residual_max") == 2.0
    assert {**grown, "name": "generalist-residual"} == base


def test_the_plan_generalist_is_the_generalist_with_the_plan():
    plan = config.to_dict(config.load(CONFIGS / "generalist-plan.yaml"))
    base = config.to_dict(config.load(CONFIGS / "generalist.yaml"))
    assert plan["env"].pop("state_space") == "plan" and base["env"].pop("state_space") == "proposed"
    assert {**plan, "name": "generalist"} == base


def test_the_carrot_generalist_is_the_generalist_with_the_carrot_and_1m_steps():
    carrot = config.to_dict(config.load(CONFIGS / "generalist-carrot.yaml"))
    base = config.to_dict(config.load(CONFIGS / "generalist.yaml"))
    assert carrot["env"].pop("state_space") == "carrot"
    assert base["env"].pop("state_space") == "proposed"
    assert carrot["train"].pop("total_env_steps") == 1_000_000
    base["train"].pop("total_env_steps")
    assert {**carrot, "name": "generalist"} == base
    # The runs of docs/generalisation.md's carrot table trained this config.
    carrot = config.to_dict(config.load(CONFIGS / "generalist-carrot.yaml"))
    for run, name in (("generalist-carrot", "generalist-carrot"),
                      ("generalist-carrot-ft", "generalist-carrot-ft")):  # fmt: skip
        ran = config.to_dict(
            config.load(CONFIGS.parent / "results" / "carrot" / run / "config.yaml")
        )
        assert {**ran, "run_dir": "runs"} == {**carrot, "name": name}


def test_the_guided_generalist_is_the_carrot_one_guided_with_soft_penalties():
    guided = config.to_dict(config.load(CONFIGS / "generalist-guided.yaml"))
    base = config.to_dict(config.load(CONFIGS / "generalist-carrot.yaml"))
    assert guided["env"]["params"].pop("near_penalty") == 2.5
    assert guided["env"]["params"].pop("warn_penalty") == 1.0
    assert (guided["train"].pop("guide"), guided["train"].pop("guide_steps")) == (0.5, 500_000)
    assert (base["train"].pop("guide"), base["train"].pop("guide_steps")) == (0.0, 0)
    assert {**guided, "name": "generalist-carrot"} == base
    # The runs of docs/generalisation.md's guided table trained this config.
    guided = config.to_dict(config.load(CONFIGS / "generalist-guided.yaml"))
    ran = config.to_dict(
        config.load(RESULTS.parent / "guide" / "generalist-carrot-guided" / "config.yaml")
    )
    assert {**ran, "run_dir": "runs"} == {**guided, "name": "generalist-carrot-guided"}


def test_the_imitating_generalist_is_the_guided_one_with_the_papers_penalties():
    imitating = config.to_dict(config.load(CONFIGS / "generalist-imitation.yaml"))
    guided = config.to_dict(config.load(CONFIGS / "generalist-guided.yaml"))
    params = imitating["env"]["params"]
    assert (params.pop("near_penalty"), params.pop("warn_penalty")) == (25.0, 10.0)
    for key in ("near_penalty", "warn_penalty"):
        guided["env"]["params"].pop(key)
    agent = imitating["agent"]
    assert (agent.pop("imitation"), agent.pop("imitation_filter")) == (0.4, False)
    assert (guided["agent"].pop("imitation"), guided["agent"].pop("imitation_filter")) == (
        0.0,
        True,
    )
    assert imitating["train"].pop("guide_movers") is False
    assert guided["train"].pop("guide_movers") is True
    assert {**imitating, "name": "generalist-guided"} == guided
    # The runs of docs/generalisation.md's imitation table trained this config.
    imitating = config.to_dict(config.load(CONFIGS / "generalist-imitation.yaml"))
    folder = RESULTS.parent / "guide" / "generalist-guided-imitation-paper"
    ran = config.to_dict(config.load(folder / "config.yaml"))
    assert {**ran, "run_dir": "runs"} == {**imitating, "name": "generalist-guided-imitation-paper"}


def test_fast_yaml_is_the_default():
    assert config.to_dict(config.load(CONFIGS / "fast.yaml")) == config.to_dict(config.load())


def test_the_command_trains_the_quick_generalist(tmp_path, monkeypatch, capsys):
    from navjax import train as train_lib

    cfg = train_lib._config(train_lib._parser().parse_intermixed_args(["seed=3"]))
    quick = config.load(CONFIGS / "generalist-quick.yaml", ["seed=3"])
    assert cfg.name == "generalist-quick" and config.to_dict(cfg) == config.to_dict(quick)
    # Its recorded runs are this config's (results/quick/, seeds 0-2).
    for seed in range(3):
        ran = config.load(RESULTS.parent / "quick" / f"q-seed{seed}" / "config.yaml")
        mine = config.load(CONFIGS / "generalist-quick.yaml", [f"seed={seed}"])
        assert {**config.to_dict(ran), "name": "", "run_dir": ""} == {
            **config.to_dict(mine),
            "name": "",
            "run_dir": "",
        }
    # Without its file (navjax installed without configs/): one line, nothing trained.
    monkeypatch.setattr(train_lib, "DEFAULT_CONFIG", tmp_path / "gone.yaml")
    assert train_lib.main(["--no-progress", f"run_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "gone.yaml' is missing" in err and "pass --config" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", sorted(p.stem for p in RESULTS.glob("*.yaml")))
def test_the_configs_that_made_results_still_make_them(name):
    """configs/<model>.yaml resolves to the config results/configs/<model>.yaml recorded
    (seed aside), with every setting added since then off."""
    import yaml

    recorded = yaml.safe_load((RESULTS / f"{name}.yaml").read_text())
    shipped = config.to_dict(config.load(CONFIGS / f"{name}.yaml"))
    for section, values in recorded.items():
        if section == "seed":
            continue
        if not isinstance(values, dict):
            assert shipped[section] == values, section
            continue
        for key, value in values.items():
            assert shipped[section][key] == value, f"{section}.{key}"
    for (section, key), off in ADDED_OFF.items():
        if key not in recorded.get(section, {}):
            assert shipped[section][key] == off, f"{section}.{key}"


def test_a_base_file_is_read_first_and_errors_name_it(tmp_path):
    (tmp_path / "a.yaml").write_text("base: b.yaml\nname: a\nagent: {batch_size: 64}\n")
    (tmp_path / "b.yaml").write_text("name: b\nagent: {batch_size: 32, n_step: 3}\n")
    cfg = config.load(tmp_path / "a.yaml")
    assert (cfg.name, cfg.agent.batch_size, cfg.agent.n_step) == ("a", 64, 3)
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(config.ConfigError, match="its base files form a cycle"):
        config.load(tmp_path / "a.yaml")
    (tmp_path / "a.yaml").write_text("base: missing.yaml\n")
    with pytest.raises(config.ConfigError, match="missing.yaml' does not exist"):
        config.load(tmp_path / "a.yaml")


def test_the_six_models():
    models = {
        n: config.load(CONFIGS / f"{n}.yaml")
        for n in ("ours", "sac", "td3", "ddpg", "model1", "model2")
    }
    got = {n: (c.agent.algo, c.env.state_space, c.env.reward_schedule) for n, c in models.items()}
    assert got == {
        "ours": ("sac", "proposed", "dynamic"),
        "sac": ("sac", "baseline", "fixed"),
        "td3": ("td3", "baseline", "fixed"),
        "ddpg": ("ddpg", "baseline", "fixed"),
        "model1": ("sac", "proposed", "model1"),
        "model2": ("sac", "proposed", "model2"),
    }


def test_paper_settings():
    cfg = config.load(CONFIGS / "paper.yaml")
    assert (
        cfg.env.num_envs,
        cfg.train.max_episodes,
        cfg.agent.buffer_size,
        cfg.agent.batch_size,
        list(cfg.agent.hidden),
        cfg.env.episode_budget,
    ) == (1, 400, 10_000, 512, [256, 256], 400)
    assert (cfg.agent.gamma, cfg.agent.tau, cfg.agent.actor_lr) == (0.99, 0.005, 3e-4)


def test_overrides_apply_and_round_trip():
    cfg = config.load(
        CONFIGS / "td3.yaml",
        [
            "agent.batch_size=128",
            "env.num_envs=4",
            "seed=3",
            "env.params.max_steps=300",
            "agent.hidden=[64,64,64]",
        ],
    )
    assert (cfg.agent.batch_size, cfg.env.num_envs, cfg.seed) == (128, 4, 3)
    assert cfg.env.params == {"max_steps": 300} and list(cfg.agent.hidden) == [64, 64, 64]
    again = config.from_dict(config.to_dict(cfg))
    assert config.to_dict(again) == config.to_dict(cfg)


@pytest.mark.parametrize(
    "override,match",
    [
        ("agent.batchsize=3", r"agent.batchsize.*not in 'AgentConfig'"),
        ("train.epochs=3", r"train.epochs"),
        ("agent.batch_size=abc", r"agent.batch_size.*'abc'"),
        ("env.num_envs=0", r"env.num_envs=0 must be >= 1"),
        ("agent.buffer_size=-5", r"agent.buffer_size=-5 must be >= 1"),
        ("agent.batch_size=4096", r"agent.batch_size=4096 exceeds agent.buffer_size"),
        ("env.reward_schedule=greedy", r"env.reward_schedule='greedy' must be one of"),
        ("env.state_space=full", r"env.state_space='full' must be one of"),
        ("agent.algo=ppo", r"agent.algo='ppo' must be one of \('sac', 'td3', 'ddpg'\)"),
        ("env.scenario=forest", r"env.scenario='forest' must be one of train, density-1"),
        ("env.params.max_stepz=3", r"env.params: unknown parameter 'max_stepz'"),
        ("env.params.dt=-1", r"env.params: .*dt=-1.0 must be > 0"),
        ("train.total_env_steps=-1", r"train.total_env_steps=-1 must be >= 1"),
        ("agent.gamma=1.5", r"agent.gamma=1.5 must be in \(0, 1\]"),
        ("seed", r"override 'seed' is not of the form key=value"),
        ("agent.critic_bins=1", r"agent.critic_bins=1 must be 0 \(scalar critics\) or >= 2"),
        ("agent.value_max=-600", r"agent.value_min=-500.0 must be < agent.value_max=-600.0"),
        ("agent.crossq=true", r"agent.crossq=True is for agent.algo=sac, not 'td3'"),
        ("agent.critic_layer_norm=true", r"agent.crossq=true batch-renormalises the critics"),
        ("train.eval_scenario=mix", r"train.eval_scenario='mix' needs env.mix"),
        ("env.params.layout=maze", r"env.params: train: layout='maze' must be one of \('none'"),
        ("train.guide=1.5", r"train.guide=1.5 must be a share in \[0, 1\]"),
        ("train.guide=0.5", r"train.guide=0.5 flies the plan follower.*not 'proposed'"),
        ("train.guide=0.25", r"train.guide=0.25: with env.params.residual"),
        ("train.guide_steps=-1", r"train.guide_steps=-1 must be >= 0"),
        ("agent.imitation=-1", r"agent.imitation=-1.0 must be >= 0"),
        ("agent.imitation=0.5", r"agent.imitation=0.5 imitates the guided flights: set train"),
        ("agent.imitation=0.4", r"agent.imitation=0.4 is for the feed-forward SAC"),
        ("train.penalty_from=-0.5", r"train.penalty_from=-0.5 must be >= 0"),
        ("train.penalty_steps=-1", r"train.penalty_steps=-1 must be >= 0"),
        ("train.reset_pool=-1", r"train.reset_pool=-1 must be >= 0"),
        ("train.penalty_from=0.1", r"train.penalty_from=0.1 starts a curriculum: set train"),
    ],
)
def test_bad_values_give_one_line_errors(override, match):
    overrides = {
        "agent.batch_size=4096": ["agent.buffer_size=1000"],
        "agent.crossq=true": ["agent.algo=td3"],
        "agent.critic_layer_norm=true": ["agent.crossq=true"],
        "train.guide=0.25": ["env.state_space=plan", "env.params.residual=0.3"],
        "agent.imitation=0.4": ["env.state_space=carrot", "train.guide=0.5", "agent.algo=td3"],
    }.get(override, [])
    with pytest.raises(config.ConfigError, match=match) as info:
        config.load(CONFIGS / "ours.yaml", [*overrides, override])
    assert "\n" not in str(info.value)


def test_missing_file():
    with pytest.raises(config.ConfigError, match="does not exist"):
        config.load("no/such.yaml")


def test_evaluations_leave_out_the_training_only_reward_signal():
    from navjax.spec import resolve

    spec = resolve(config.load(CONFIGS / "generalist.yaml"))
    assert spec.params.reward_distance == "geodesic"
    assert "reward_distance" not in spec.eval_overrides
