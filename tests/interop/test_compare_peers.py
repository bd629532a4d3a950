"""The peers comparison's bookkeeping: times to a level, the setup kept after the first
seed, ratios with lower bounds for runs that missed, the table; and, where
Stable-Baselines3 is installed, its view of the navjax vector environment."""

import numpy as np
import pytest


@pytest.fixture(scope="module")
def peers(load_benchmark):
    return load_benchmark("compare_peers")


def _row(peers, setup, curve, budget=450.0, seed=0):
    lib = peers.SETUPS[setup][0]
    row = {
        "setup": setup,
        "library": lib,
        "seed": seed,
        "heldout_curve": curve,
        "env_steps": curve[-1][1],
        "updates": curve[-1][1] // 2,
        "train_seconds": curve[-1][0],
        "final_Rs": curve[-1][2],
        "budget": budget,
    }
    return peers._finish(row)


def test_seconds_to_a_level_are_the_first_evaluation_at_or_above_it(peers):
    r = _row(peers, "sb3-8", [(20.0, 100, 40.0), (40.0, 200, 90.0), (60.0, 300, 96.0)])
    assert r["seconds_to"] == {"90": 40.0, "95": 60.0}
    assert r["env_steps_per_s"] == pytest.approx(5.0)
    assert r["updates_per_s"] == pytest.approx(2.5)
    miss = _row(peers, "sb3-1", [(20.0, 100, 40.0), (450.0, 900, 89.9)])
    assert miss["seconds_to"] == {"90": None, "95": None}


def test_the_best_setup_of_each_library_is_kept(peers, capsys):
    rows = [
        _row(peers, "navjax", [(45.0, 10, 99.0)]),
        _row(peers, "sb3-1", [(300.0, 10, 92.0)]),
        _row(peers, "sb3-8", [(450.0, 10, 80.0)]),
        _row(peers, "sb3-32", [(200.0, 10, 91.0)]),
        _row(peers, "sbx-1", [(450.0, 10, 70.0)]),
        _row(peers, "sbx-32", [(450.0, 10, 85.0)]),  # neither reached 90%: the higher Rs
    ]
    setups = ["navjax", "sb3-1", "sb3-8", "sb3-32", "sbx-1", "sbx-32"]
    assert peers.keep_best(rows, setups) == ["navjax", "sb3-32", "sbx-32"]
    assert "sb3 setup kept for the other seeds: sb3-32" in capsys.readouterr().out


def test_ratios_give_a_lower_bound_for_runs_that_missed(peers):
    rows = [
        _row(peers, "navjax", [(40.0, 10, 95.0)], seed=0),
        _row(peers, "navjax", [(50.0, 10, 95.0)], seed=1),
        _row(peers, "sb3-1", [(300.0, 10, 92.0)], seed=0),
        _row(peers, "sb3-1", [(400.0, 10, 92.0)], seed=1),
        _row(peers, "sbx-32", [(100.0, 10, 91.0)], seed=0),
        _row(peers, "sbx-32", [(450.0, 10, 85.0)], seed=1),
    ]
    text = "\n".join(peers.ratios(rows))
    assert "sb3-1: 7.8x" in text  # median 350 over median 45
    assert "sbx-32: >= 6.1x" in text  # the miss counts as the 450 s budget
    md = peers.table(rows, 450.0)
    assert "| sbx-32 | 2 | 1 of 2 never; others 100-100 |" in md
    assert "| navjax | 2 | 45 [40, 50] |" in md


def test_sb3_sees_auto_reset_with_the_last_observation():
    pytest.importorskip("stable_baselines3")
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "compare_peers.py"
    spec = importlib.util.spec_from_file_location("compare_peers_sb3", path)
    peers = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(peers)
    env = peers.make_sb3_vec_env(3, 0, {"num_cylinders": 5, "num_boxes": 5, "max_steps": 4})
    obs = env.reset()
    assert obs.shape == (3, 83) and env.num_envs == 3
    ended = np.zeros(3, bool)
    for _ in range(4):
        env.step_async(np.zeros((3, 2), np.float32))
        obs, reward, done, infos = env.step_wait()
        assert reward.shape == (3,) and obs.shape == (3, 83) and done.dtype == bool
        for i in np.flatnonzero(done):
            assert infos[i]["terminal_observation"].shape == (83,)
            assert infos[i]["TimeLimit.truncated"] == (infos[i]["outcome"] == "timeout")
        assert not any("terminal_observation" in infos[i] for i in np.flatnonzero(~done))
        ended |= done
    assert ended.all()  # every episode ends by its 4-step timeout
