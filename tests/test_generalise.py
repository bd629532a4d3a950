"""benchmarks/generalise.py and suites/heldout/: held out from every training family,
drawn as recorded, and the table and figure of what it measures."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
import pytest

from navjax import config
from navjax.env import SCENARIO_NAMES, make_params
from navjax.env.params import MIX_FIELDS
from navjax.evaluation import suites

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def gen(load_benchmark):
    return load_benchmark("generalise")


def _family(params) -> dict:
    """What an episode's family draws from: its `MIX_FIELDS`, and the fields that
    shape obstacles."""
    names = (*MIX_FIELDS, "cylinder_radius", "box_half_size", "obstacle_direction")
    value = lambda v: v if isinstance(v, str) else np.asarray(v).round(5).tolist()  # noqa: E731
    return {n: value(getattr(params, n)) for n in names}


def _training_families() -> list[dict]:
    """Every named scenario and every family of every shipped config's mix."""
    out = [_family(make_params(name)) for name in SCENARIO_NAMES]
    for path in sorted((ROOT / "configs").glob("*.yaml")):
        cfg = config.load(path)
        for fam in cfg.env.mix or []:
            fam = dict(fam)
            fam.pop("weight", None)
            out.append(_family(make_params(fam.pop("scenario"), **fam)))
    return out


def test_every_heldout_family_is_one_no_training_mix_draws(gen):
    trained = _training_families()
    for name in gen.HELDOUT:
        suite = suites.load(gen.HELDOUT_DIR / f"{name}.npz")
        assert _family(suite.params) not in trained, name
        assert suite.name == f"heldout/{name}" and len(suite) == 200


@pytest.mark.slow
@pytest.mark.bits
def test_the_stored_episodes_are_the_recorded_draw(gen):
    for name in ("shelves-dense", "movers-any"):
        base, overrides = gen.HELDOUT[name]
        stored = suites.load(gen.HELDOUT_DIR / f"{name}.npz").first(3)
        again = suites.draw(base, gen.HELDOUT_SEED, 3, **overrides)
        for a, b in zip(jax.tree.leaves(stored.scenes), jax.tree.leaves(again.scenes), strict=True):
            np.testing.assert_array_equal(a, b)


def test_table_and_figure(gen, tmp_path):
    record = {
        "rows": [
            {"suite": "heldout/cup-wide", "moving": False, "bound": 100.0, "policies": {
                "a": {"Rs": 40.0, "of_bound": 40.0, "path_over_shortest": 1.2},
                "bug": {"Rs": 20.0, "of_bound": 20.0, "path_over_shortest": None}}},
            {"suite": "heldout/movers-any", "moving": True, "bound": 100.0, "policies": {
                "a": {"Rs": 80.0, "of_bound": 80.0, "path_over_shortest": 1.05},
                "bug": {"Rs": 10.0, "of_bound": 10.0, "path_over_shortest": 1.5}}},
        ]
    }  # fmt: skip
    text = gen.table(record)
    assert "| heldout/cup-wide | 100.0 | 40.0 (40) | 20.0 (20) |" in text
    assert "| heldout/movers-any | 100.0 (static part) | 80.0 (80) | 10.0 (10) |" in text
    assert "| held-out mean | 100.0 | 60.0 (60) | 15.0 (15) |" in text
    assert "| heldout/cup-wide | 100.0 | 1.200 | - |" in gen.table(record, "path")
    assert "| a | 60.0 (60) | nan |" in gen.summary(record)  # no paper suite in it
    gen.figure(record, tmp_path / "g.png")
    assert (tmp_path / "g.png").stat().st_size > 5_000


def test_a_missing_heldout_suite_is_one_line(gen, monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(gen, "HELDOUT_DIR", tmp_path)
    assert gen.main(["--no-paper"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: {tmp_path} holds no suite; run with --build first"
    )


def test_the_mix_takes_overrides_and_a_bad_one_is_one_line(gen, capsys):
    # The overrides reach the mix's params: a plan of no sweeps is refused before any
    # episode flies.
    args = ["--mix", "configs/generalist.yaml", "--follower", "--mix-set"]
    assert gen.main([*args, "env.params.plan_sweeps=0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "plan_sweeps=0 must be in [1, 64]" in err
    assert len(err.splitlines()) == 1
    for numbers, message in ((["speed=2"], "unknown number 'speed'"), (["keep"], "NAME=VALUE")):
        assert gen.main([*args, "train.eval_episodes=4", "--follower-set", *numbers]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and message in err and len(err.splitlines()) == 1
    # Numbers with no follower to take them are refused, not dropped.
    assert gen.main(["--no-paper", "--follower-set", "keep=0.4"]) == 2
    assert "add --follower" in capsys.readouterr().err


def test_the_references_fly_again_with_a_longer_timeout(gen, monkeypatch, tmp_path, capsys):
    """``--bug-steps`` and ``--follower-steps``: each reference flies the same episodes a
    second time under the longer timeout, in a row of its own; a bad timeout or one with
    no follower to fly is one line."""
    import types

    suite = suites.load(ROOT / "suites" / "density-1.npz").first(2)
    flown = []

    def fake_row(policy, s, bound):
        inflate = dict(getattr(policy, "env_fields", ())).get("plan_inflate")
        flown.append((policy.state_space, int(s.params.max_steps), len(s), inflate))
        return {"Rs": 0.0}

    monkeypatch.setattr(gen, "row", fake_row)
    monkeypatch.setattr(gen, "bound_of", lambda *a: {"possible": [True] * 2, "static": [True] * 2,
                                                     "shortest": [1.0, 1.0]})  # fmt: skip
    args = types.SimpleNamespace(
        bounds=str(tmp_path / "b.json"), bug=True, bug_steps=900, follower=True,
        follower_steps=1500, numbers={"plan_inflate": "2"},
    )  # fmt: skip
    record = gen.evaluate_all({"density-1": suite}, {}, args)
    assert list(record["rows"][0]["policies"]) == [
        "bug", "bug (900 steps)", "plan follower plan_inflate=2",
        "plan follower plan_inflate=2 (1500 steps)",
    ]  # fmt: skip
    assert flown == [("proposed", 500, 2, None), ("proposed", 900, 2, None),
                     ("plan", 500, 2, 2), ("plan", 1500, 2, 2)]  # fmt: skip
    # The longer rows are references: a policy added later goes before them.
    merged = gen.merge(record, {"rows": [{"suite": "density-1", "policies": {"p": {}}}],
                                "argv": [], "seconds": 0, "machine": {}})  # fmt: skip
    assert list(merged["rows"][0]["policies"])[0] == "p"
    with pytest.raises(ValueError, match="at least 1"):
        suite.with_timeout(0)
    for argv, message in ((["--follower-steps", "900"], "add --follower"),
                          (["--bug", "--bug-steps", "-1"], "--bug-steps -1"),
                          (["--follower", "--follower-set", "plan_inflate=0.5"],
                           "plan_inflate='0.5' must be a whole number")):  # fmt: skip
        assert gen.main(["--no-paper", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("record", ["follower-plan-settings.md", "follower-numbers.md"])
def test_the_follower_settings_tables_are_their_records(record):
    """docs/generalisation.md's tables of the follower's settings: each row's Rs, Rc and
    Rl are the record's."""
    import re

    def rows(text):
        for line in text.splitlines():
            cells = [c.strip() for c in line.strip("|").split("|")]
            if len(cells) == 4 and re.search(r"\[\d", cells[1]):
                label = "own" if "navjax's own" in cells[0] else cells[0].strip("`")
                yield label.replace("env.params.", ""), cells[1:]

    kept = dict(rows((ROOT / "results" / record).read_text()))
    text = (ROOT / "docs" / "generalisation.md").read_text()
    checked = 0
    for label, (rs, rc, rl) in rows(text):
        if label in kept and (label != "own" or kept["own"][0] == rs):
            want = kept[label]
            assert [rs, rc, rl] == [want[0], *(w.split(" [")[0] for w in want[1:])], label
            checked += 1
    assert checked >= 4, checked


def test_turned_goals_keep_their_distance_from_the_start(load_benchmark):
    directions = load_benchmark("directions")
    turned = np.asarray(directions.turned_goals("dynamic-3", 90.0))
    np.testing.assert_allclose(turned, [[-14.0, -7.0]], atol=1e-9)  # (0, 7) about (0, -7)
    assert len(directions.turned_goals("train", 45.0)) == 4


def test_a_short_check_reads_the_bounds_of_a_longer_one(gen, monkeypatch):
    """The first N episodes of a suite take the first N of a cached longer entry and add
    nothing to the cache; a suite with no usable entry (none, or another digest) is
    computed and stored."""
    import types

    path = ROOT / "suites" / "density-1.npz"
    suite = suites.load(path).first(3)
    key = f"{path.relative_to(ROOT)}:200"
    entry = {
        "digest": gen._digest(path),
        "static": [True] * 200,
        "possible": [i % 2 == 0 for i in range(200)],
        "shortest": [float(i) for i in range(200)],
    }
    cache = {key: entry}
    monkeypatch.setattr(gen.F, "feasibility", lambda *a, **k: pytest.fail("computed"))
    got = gen.bound_of(path, suite, cache)
    assert got["possible"] == [True, False, True] and got["shortest"] == [0.0, 1.0, 2.0]
    assert list(cache) == [key] and got is not entry

    fake = types.SimpleNamespace(
        static=np.ones(3, bool), possible=np.zeros(3, bool), shortest=np.full(3, np.inf)
    )
    monkeypatch.setattr(gen.F, "feasibility", lambda *a, **k: fake)
    for stale in ({}, {key: {**entry, "digest": "another"}}):
        got = gen.bound_of(path, suite, stale)
        assert got is stale[f"{path.relative_to(ROOT)}:3"]
        assert got["possible"] == [False] * 3 and got["shortest"] == [None] * 3


def _mix_cells(run) -> str:
    """A run's own final evaluation on its mix as table cells: Rs [interval] | Rc | Rl."""
    import json

    ev = json.loads((run / "summary.json").read_text())["eval"]
    lo, hi = ev["Rs"]["ci95"]
    rs, rc, rl = (ev[k]["value"] for k in ("Rs", "Rc", "Rl"))
    return f"{rs:.1f} [{lo:.1f}, {hi:.1f}] | {rc:.1f} | {rl:.1f}"


@pytest.mark.parametrize(
    ("folder", "label"),
    [
        ("generalist-seed0", "as shipped"),
        ("generalist-seed1", "as shipped"),
        ("generalist-margin-seed0", "`env.params.geodesic_margin=0.45`"),
        ("generalist-margin-seed1", "`env.params.geodesic_margin=0.45`"),
    ],
)
def test_the_margin_table_is_the_runs_and_their_evaluation(folder, label):
    """docs/generalisation.md's margin table: each run's own evaluation on its mix
    (summary.json) and its rows of results/generalise-margin.json; the margin runs'
    policies hold the margin in their config."""
    import json

    run = ROOT / "results" / "policies" / folder
    rows = json.loads((ROOT / "results" / "generalise-margin.json").read_text())["rows"]
    got = {r["suite"]: r["policies"][folder] for r in rows}

    def mean(names):
        return sum(got[n]["Rs"] for n in names) / len(names)

    held = [n for n in got if n.startswith("heldout/")]
    paper = [n for n in got if n.startswith(("density-", "dynamic-"))]
    assert len(held) == 10 and len(paper) == 10
    fam = {
        n: f"{got[n]['Rs']:.1f} / {got[n]['Rc']:.1f}" for n in ("corridor-clutter", "rooms-clutter")
    }
    row = (
        f"| {label} | {folder[-1]} | {_mix_cells(run)} | {fam['corridor-clutter']} | "
        f"{fam['rooms-clutter']} | {mean(held):.1f} | {mean(paper):.1f} |"
    )
    assert row in (ROOT / "docs" / "generalisation.md").read_text()
    margin = config.load(run / "config.yaml").env.params.get("geodesic_margin", 0.0)
    assert margin == (0.45 if "margin" in folder else 0.0)


def test_the_readme_table_is_every_shipped_policy_on_the_suites(gen):
    """README.md's generalisation table: a row of results/generalise-all.json's summary
    for the default command's run, the fast recipe's and every folder of results/policies."""
    import json

    record = json.loads((ROOT / "results" / "generalise-all.json").read_text())
    readme = (ROOT / "README.md").read_text()
    folders = (ROOT / "results" / "policies").iterdir()
    shipped = {"quick-run", "default-run", *(p.name for p in folders)}
    rows = {line.split(" | ")[0][2:]: line for line in gen.summary(record).splitlines()[2:]}
    assert shipped <= set(rows)
    for name in sorted(shipped) + ["the bound"]:
        assert rows[name] in readme, rows[name]


def test_policies_added_to_a_record_go_before_the_references(gen):
    row = {"Rs": 1.0}
    base = {"argv": ["--bug"], "rows": [{"suite": "a", "policies": {"p": row, "bug": row}}]}
    new = {
        "argv": ["--run", "q"],
        "seconds": 3.0,
        "machine": {"cpu": "x"},
        "rows": [{"suite": "a", "policies": {"q": {"Rs": 2.0}}}],
    }
    merged = gen.merge(base, new)
    assert list(merged["rows"][0]["policies"]) == ["p", "q", "bug"]
    assert merged["argv"] == ["--bug"] and merged["added"][0]["argv"] == ["--run", "q"]
    assert gen.merge(merged, new)["added"][1]["seconds"] == 3.0


FAMILIES = ("wall-clutter", "shelves-clutter", "corridor-clutter", "rooms-clutter",
            "cup-clutter", "dead-end", "shelves-movers")  # fmt: skip


def _plan_record(name: str = "generalise-plan.json") -> dict:
    """A record's rows by policy, then suite."""
    import json

    rows = json.loads((ROOT / "results" / name).read_text())["rows"]
    got: dict = {}
    for r in rows:
        for name, p in r["policies"].items():
            got.setdefault(name, {})[r["suite"]] = p
    return got


def _share(d):
    """The mean over the held-out families of Rs as a share of each family's bound."""
    return sum(d[n]["of_bound"] for n in d if n.startswith("heldout/")) / 10


def _means(d):
    held = [d[n]["Rs"] for n in d if n.startswith("heldout/")]
    paper = [d[n]["Rs"] for n in d if n.startswith(("density-", "dynamic-"))]
    assert len(held) == 10 and len(paper) == 10
    fam = sum(d[n]["Rs"] for n in FAMILIES) / len(FAMILIES)
    return fam, sum(held) / 10, sum(paper) / 10


@pytest.mark.parametrize(
    ("folder", "label"),
    [
        ("generalist-seed0", "as shipped"),
        ("generalist-seed1", "as shipped"),
        ("generalist-plan-seed0", "`env.state_space=plan`"),
        ("generalist-plan-seed1", "`env.state_space=plan`"),
    ],
)
def test_the_plan_table_is_the_runs_and_their_evaluation(folder, label):
    """docs/generalisation.md's plan table: each run's own evaluation on its mix
    (summary.json) and its means in results/generalise-plan.json; the plan runs'
    policies read the plan."""
    run = ROOT / "results" / "policies" / folder
    fam, held, paper = _means(_plan_record()[folder])
    row = f"| {label} | {folder[-1]} | {_mix_cells(run)} | {fam:.1f} | {held:.1f} | {paper:.1f} |"
    assert row in (ROOT / "docs" / "generalisation.md").read_text()
    space = config.load(run / "config.yaml").env.state_space
    assert space == ("plan" if "plan" in folder else "proposed")


def test_the_references_table_is_the_record():
    got = _plan_record()
    text = (ROOT / "docs" / "generalisation.md").read_text()
    for name, label in (
        ("bug", "DistBug, 500 steps"),
        ("plan follower", "the plan follower, 500 steps"),
    ):
        fam, held, paper = _means(got[name])
        share = _share(got[name])
        assert f"| {label} | {fam:.1f} | {held:.1f} ({share:.0f}) | {paper:.1f} |" in text


@pytest.mark.parametrize(
    ("folder", "label"),
    [
        ("residual/residual1-seed0", "`residual=1.0`"),
        ("residual/residual1-seed1", "`residual=1.0`"),
        ("residual/residual06-seed0", "`residual=0.6 agent.init_alpha=0.05`"),
        ("residual/residual06-seed1", "`residual=0.6 agent.init_alpha=0.05`"),
        ("policies/generalist-residual-seed0", "`residual=0.3 agent.init_alpha=0.05` (as shipped)"),
        ("policies/generalist-residual-seed1", "`residual=0.3 agent.init_alpha=0.05` (as shipped)"),
    ],
)
def test_the_residual_table_is_the_runs(folder, label):
    """docs/generalisation.md's residual table: each run's own evaluation on its mix,
    and the residual weight its policy carries."""
    run = ROOT / "results" / folder
    row = f"| {label} | {folder[-1]} | {_mix_cells(run)} |"
    assert row in (ROOT / "docs" / "generalisation.md").read_text()
    cfg = config.load(run / "config.yaml")
    weight = 1.0 if "residual1" in folder else 0.6 if "residual06" in folder else 0.3
    assert cfg.env.params["residual"] == weight
    assert cfg.env.state_space == "plan"


def test_the_residual_summary_is_the_record():
    got = _plan_record("generalise-residual.json")
    text = (ROOT / "docs" / "generalisation.md").read_text()
    for name, d in got.items():
        fam, held, paper = _means(d)
        share = _share(d)
        movers = f"{d['dynamic-4']['Rs']:.1f} / {d['dynamic-5']['Rs']:.1f}"
        label = "the plan follower" if name == "plan follower" else name
        row = f"| {label} | {fam:.1f} | {held:.1f} ({share:.0f}) | {paper:.1f} | {movers} |"
        assert row in text, row


def test_the_single_seed_residual_run_is_its_summary():
    import json

    summary = json.loads((ROOT / "results/residual/single-seed0/summary.json").read_text())
    rs = summary["eval"]["Rs"]
    lo, hi = rs["ci95"]
    text = " ".join((ROOT / "docs" / "generalisation.md").read_text().split())
    assert f"{rs['value']:.1f}% [{lo:.1f}, {hi:.1f}] on its mix" in text
    assert summary["env_steps"] >= 1_000_000 and summary["seeds_in_program"] == 1


def _weight_row(folder: str, record: str, label: str) -> dict:
    """Assert the row of a run in docs/generalisation.md's tables of a correction's
    weight (its own evaluation on its mix, its means in ``record``); its env params."""
    run = ROOT / "results" / folder
    d = _plan_record(record)[run.name]
    fam, held, paper = _means(d)
    cells = [
        _mix_cells(run).rsplit(" | ", 1)[0],  # Rs [interval] | Rc
        f"{fam:.1f}",
        f"{d['corridor-clutter']['Rs']:.1f}",
        f"{paper:.1f}",
        f"{d['dynamic-4']['Rs']:.1f} / {d['dynamic-5']['Rs']:.1f}",
        f"{held:.1f} ({_share(d):.0f})",
    ]
    row = f"| {label} | {folder[-1]} | " + " | ".join(cells) + " |"
    assert row in (ROOT / "docs" / "generalisation.md").read_text(), row
    return config.load(run / "config.yaml").env.params


SPEED = "`residual_near=1.0 residual_near_speed=true`"


@pytest.mark.parametrize(
    ("folder", "record", "label", "near"),
    [
        (
            "policies/generalist-residual-seed0",
            "generalise-residual.json",
            "`residual_near=0` (`generalist-residual`, as shipped)",
            0.0,
        ),
        (
            "policies/generalist-residual-seed1",
            "generalise-residual.json",
            "`residual_near=0` (`generalist-residual`, as shipped)",
            0.0,
        ),
        ("near/near-seed0", "generalise-near.json", "`residual_near=1.0`", 1.0),
        ("near/near-seed1", "generalise-near.json", "`residual_near=1.0`", 1.0),
        ("near/near06-seed0", "generalise-near.json", "`residual_near=0.6`", 0.6),
        ("near/near06-seed1", "generalise-near.json", "`residual_near=0.6`", 0.6),
        ("near/nearspeed-seed0", "generalise-nearspeed.json", SPEED, 1.0),
        ("near/nearspeed-seed1", "generalise-nearspeed.json", SPEED, 1.0),
    ],  # fmt: skip
)
def test_the_near_weight_table_is_the_runs_and_their_record(folder, record, label, near):
    """docs/generalisation.md's table of the weight that grows near obstacles: each run's
    own evaluation on its mix, its means in the record, and the distance it carries."""
    params = _weight_row(folder, record, label)
    assert params.get("residual_near", 0.0) == near and params["residual"] == 0.3
    assert params.get("residual_near_speed", False) == (label == SPEED)


MAX = "`residual_max=0` (`generalist-residual`, as shipped)"
H4 = "`residual_max=2.0 agent.target_entropy=-4`"
COST = "`residual_max=2.0 residual_cost=2.0`"


@pytest.mark.parametrize(
    ("folder", "record", "label", "grown"),
    [
        ("policies/generalist-residual-seed0", "generalise-residual.json", MAX, 0.0),
        ("policies/generalist-residual-seed1", "generalise-residual.json", MAX, 0.0),
        ("max/max-seed0", "generalise-max.json", "`residual_max=2.0`", 2.0),
        ("max/max-seed1", "generalise-max.json", "`residual_max=2.0`", 2.0),
        ("max/maxh4-seed0", "generalise-maxh4.json", H4, 2.0),
        ("max/maxh4-seed1", "generalise-maxh4.json", H4, 2.0),
        ("max/max1-seed0", "generalise-max1.json", "`residual_max=1.0`", 1.0),
        ("max/max1-seed1", "generalise-max1.json", "`residual_max=1.0`", 1.0),
        ("max/maxcost-seed0", "generalise-maxcost.json", COST, 2.0),
        ("max/maxcost-seed1", "generalise-maxcost.json", COST, 2.0),
    ],
)
def test_the_grown_weight_table_is_the_runs_and_their_record(folder, record, label, grown):
    """docs/generalisation.md's table of the weight that grows with the correction: each
    run's own evaluation on its mix, its means in the record, and the weight it carries."""
    params = _weight_row(folder, record, label)
    assert params.get("residual_max", 0.0) == grown and params["residual"] == 0.3
    assert params.get("residual_near", 0.0) == 0.0
    assert params.get("residual_cost", 0.0) == (2.0 if label == COST else 0.0)


BEFORE, AFTER = "(trained before the fix)", "(trained after it)"
FIXED = {
    "generalise-fixed": (
        ("generalist-residual-seed0", BEFORE, None),
        ("generalist-residual-seed1", BEFORE, None),
        ("residual-seed0", AFTER, "residual-seed0"),
        ("residual-seed1", AFTER, "residual-seed1"),
        ("plan follower", None, None),
    ),
    "generalise-fixed-generalist": (
        ("policies/generalist-seed0", BEFORE, None),
        ("policies/generalist-seed1", BEFORE, None),
        ("fixed/generalist-seed0", AFTER, "generalist-seed0"),
        ("fixed/generalist-seed1", AFTER, "generalist-seed1"),
    ),
}


@pytest.mark.parametrize("record", sorted(FIXED))
def test_the_tables_after_the_motion_fix_are_their_records(record):
    """docs/generalisation.md's tables after the motion fix: each policy's row of the
    record's mix table (``<record>-mix.md``) and its means in ``<record>.json``; the
    runs trained after the fix read the same on the mix in their own evaluation."""
    import re

    got = _plan_record(f"{record}.json")
    mix = {}
    for line in (ROOT / "results" / f"{record}-mix.md").read_text().splitlines():
        cell = r"([\d.]+) \[.*?"
        m = re.match(r"\| (.+?) \| ([\d.]+ \[[\d.]+, [\d.]+\]) \| " + cell + r"\| " + cell, line)
        if m:
            mix[m.group(1)] = " | ".join(m.groups()[1:])
    text = (ROOT / "docs" / "generalisation.md").read_text()
    for name, note, folder in FIXED[record]:
        d = got[name]
        fam, held, paper = _means(d)
        label = f"{name} {note}" if note else "the plan follower"
        cells = [
            mix[name],
            f"{fam:.1f}",
            f"{held:.1f} ({_share(d):.0f})",
            f"{paper:.1f}",
            f"{d['dynamic-4']['Rs']:.1f} / {d['dynamic-5']['Rs']:.1f}",
        ]
        assert f"| {label} | " + " | ".join(cells) + " |" in text, name
        if folder:
            own = _mix_cells(ROOT / "results" / "fixed" / folder).split(" | ")[0]
            assert mix[name].rsplit(" | ", 2)[0] == own


def test_runs_that_share_a_name_keep_their_rows_apart(gen):
    names = gen.run_names(["results/fixed/generalist-seed0", "results/policies/generalist-seed0"])
    assert list(names) == ["fixed/generalist-seed0", "policies/generalist-seed0"]
    assert list(gen.run_names(["a/x", "b/y"])) == ["x", "y"]
    with pytest.raises(ValueError, match="two folders are both named 'a/x'"):
        gen.run_names(["a/x", "a/x"])


def test_carrot_rows_fly_the_same_network_to_the_carrot(gen, capsys):
    import navjax

    ours = navjax.load_policy("results/policies/ours-seed0")
    plan = navjax.load_policy("results/policies/generalist-plan-seed0")
    rows = gen.with_carrot({"ours": ours, "plan": plan})
    assert list(rows) == ["ours", "ours, to the carrot", "plan"]
    carrot = rows["ours, to the carrot"]
    assert carrot.state_space == "carrot" and carrot.params is ours.params
    with pytest.raises(ValueError, match="no --run has one"):
        gen.with_carrot({"plan": plan})
    assert gen.main(["--carrot", "--run", "results/policies/generalist-plan-seed0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --carrot") and len(err.splitlines()) == 1
    # The carrot read on another plan: its fields join the network's, typed.
    ring = gen.with_carrot({"ours": ours}, {"plan_inflate": "2", "plan_inflate_cost": "2"})
    carrot = ring["ours, to the carrot plan_inflate=2 plan_inflate_cost=2.0"]
    assert dict(carrot.env_fields) == {"plan_inflate": 2, "plan_inflate_cost": 2.0}
    for argv, message in (
        (["--carrot-set", "plan_inflate=2"], "add --carrot"),
        (["--carrot", "--carrot-set", "keep=1"], "'keep' is not one of"),
        (["--carrot", "--carrot-set", "plan_inflate"], "each NAME=VALUE"),
    ):
        assert gen.main(["--run", "results/policies/ours-seed0", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1


def _flights_row(label, seed, folder, record) -> str:
    """A table row: a run's own evaluation on its mix, then its share of successes in
    its 200 flights of corridor-clutter and of dynamic-5 (benchmarks/reward_terms.py)."""
    import json

    path = ROOT / "results" / "guide" / f"reward-terms-{record}-seed{seed}.json"
    flights = json.loads(path.read_text())["scenarios"]
    share = {n: f"{flights[n]['success']['share']:.1f}" for n in flights}
    return (
        f"| {label} | {seed} | {_mix_cells(folder)} | {share['corridor-clutter']} | "
        f"{share['dynamic-5']} |"
    )


def _suites_row(label, seed, d) -> str:
    """A table row: a policy's means on the training families, held out and on the
    paper's suites, and its Rs on corridor-clutter / dead-end and on dynamic-5."""
    fam, held, paper = _means(d)
    rs = {n: f"{d[n]['Rs']:.1f}" for n in ("corridor-clutter", "dead-end", "dynamic-5")}
    return (
        f"| {label} | {seed} | {fam:.1f} | {held:.1f} | {paper:.1f} | "
        f"{rs['corridor-clutter']} / {rs['dead-end']} | {rs['dynamic-5']} |"
    )


@pytest.mark.parametrize(
    ("label", "run", "record", "guide"),
    [
        ("none", "carrot/generalist-carrot-soft", "generalise-carrot-soft.json", (0.0, 0, True)),
        ("half, to none over 500k steps", "guide/generalist-carrot-guided",
         "generalise-guided.json", (0.5, 500_000, True)),
        ("half, to none over 1 M steps", "guide/generalist-carrot-guided-long", None,
         (0.5, 1_000_000, True)),
        ("half over 500k steps, static scenes only", "guide/generalist-guided-static", None,
         (0.5, 500_000, False)),
        ("half, to none over 500k steps, from scratch", "guide/generalist-guided-scratch", None,
         (0.5, 500_000, True)),
    ],
)  # fmt: skip
def test_the_guided_tables_are_the_runs_and_their_evaluation(label, run, record, guide):
    """docs/generalisation.md's guided tables: each run's own evaluation on its mix
    (summary.json) and its means in its record; each run's guide as labelled."""
    text = (ROOT / "docs" / "generalisation.md").read_text()
    for seed in (0, 1):
        folder = ROOT / "results" / run / f"seed{seed}"
        assert f"| {label} | {seed} | {_mix_cells(folder)} |" in text
        t = config.load(folder / "config.yaml").train
        assert (t.guide, t.guide_steps, t.guide_movers) == guide
        if record:
            row = _suites_row(label, seed, _plan_record(record)[f"seed{seed}"])
            assert row in text, row


@pytest.mark.parametrize(
    ("label", "run", "record", "penalties"),
    [
        ("the paper's, 25 / 10", "generalist-guided-paper-penalties", "paper-penalties", (25, 10)),
        ("a third, 8.3 / 3.3", "generalist-guided-third-penalties", "third-penalties", (8.3, 3.3)),
        ("a tenth, 2.5 / 1.0 (`generalist-guided`)", "generalist-carrot-guided",
         "tenth-penalties", (2.5, 1.0)),
        ("a tenth, the paper's near movers (`mover_penalty=10`)",
         "generalist-guided-mover-penalty", "mover-penalty", (2.5, 1.0)),
    ],
)  # fmt: skip
def test_the_penalties_table_is_the_runs_and_their_flights(label, run, record, penalties):
    """docs/generalisation.md's guided penalties table: each run's own evaluation on its
    mix, its 200 flights of two families (benchmarks/reward_terms.py) and its penalties."""

    text = (ROOT / "docs" / "generalisation.md").read_text()
    for seed in (0, 1):
        folder = ROOT / "results" / "guide" / run / f"seed{seed}"
        assert (row := _flights_row(label, seed, folder, record)) in text, row
        p = config.load(folder / "config.yaml").env.params
        assert (p["near_penalty"], p["warn_penalty"]) == penalties
        assert p.get("mover_penalty", 0) == (10 if "mover" in run else 0)
        assert config.load(folder / "config.yaml").train.guide == 0.5


_STATIC_PAPER = (0.0, True, False, 25)
_IMITATING = (0.4, False, False, 25)


@pytest.mark.parametrize(
    ("label", "run", "record", "imitation", "seeds"),
    [
        ("none, a tenth, everywhere (`generalist-guided`)", "generalist-carrot-guided",
         "tenth-penalties", (0.0, True, True, 2.5), (0, 1)),
        ("none, the paper's, everywhere", "generalist-guided-paper-penalties",
         "paper-penalties", (0.0, True, True, 25), (0, 1)),
        ("0.4, filtered, a tenth, everywhere", "generalist-guided-imitation",
         "imitation", (0.4, True, True, 2.5), (0, 1)),
        ("none, the paper's, static scenes", "generalist-guided-static-paper",
         "static-paper", _STATIC_PAPER, (0, 1)),
        ("none, the paper's, static scenes", "generalist-guided-static-paper-s23",
         "static-paper", _STATIC_PAPER, (2, 3)),
        ("0.2, unfiltered, the paper's, static scenes", "generalist-guided-imitation-paper-02",
         "imitation-paper-02", (0.2, False, False, 25), (0, 1)),
        ("0.4, unfiltered, the paper's, static scenes (`generalist-imitation`)",
         "generalist-guided-imitation-paper", "imitation-paper", _IMITATING, (0, 1)),
        ("0.4, unfiltered, the paper's, static scenes (`generalist-imitation`)",
         "generalist-guided-imitation-paper-s23", "imitation-paper", _IMITATING, (2, 3)),
        ("0.4, unfiltered, the paper's, static scenes, guided over 1 M steps",
         "generalist-imitation-long", "imitation-long", _IMITATING, (0, 1)),
        ("0.4, unfiltered, from a tenth rising to the paper's over 500k steps, static scenes",
         "generalist-imitation-curriculum", "imitation-curriculum", _IMITATING, (0, 1)),
        ("0.4, unfiltered, the paper's, every static scene guided at first",
         "generalist-imitation-all", "imitation-all", _IMITATING, (0, 1)),
        ("1.0, unfiltered, the paper's, static scenes", "generalist-guided-imitation-paper-1",
         "imitation-paper-1", (1.0, False, False, 25), (0, 1)),
        ("0.4, filtered, the paper's, static scenes", "generalist-guided-imitation-paper-filtered",
         "imitation-paper-filtered", (0.4, True, False, 25), (0, 1)),
    ],
)  # fmt: skip
def test_the_imitation_table_is_the_runs_and_their_flights(label, run, record, imitation, seeds):
    """docs/generalisation.md's imitation table: each run's own evaluation on its mix,
    its 200 flights of two families (benchmarks/reward_terms.py), and its imitation
    weight, filter, guided scenes and near penalty as labelled."""

    text = (ROOT / "docs" / "generalisation.md").read_text()
    for seed in seeds:
        folder = ROOT / "results" / "guide" / run / f"seed{seed}"
        assert (row := _flights_row(label, seed, folder, record)) in text, row
        cfg = config.load(folder / "config.yaml")
        a, t = cfg.agent, cfg.train
        got = (a.imitation, a.imitation_filter, t.guide_movers, cfg.env.params["near_penalty"])
        assert got == imitation
        steps = 1_000_000 if run.endswith("-long") else 500_000
        share = 1.0 if run.endswith("-all") else 0.5
        assert (t.guide, t.guide_steps, cfg.seed) == (share, steps, seed)
        curriculum = (0.1, 500_000) if run.endswith("-curriculum") else (1.0, 0)
        assert (t.penalty_from, t.penalty_steps) == curriculum


@pytest.mark.parametrize(
    ("label", "run", "record"),
    [
        ("`generalist-guided`", "generalist-carrot-guided", "generalise-guided.json"),
        ("`generalist-imitation`", "generalist-guided-imitation-paper",
         "generalise-imitation.json"),
    ],
)  # fmt: skip
def test_the_imitation_suites_table_is_its_records(label, run, record):
    """docs/generalisation.md's imitation table on the suites: each seed's means in the
    record of benchmarks/generalise.py, for the runs the record flew."""
    import json

    text = (ROOT / "docs" / "generalisation.md").read_text()
    got = _plan_record(record)
    flown = json.loads((ROOT / "results" / record).read_text())
    for seed in (0, 1):
        assert (row := _suites_row(label, seed, got[f"seed{seed}"])) in text, row
        assert f"results/guide/{run}/seed{seed}" in json.dumps(flown)


def test_the_default_to_the_carrot_table_is_the_record():
    """docs/generalisation.md's table of the current default flown to the carrot: its
    held-out and paper means and three families, from the record."""
    got = _plan_record("generalise-default-carrot.json")
    text = (ROOT / "docs" / "generalisation.md").read_text()
    for name in ("default-run", "default-run, to the carrot"):
        d = got[name]
        held = sum(d[n]["Rs"] for n in d if n.startswith("heldout/")) / 10
        paper = sum(d[n]["Rs"] for n in d if n.startswith(("density-", "dynamic-"))) / 10
        cup, wall, rooms = (d[f"heldout/{n}"] for n in ("cup-wide", "wall-tilted", "rooms-turned"))
        row = (
            f"| {name} | {held:.1f} ({_share(d):.0f}) | {paper:.1f} | "
            f"{cup['Rs']:.1f} / {cup['Rl']:.1f} | {wall['Rs']:.1f} | {rooms['Rs']:.1f} |"
        )
        assert row in text, row
    # The default's own row is the README's.
    assert "| default-run | 27.9 (28) | 94.2 |" in (ROOT / "README.md").read_text()


def test_records_join_in_the_order_given(gen, tmp_path, capsys):
    """``--join``: one record of the rows of several, each suite's policies in the order
    given, with its tables and figure; records of other suites are one line."""
    import json

    def record(suites_, name, argv):
        rows = [{"suite": s, "episodes": 2, "moving": False, "bound": 100.0, "bound_untimed": 100.0,
                 "policies": {name: {"Rs": 50.0, "Rc": 0.0, "Rl": 50.0, "of_bound": 50.0,
                                     "path_over_shortest": None}}} for s in suites_]  # fmt: skip
        path = tmp_path / f"{name}.json"
        machine = {"cpu": "cpu", "cores": 2, "matmul_gflops": 1.0}
        record = {"argv": argv, "rows": rows, "seconds": 1.0, "machine": machine}
        path.write_text(json.dumps(record))
        return str(path)

    a = record(["heldout/x", "density-1"], "a", ["--follower"])
    b = record(["heldout/x", "density-1"], "b", ["--follower", "--follower-set", "plan_inflate=2"])
    out = tmp_path / "joined.json"
    argv = ["--join", a, b, "--out", str(out), "--figure", str(tmp_path / "f.png")]
    assert gen.main(argv) == 0
    joined = json.loads(out.read_text())
    assert [list(r["policies"]) for r in joined["rows"]] == [["a", "b"], ["a", "b"]]
    assert joined["argv"] == ["--follower"] and joined["added"][0]["argv"][-1] == "plan_inflate=2"
    assert "| a | 50.0 (50) | 50.0 |" in out.with_suffix(".md").read_text()
    assert (tmp_path / "f.png").stat().st_size > 1000
    c = record(["heldout/y"], "c", [])
    capsys.readouterr()
    assert gen.main(["--join", a, c, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: --join {c}: its suites are not those of {a}"


RING = "plan follower plan_inflate=2 plan_inflate_cost=2"


def test_the_timeout_table_is_its_record():
    """docs/generalisation.md's table of the plan follower in 500 and 2,000 steps, with
    the ring closed and costly: each family's row, from the joined record."""
    got = _plan_record("generalise-follower-ring.json")
    text = (ROOT / "docs" / "generalisation.md").read_text()
    names = ["plan follower", "plan follower (2000 steps)", RING, f"{RING} (2000 steps)"]
    bounds = {r["suite"]: r for r in _rows("generalise-follower-ring.json")}
    for suite in got["plan follower"]:
        if suite.startswith(("density-", "dynamic-")):
            continue
        r = bounds[suite]
        bound = f"{r['bound']:.1f}" + (" (static part)" if r["moving"] else "")
        cells = " | ".join(f"{got[n][suite]['Rs']:.1f}" for n in names)
        assert (row := f"| {suite} | {bound} | {cells} |") in text, row
    held = " | ".join(f"{_means(got[n])[1]:.1f}" for n in names)
    assert f"| held-out mean | 97.8 | {held} |" in text


def _rows(name: str) -> list:
    import json

    return json.loads((ROOT / "results" / name).read_text())["rows"]


def test_the_ring_settings_table_is_its_record():
    """The table of the plan's ring on the mix is the record's, row for row."""
    record = (ROOT / "results" / "follower-ring.md").read_text().split("\n\n")[0]
    assert record.count("\n") == 10
    assert record in (ROOT / "docs" / "generalisation.md").read_text()


@pytest.mark.parametrize("seed", [0, 1])
def test_the_ring_correction_row_is_its_run_and_record(seed):
    """The row of each `generalist-ring` seed: its run's own final evaluation, and its
    means and families on the suites from the record; the shipped folder is the run's."""
    import json

    run = ROOT / "results" / "soft" / "residual-soft" / f"seed{seed}"
    shipped = ROOT / "results" / "policies" / f"generalist-ring-seed{seed}"
    assert (run / "summary.json").read_text() == (shipped / "summary.json").read_text()
    assert (run / "policy" / "config.yaml").read_text() == (shipped / "config.yaml").read_text()
    d = _plan_record("generalise-ring.json")[f"seed{seed}"]
    fam, held, paper = _means(d)
    ev = json.loads((run / "summary.json").read_text())["eval"]
    lo, hi = ev["Rs"]["ci95"]
    row = (
        f"| generalist-ring-seed{seed} | {ev['Rs']['value']:.1f} [{lo:.1f}, {hi:.1f}] | "
        f"{ev['Rc']['value']:.1f} | {ev['Rl']['value']:.1f} | {fam:.1f} | {held:.1f} "
        f"({_share(d):.0f}) | {paper:.1f} | {d['dynamic-4']['Rs']:.1f} / "
        f"{d['dynamic-5']['Rs']:.1f} | {d['corridor-clutter']['Rs']:.1f} / "
        f"{d['dead-end']['Rs']:.1f} |"
    )
    assert row in (ROOT / "docs" / "generalisation.md").read_text(), row


def test_the_ring_paper_table_is_its_sweep():
    """The table of `generalist-ring` against `ours-seed0` on the paper's scenes is the
    sweep's record, scene by scene."""
    import csv

    with (ROOT / "results" / "ring-sweep" / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    text = (ROOT / "docs" / "generalisation.md").read_text()
    runs = [f"results/policies/{n}" for n in ("ours-seed0", "generalist-ring-seed0",
                                              "generalist-ring-seed1")]  # fmt: skip
    by = {(r["run"], r["scene"]): r for r in rows}
    assert all(int(r["episodes"]) == 1000 for r in rows) and len(rows) == 30
    for scene in sorted({r["scene"] for r in rows}):
        cells = " | ".join(
            f"{float(r['Rs']):.1f} [{float(r['Rs_lo']):.1f}, {float(r['Rs_hi']):.1f}]"
            for r in (by[run, scene] for run in runs)
        )
        assert f" | {cells} |" in text and f"| {scene} | " in text, scene


def test_the_quick_generalists_table_is_its_runs():
    """docs/generalisation.md, "A quick generalist": each run's row is its summary (the
    runner's clock, the export, the first chunk, the final evaluation, the matmul), its
    command's wall time from its log, and its suites' means from the record."""
    import json
    import re

    record = json.loads((ROOT / "results" / "generalise-all.json").read_text())
    doc = (ROOT / "docs" / "generalisation.md").read_text()
    runs = {
        "seed 0 (`q-seed0`)": ("quick/q-seed0", "quick/q-seed0.log", "quick-run"),
        "seed 1 (`q-seed1`)": ("quick/q-seed1", "quick/q-seed1.log", "q-seed1"),
        "seed 2 (`q-seed2`)": ("quick/q-seed2", "quick/q-seed2.log", "q-seed2"),
        "seed 0 from a fresh clone, install included (`quick-run`)": (
            "quick-run",
            "quick-run/command.log",
            "quick-run",
        ),
    }
    for label, (folder, log, row) in runs.items():
        summary = json.loads((ROOT / "results" / folder / "summary.json").read_text())
        wall = float(re.search(r"rc=0 wall=([\d.]+)", (ROOT / "results" / log).read_text())[1])
        rs = summary["eval"]["Rs"]
        held = [r["policies"][row] for r in record["rows"] if r["suite"].startswith("heldout/")]
        paper = [
            r["policies"][row] for r in record["rows"] if not r["suite"].startswith("heldout/")
        ]
        mean = sum(x["Rs"] for x in held) / len(held)
        line = (
            f"| {label} | {wall:.1f} | {summary['total_seconds']:.1f} | "
            f"{summary['train_seconds']:.1f} | {summary['first_chunk_seconds']:.1f} | "
            f"{rs['value']:.1f} [{rs['ci95'][0]:.1f}, {rs['ci95'][1]:.1f}] | "
            f"{mean:.1f} ({sum(x['of_bound'] for x in held) / len(held):.0f}) | "
            f"{sum(x['Rs'] for x in paper) / len(paper):.1f} | "
            f"{summary['machine']['matmul_gflops']:.0f} |"
        )
        assert line in doc, line
