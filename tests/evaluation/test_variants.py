"""benchmarks/variants.py: pooled Rs and seed-level differences from sweep CSVs."""

from __future__ import annotations

import csv

import pytest

from navjax.evaluation import tables

FIELDS = ["run", "model", "scene", "episodes", "successes", "collisions", "timeouts"]


@pytest.fixture(scope="module")
def variants(load_benchmark):
    return load_benchmark("variants")


def write_csv(path, model, successes_per_seed):
    """Rows for every paper scene; seed k succeeds successes_per_seed[k] times in 100."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for k, succ in enumerate(successes_per_seed):
            for scene in tables.DENSITY + tables.DYNAMIC:
                w.writerow(
                    dict(
                        run=f"{model}-seed{k}",
                        model=model,
                        scene=scene,
                        episodes=100,
                        successes=succ,
                        collisions=100 - succ,
                        timeouts=0,
                    )
                )
    return path


def test_report_pools_seeds_and_tests_each_variant_against_the_first(variants, tmp_path):
    base = write_csv(tmp_path / "a.csv", "ours", [80, 82, 84])
    better = write_csv(tmp_path / "b.csv", "navjax", [90, 91, 92])
    out = tmp_path / "report.md"
    text = variants.main([f"base={base}:ours", f"new={better}", f"same={base}", "--out", str(out)])
    assert out.read_text() == text
    lines = text.splitlines()
    base_row = next(line for line in lines if line.startswith("| base |"))
    assert base_row.count("82.0") == 11  # ten scenes and their mean
    assert "| new | 3 | 91.0 |" in text
    new_claim = next(line for line in lines if line.startswith("| new > base |"))
    assert new_claim.count("> +9.0") == 10 and new_claim.endswith("10 of 10 |")
    same_claim = next(line for line in lines if line.startswith("| same > base |"))
    assert same_claim.count("~ +0.0") == 10 and same_claim.endswith("0 of 10 |")


def test_bad_entries_say_what_is_wrong(variants, tmp_path):
    two = tmp_path / "two.csv"
    write_csv(two, "ours", [50])
    with open(two, "a", newline="") as f:
        csv.DictWriter(f, fieldnames=FIELDS).writerow(
            dict(
                run="x",
                model="sac",
                scene="density-1",
                episodes=1,
                successes=1,
                collisions=0,
                timeouts=0,
            )
        )
    for entry, message in (
        ("nolabel", "is not LABEL=CSV"),
        (f"a={tmp_path / 'missing.csv'}", "does not exist"),
        (f"a={two}", "holds models \\['ours', 'sac'\\]"),
        (f"a={two}:td3", "no rows of model 'td3'"),
    ):
        with pytest.raises(SystemExit, match=message):
            variants.main([entry])
    with pytest.raises(SystemExit, match="labels must differ"):
        variants.main([f"a={two}:ours", f"a={two}:sac"])
