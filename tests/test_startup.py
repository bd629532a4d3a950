"""benchmarks/startup.py's list of a run's programs, for a run on a scenario and on a mix,
with and without the episode pool."""

from navjax import config


def test_the_programs_of_a_run_on_a_mix_include_its_evaluation(load_benchmark):
    startup = load_benchmark("startup")
    names = lambda cfg: [name for name, _, _ in startup.run_programs(cfg)]  # noqa: E731
    mix = config.load(
        "configs/generalist.yaml",
        ["env.num_envs=2", "train.eval_episodes=8", "train.heldout_episodes=8"],
    )
    assert mix.train.eval_scenario == config.MIX
    assert names(mix)[:4] == ["init", "pool", "chunk", "evaluation (8 episodes)"]
    smoke = config.load("configs/smoke.yaml", ["train.eval_episodes=8"])
    assert names(smoke)[:4] == ["init", "pool", "chunk", "evaluation (8 episodes)"]
    no_pool = config.load("configs/smoke.yaml", ["train.eval_episodes=8", "train.reset_pool=0"])
    assert names(no_pool)[:3] == ["init", "chunk", "evaluation (8 episodes)"]
