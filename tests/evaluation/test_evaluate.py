"""Metrics, scripted policies, policy loading, the evaluate command, tables."""

import json
import math
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import navjax
from navjax import config
from navjax import evaluate as ev
from navjax import train as train_lib
from navjax.env import COLLISION, SUCCESS, TIMEOUT
from navjax.evaluation import tables

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


# Metrics on hand-made outcomes -------------------------------------------------------


def test_metrics_on_hand_made_outcomes():
    outcome = np.array([SUCCESS] * 6 + [COLLISION] * 3 + [TIMEOUT])
    length = np.array([10, 20, 30, 40, 50, 60, 5, 5, 5, 500])
    path = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 9.0, 9.0, 9.0, 9.0])
    m = ev.metrics(outcome, length, path)
    assert m["episodes"] == 10
    assert (m["Rs"]["value"], m["Rc"]["value"], m["Rl"]["value"]) == (60.0, 30.0, 10.0)
    assert m["Rs"]["value"] + m["Rc"]["value"] + m["Rl"]["value"] == 100.0
    assert m["L_dis"]["value"] == pytest.approx(3.5)  # successes only
    assert m["N_step"]["value"] == pytest.approx(35.0)
    from scipy import stats

    half = stats.t.ppf(0.975, 5) * np.std([1, 2, 3, 4, 5, 6], ddof=1) / math.sqrt(6)
    np.testing.assert_allclose(m["L_dis"]["ci95"], [3.5 - half, 3.5 + half])


def test_wilson_interval():
    lo, hi = ev.wilson(50, 100)
    assert (lo, hi) == pytest.approx((0.4038, 0.5962), abs=1e-4)
    assert ev.wilson(0, 1000)[0] == pytest.approx(0.0, abs=1e-12)
    assert ev.wilson(1000, 1000)[1] == pytest.approx(1.0)
    lo, hi = ev.wilson(965, 1000)
    assert lo < 0.965 < hi and hi - lo < 0.03


def test_no_successes_gives_nan_distances():
    m = ev.metrics(np.array([COLLISION, TIMEOUT]), np.array([3, 500]), np.array([1.0, 2.0]))
    assert math.isnan(m["L_dis"]["value"]) and m["Rs"]["value"] == 0.0


# Scripted policies --------------------------------------------------------------------


def aim_at_goal(obs):
    """Turn in place until the goal is ahead, then fly straight at it."""
    beta = obs[..., -1] * jnp.pi
    aligned = jnp.abs(beta) < 0.02
    v = jnp.where(aligned, 1.0, -1.0)
    turn = jnp.clip(beta / 0.1, -1.0, 1.0)  # yaw rate that closes beta in one step
    return jnp.stack([v, turn], axis=-1)


def test_straight_at_the_goal_on_an_empty_scene():
    env, params = navjax.make_env("train", num_cylinders=0, num_boxes=0)
    res = ev.run_episodes(aim_at_goal, env, params, ev.eval_key(0), 64)
    assert np.all(res["outcome"] == SUCCESS)
    # 7 m to the goal, success within 0.4 m: 6.6 m of flight, up to one 0.05 m step more.
    assert res["path_length"].min() >= 6.6 - 1e-4
    assert res["path_length"].max() <= 6.65 + 1e-3


def test_a_wall_across_the_path_stops_it_every_time():
    env, params = navjax.make_env(
        "dynamic-1",
        obstacle_speed=0.0,
        num_cylinders=100,
        num_boxes=0,
        obstacle_region=[-2.0, 2.0, -0.05, 0.05],
        start_heading=math.pi / 2,
        start_heading_spread=0.0,
    )
    res = ev.run_episodes(aim_at_goal, env, params, ev.eval_key(1), 64)
    assert np.all(res["outcome"] == COLLISION)


def test_same_seed_same_numbers_and_own_stream():
    env, params = navjax.make_env("density-1")
    a = ev.run_episodes(aim_at_goal, env, params, ev.eval_key(3), 40, batch=16)
    b = ev.run_episodes(aim_at_goal, env, params, ev.eval_key(3), 40, batch=16)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert len(a["outcome"]) == 40
    # Evaluation keys never coincide with training's key for the same seed.
    assert not np.array_equal(
        jax.random.key_data(ev.eval_key(0)), jax.random.key_data(jax.random.key(0))
    )


@pytest.mark.slow
@pytest.mark.bits
def test_the_width_flies_the_same_episodes():
    # The episodes are the batches' keys; flying them a few at a time (the last call
    # padded) changes neither which episodes fly nor how each ends.
    env, params = navjax.make_env("density-2")
    whole = ev.run_episodes(aim_at_goal, env, params, ev.eval_key(5), 40, batch=16)
    for width in (16, 5, 7):
        part = ev.run_episodes(aim_at_goal, env, params, ev.eval_key(5), 40, batch=16, width=width)
        for k in whole:
            np.testing.assert_array_equal(part[k], whole[k])
    assert len(set(whole["outcome"].tolist())) > 1  # not one outcome for all


def test_trajectories_on_one_scene():
    env, params = navjax.make_env("dynamic-3")
    res = ev.run_episodes(
        aim_at_goal, env, params, ev.eval_key(0), 8, trajectories=True, same_scene=True
    )
    assert res["path"].shape == (8, 501, 2)
    np.testing.assert_allclose(res["path"][:, 0], np.tile([0.0, -7.0], (8, 1)))
    np.testing.assert_allclose(res["goal"], [0.0, 7.0])
    steps = np.linalg.norm(np.diff(res["path"][0, : res["length"][0] + 1], axis=0), axis=1)
    assert steps.sum() == pytest.approx(res["path_length"][0], rel=1e-4)


# A trained run: load_policy, broken checkpoints, the command ---------------------------


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    cfg = config.load(CONFIGS / "smoke.yaml", [f"run_dir={root}", "train.eval_episodes=0"])
    assert train_lib.run(cfg, progress=False) == 0
    return root / "smoke", cfg


def test_load_policy_round_trip(smoke_run):
    run, cfg = smoke_run
    policy = navjax.load_policy(run)
    assert policy.state_space == "proposed" and policy.name == "smoke"
    obs = jax.random.uniform(jax.random.key(0), (5, 83), minval=-1, maxval=1)
    a = policy(obs)
    assert a.shape == (5, 2) and float(jnp.abs(a).max()) <= 1.0
    same = jax.jit(jax.vmap(lambda p, o: p(o), in_axes=(None, 0)))(policy, obs)
    np.testing.assert_allclose(same, a, atol=1e-6)
    # A policy directory alone loads too.
    assert np.allclose(navjax.load_policy(run / "policy")(obs), a)


def test_broken_checkpoints_say_which(smoke_run, tmp_path):
    run, _ = smoke_run
    with pytest.raises(navjax.PolicyError, match="no such run"):
        navjax.load_policy(tmp_path / "nope")
    missing = tmp_path / "missing"
    shutil.copytree(run / "policy", missing)
    shutil.rmtree(missing / "actor")
    with pytest.raises(navjax.PolicyError, match="missing checkpoint"):
        navjax.load_policy(missing)
    noconf = tmp_path / "noconf"
    shutil.copytree(run / "policy", noconf)
    (noconf / "config.yaml").unlink()
    with pytest.raises(navjax.PolicyError, match="missing config"):
        navjax.load_policy(noconf)
    partial = tmp_path / "partial"
    shutil.copytree(run / "policy", partial)
    for f in (partial / "actor").rglob("*"):
        if f.is_file():
            f.unlink()
    with pytest.raises(navjax.PolicyError, match="partial checkpoint"):
        navjax.load_policy(partial)
    mismatch = tmp_path / "mismatch"
    shutil.copytree(run / "policy", mismatch)
    text = (mismatch / "config.yaml").read_text().replace("- 32\n  - 32", "- 16\n  - 16")
    (mismatch / "config.yaml").write_text(text)
    with pytest.raises(navjax.PolicyError, match="mismatched checkpoint"):
        navjax.load_policy(mismatch)


@pytest.mark.slow
def test_evaluate_command(smoke_run, tmp_path, capsys):
    run, _ = smoke_run
    out = tmp_path / "m.json"
    args = [
        "--run",
        str(run),
        "--scenario",
        "density-3",
        "--episodes",
        "30",
        "--seed",
        "0",
        "--json",
        str(out),
    ]
    assert ev.main(args) == 0
    result = json.loads(out.read_text())
    assert result["episodes"] == 30 and result["scenario"] == "density-3"
    for k in ("Rs", "Rc", "Rl", "L_dis", "N_step"):
        assert set(result[k]) == {"value", "ci95"} and len(result[k]["ci95"]) == 2
    assert "Rs" in capsys.readouterr().out
    assert ev.main(args) == 0
    assert json.loads(out.read_text()) == result  # same seed, same numbers
    assert ev.main(["--run", str(tmp_path / "none")]) == 2
    assert ev.main(["--run", str(run), "--scenario", "forest"]) == 2


@pytest.mark.slow
def test_evaluate_gif_and_trajectories(smoke_run, tmp_path):
    run, _ = smoke_run
    gif, png = tmp_path / "e.gif", tmp_path / "t.png"
    assert (
        ev.main(
            ["--run", str(run), "--episodes", "5", "--gif", str(gif), "--trajectories", str(png)]
        )
        == 0
    )
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert png.stat().st_size > 1000


# Tables -------------------------------------------------------------------------------


def test_tables_pool_seeds_and_show_the_paper_rows():
    rows = [
        dict(
            model="ours",
            scene="density-1",
            episodes=100,
            successes=s,
            collisions=100 - s,
            timeouts=0,
        )
        for s in (96, 98)
    ]
    md = tables.markdown(rows)
    assert "| paper Ours | 97/3/0 | 96/4/0 | 93/7/0 | 86/14/0 | 79/21/0 |" in md
    assert "| paper DDPG | 87/12/1 |" in md
    assert "**navjax ours** (2 seeds) | 97.0/3.0/0.0 [" in md
    assert md.count("### Table") == 4


def test_learning_speed_table():
    def seed(rates):
        return [
            dict(episodes=100 * (k + 1), time_s=10.0 * (k + 1), recent_success_rate=r)
            for k, r in enumerate(rates)
        ]

    md = tables.learning_speed(
        {"ours": [seed([0.2, 0.6, 0.95]), seed([0.5, 0.85, 0.9])], "td3": [seed([0.1, 0.2, 0.3])]}
    )
    assert "| ours | 2 | 150 [100-200] | 250 [200-300] | 300 [300-300] | 30 [30-30] | " in md
    assert "92 [90-95]% |" in md
    assert "| td3 | 1 | never | never | never | never | 30% |" in md


def test_welch_interval_against_scipy():
    from scipy import stats

    a, b = [97.0, 95.5, 98.2], [90.1, 93.0, 91.4]
    d, lo, hi = tables.welch(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert d == pytest.approx(np.mean(a) - np.mean(b))
    assert (lo, hi) == pytest.approx((ref.low, ref.high))
    assert np.isnan(tables.welch([90.0], [80.0, 85.0])[1])
    assert tables.welch([90.0, 90.0], [80.0, 80.0]) == (10.0, 10.0, 10.0)


def test_comparisons_give_a_verdict_per_scene():
    def rows(model, scene, successes):
        return [
            dict(model=model, scene=scene, episodes=1000, successes=s, run=f"{model}-{k}")
            for k, s in enumerate(successes)
        ]

    data = (
        rows("ours", "density-1", [970, 960, 975])
        + rows("sac", "density-1", [900, 910, 890])
        + rows("ours", "density-2", [900, 960, 930])
        + rows("sac", "density-2", [920, 940, 930])
        + rows("sac", "dynamic-1", [500, 510, 505])
        + rows("td3", "dynamic-1", [800, 810, 790])
    )
    md = tables.comparisons(data)
    ours_sac = next(line for line in md.splitlines() if line.startswith("| ours > sac"))
    cells = [c.strip() for c in ours_sac.split("|")[2:-1]]
    assert cells[0].startswith("> +6.8 [") and cells[1].startswith("~ +0.0 [")
    assert cells[-1] == "1 of 2"
    sac_td3 = next(line for line in md.splitlines() if line.startswith("| sac > td3"))
    assert "< -29.5 [" in sac_td3 and sac_td3.endswith("| 0 of 1 |")
    assert "ddpg" not in md  # claims without data are left out
    assert tables.comparisons(rows("ours", "density-1", [900])) == ""


def test_own_design_rows_are_marked():
    rows = [
        dict(model=m, scene=s, episodes=100, successes=90, collisions=10, timeouts=0)
        for m in ("ours", "navjax")
        for s in tables.DENSITY + tables.DYNAMIC
    ]
    md = tables.markdown(rows)
    marked = [
        line for line in md.splitlines() if "navjax model** (own design, not the paper's)" in line
    ]
    assert len(marked) == 4  # one row in each of Tables 1-4


def test_at_a_glance_puts_each_row_under_the_papers():
    rows = [
        dict(model="ours", scene=s, episodes=200, successes=180, collisions=20, timeouts=0)
        for s in tables.DENSITY + tables.DYNAMIC
    ]
    lines = tables.at_a_glance(rows).splitlines()
    paper = lines.index("| paper Ours | 97 | 96 | 93 | 86 | 79 | 100 | 94 | 81 | 63 | 42 |")
    assert lines[paper + 1] == "| **navjax ours** | " + " | ".join(["90.0"] * 10) + " |"
    assert not any("**navjax sac**" in line for line in lines)  # no data, no row
