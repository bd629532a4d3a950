"""benchmarks/reward_terms.py: each term summed over a flight, the same flights under
another reward, and bad input in one line."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def terms(load_benchmark):
    return load_benchmark("reward_terms")


@pytest.fixture(scope="module")
def flights(terms):
    """The plan follower's flights on `dead-end` under the paper's proximity penalties
    and with none: one program (the penalties are leaves of the params)."""
    import navjax
    from navjax.classical import plan_follower

    fields = {"state_space": "plan"}
    policy = plan_follower(navjax.make_env("dead-end", **fields)[1])
    paper = terms.sums(policy, "dead-end", 6, 1, 8000.0, fields)
    none = {**fields, "near_penalty": 0.0, "warn_penalty": 0.0}
    return paper, terms.sums(policy, "dead-end", 6, 1, 8000.0, none)


def test_the_same_flights_under_another_reward(flights):
    paper, none = flights
    np.testing.assert_array_equal(paper["outcome"], none["outcome"])
    assert (paper["outcome"] == 1).sum() >= 4  # the follower leaves dead ends
    for k in ("r_dis", "r_arr", "r_laser", "r_step"):
        np.testing.assert_allclose(paper[k], none[k], rtol=1e-6)
    ok = paper["outcome"] == 1
    assert np.all(none["r_cra"][ok] == 0.0)  # no penalty but for being near
    assert np.all(paper["r_cra"][ok] < 0.0)  # a dead end is flown near its walls
    assert np.all(none["r_arr"][ok] == 100.0)


def test_the_summary_and_its_table(terms, flights):
    paper, _ = flights
    rows = terms.summary(paper)
    ok = paper["outcome"] == 1
    assert rows["success"]["share"] == pytest.approx(100.0 * ok.mean())
    total = sum(paper[k][ok].mean() for k in terms.TERMS)
    assert rows["success"]["return"] == pytest.approx(total, abs=0.01)
    text = terms.table({"scenarios": {"dead-end": rows}})
    assert text.splitlines()[2].startswith("| dead-end | success | ")
    assert f"{rows['success']['r_dis']:,.0f}" in text.splitlines()[2]


def test_bad_input_is_one_line(terms, capsys):
    assert terms.main(["--set", "near_penalty"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: --set near_penalty: each KEY=VALUE"
    assert terms.main(["--scenario", "dead-end", "--set", "near_penalty=-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and len(err.splitlines()) == 1
