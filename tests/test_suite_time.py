"""benchmarks/suite_time.py: the suite's seconds by module, and JAX's share of them."""

import json

import pytest


@pytest.fixture(scope="module")
def bench(load_benchmark):
    return load_benchmark("suite_time")


def test_the_processes_reports_add_up_by_module(bench, tmp_path):
    a = {"tests/a.py": {"wall_s": 10.0, "compile_s": 6.0, "tests": 2}}
    b = {"tests/a.py": {"wall_s": 5.0, "trace_s": 1.0, "tests": 1}, "tests/b.py": {"wall_s": 2.0}}
    (tmp_path / "process-1.json").write_text(json.dumps(a))
    (tmp_path / "process-2.json").write_text(json.dumps(b))
    modules = bench.merge(tmp_path)
    assert modules["tests/a.py"] == {"wall_s": 15.0, "compile_s": 6.0, "trace_s": 1.0, "tests": 3}
    total = bench.totals(modules)
    assert total["wall_s"] == 17.0 and total["tests"] == 3 and total["lower_s"] == 0.0
    record = {
        "modules": modules,
        "totals": total,
        "marker": "not slow",
        "paths": [],
        "warm": False,
        "pytest": {"last_line": "3 passed in 9s", "seconds": 9.5},
        "machine": {"cpu": "cpu", "cores": 2, "matmul_gflops": 100.0},
    }
    text = bench.table(record, top=1)
    assert "| `tests/a.py` | 3 | 15.0 | 1.0 | 0.0 | 6.0 | 0.0 | 47% |" in text
    assert "tests/b.py" not in text  # beyond --top
    assert '`python -m pytest -m "not slow"` (3 passed in 9s; 10 s, empty cache)' in text
    assert '`python -m pytest -m "not slow" -n 3` (' in bench.table({**record, "workers": 3}, 1)
    (tmp_path / "tests-1.json").write_text(json.dumps({"a::x": 3.0, "a::y": 9.0}))
    (tmp_path / "tests-2.json").write_text(json.dumps({"b::z": 5.0}))
    assert bench.slowest(tmp_path, 2) == [("a::y", 9.0), ("b::z", 5.0)]
    summary = ["FAILED tests/a.py::x - AssertionError: no", "ERROR tests/b.py::y", "1 failed"]
    assert bench.failures(summary) == ["tests/a.py::x", "tests/b.py::y"]
    one = {"reset": {"compile_s": 2.0, "compiles": 2, "trace_s": 0.5, "modules": ["a"]}}
    two = {"reset": {"compile_s": 1.5, "compiles": 1, "modules": ["b"]}}
    two["step"] = {"compile_s": 3.0, "compiles": 1, "modules": ["b"]}
    (tmp_path / "programs-1.json").write_text(json.dumps(one))
    (tmp_path / "programs-2.json").write_text(json.dumps(two))
    rows = bench.programs(tmp_path, 5)
    assert [r["name"] for r in rows] == ["reset", "step"]
    assert rows[0] == {
        "name": "reset",
        **{"compile_s": 3.5, "compiles": 3, "trace_s": 0.5, "lower_s": 0.0},
        "modules": ["a", "b"],
    }  # records without tracing or lowering (made before they were kept) count 0
    assert "| `reset` | 3 | 3.5 | 0.5 | 0.0 | 2 |" in bench.program_table(rows)


@pytest.mark.slow
def test_a_run_reports_each_module_and_its_compilation(bench, tmp_path, capsys):
    out = tmp_path / "suite.json"
    test = "tests/env/test_dynamics.py"
    assert bench.main(["--marker", "not slow", "--out", str(out), "--", "-n0", test]) == 0
    record = json.loads(out.read_text())
    module = record["modules"][test]
    assert module["tests"] >= 5 and module["compiles"] >= 1
    assert 0 < module["compile_s"] < module["wall_s"]
    assert record["pytest"]["returncode"] == 0 and record["machine"]["matmul_gflops"] > 0
    assert f"| `{test}` |" in capsys.readouterr().out
    names = [name for name, _ in record["slowest_tests"]]
    assert names and all(name.startswith(test + "::") for name in names)
    compiled = record["programs"]
    assert compiled and all(set(p["modules"]) <= {test, "(collection)"} for p in compiled)
    assert sum(p["compiles"] for p in compiled) <= sum(
        m.get("compiles", 0) for m in record["modules"].values()
    )


def test_the_workers_go_to_pytest_and_a_bad_count_is_one_line(bench, tmp_path, capsys, monkeypatch):
    ran = []

    def fake_run(cmd, **kw):
        ran.append(cmd)
        return bench.subprocess.CompletedProcess(cmd, 5, "no tests ran in 0.01s\n", "")

    monkeypatch.setattr(bench.subprocess, "run", fake_run)
    result = bench.run_suite("not slow", ["tests/x.py"], True, tmp_path, workers=3)
    assert ran[0][-4:] == ["not slow", "-n", "3", "tests/x.py"]
    assert result["returncode"] == 5 and result["last_line"] == "no tests ran in 0.01s"
    bench.run_suite(None, [], True, tmp_path)
    assert "-n" not in ran[1]  # pyproject's own
    assert bench.main(["--workers", "0", "--out", str(tmp_path / "x.json")]) == 2
    assert capsys.readouterr().err.strip() == "error: --workers must be >= 1"
    assert not (tmp_path / "x.json").exists()


def test_a_failing_run_keeps_pytests_output_and_says_where(bench, tmp_path, capsys, monkeypatch):
    report = "FAILED tests/a.py::x - AssertionError: no\n1 failed, 2 passed in 1.00s\n"

    def fake_run(cmd, **kw):
        return bench.subprocess.CompletedProcess(cmd, 1, "E   assert 1 == 2\n" + report, "")

    monkeypatch.setattr(bench.subprocess, "run", fake_run)
    assert bench.main(["--out", str(tmp_path / "x.json")]) == 1
    err = capsys.readouterr().err.strip()
    log = tmp_path / "x.pytest.log"
    assert err == (
        "error: pytest exited 1: 1 failed, 2 passed in 1.00s; failed: tests/a.py::x; "
        f"pytest's output in {log}"
    )
    assert "assert 1 == 2" in log.read_text() and not (tmp_path / "x.json").exists()


@pytest.mark.slow  # a pytest of its own
def test_a_failing_selection_is_one_line(bench, tmp_path, capsys):
    assert (
        bench.main(["--out", str(tmp_path / "x.json"), "--", "-n0", "tests/no_such_file.py"]) == 1
    )
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: pytest exited 4: ") and "\n" not in err
    assert not (tmp_path / "x.json").exists()
