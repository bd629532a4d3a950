"""Where the test suite's time goes: each test module's seconds, and how many of them
JAX spent tracing, lowering, compiling, and loading programs from the cache.

Runs ``python -m pytest`` (with ``--marker`` as ``-m``) once, with an empty test
compilation cache of its own unless ``--warm``, and reads what each pytest process
reports (``NAVJAX_TEST_COMPILE_REPORT``, `tests/conftest.py`). The processes that tests
start themselves (the command-line, fault and notebook tests) are counted in their
module's seconds, not in its compilation.

    python benchmarks/suite_time.py                       # the whole suite, cold
    python benchmarks/suite_time.py --marker "not slow"   # the quick selection
    python benchmarks/suite_time.py --marker "not slow" --top 30 -- tests/env
    python benchmarks/suite_time.py --workers 3           # three xdist processes

Prints the totals, the ``--top`` modules by seconds, the ``--top`` slowest tests and
the ``--top`` programs by compile seconds, with their tracing and lowering (by the name
JAX compiles them under, with the modules that compiled them); writes ``--out``
(default ``results/speed/suite.json``) with every module, those tests and programs,
pytest's last line, the machine and its f32 matmul GFLOP/s. When pytest fails, it writes
pytest's output beside ``--out`` instead (``.pytest.log``) and says so in its error line.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("wall_s", "trace_s", "lower_s", "compile_s", "cache_load_s")


def run_suite(
    marker: str | None, paths: list[str], warm: bool, report: Path, workers: int | None = None
) -> dict:
    """Run pytest once (with ``workers`` xdist processes, else pyproject's); its exit
    status, seconds and last line."""
    env = dict(os.environ, NAVJAX_TEST_COMPILE_REPORT=str(report))
    with tempfile.TemporaryDirectory(prefix="navjax-suite-cache-") as cache:
        if not warm:
            env["NAVJAX_CACHE_DIR"] = cache
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
        cmd += ["-m", marker] if marker else []
        cmd += ["-n", str(workers)] if workers else []
        t0 = time.perf_counter()
        proc = subprocess.run([*cmd, *paths], cwd=ROOT, env=env, capture_output=True, text=True)
        seconds = time.perf_counter() - t0
    lines = [x for x in proc.stdout.strip().splitlines() if x.strip()] or ["(no output)"]
    return {
        "returncode": proc.returncode,
        "seconds": seconds,
        "last_line": lines[-1],
        "failed": failures(lines),
        "output": proc.stdout + proc.stderr,
    }


def failures(lines: list[str]) -> list[str]:
    """The tests that pytest's summary (``-ra``) names as failed or in error."""
    return [x.split()[1] for x in lines if x.startswith(("FAILED ", "ERROR ")) and " " in x]


def merge(report: Path) -> dict[str, dict]:
    """Every pytest process's report, added up by module."""
    modules: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for path in sorted(report.glob("process-*.json")):
        for module, figures in json.loads(path.read_text()).items():
            modules[module].update(figures)
    return {m: dict(c) for m, c in modules.items()}


def slowest(report: Path, top: int) -> list[tuple[str, float]]:
    """The ``top`` tests by seconds (setup, call and teardown), over every process."""
    seconds: dict[str, float] = {}
    for path in sorted(report.glob("tests-*.json")):
        seconds.update(json.loads(path.read_text()))
    return sorted(seconds.items(), key=lambda kv: -kv[1])[:top]


def programs(report: Path, top: int) -> list[dict]:
    """The ``top`` programs by compile seconds, added up over every process."""
    merged: dict[str, dict] = {}
    for path in sorted(report.glob("programs-*.json")):
        for name, p in json.loads(path.read_text()).items():
            m = merged.setdefault(
                name,
                {"name": name, "compile_s": 0.0, "compiles": 0, "trace_s": 0.0, "lower_s": 0.0},
            )
            for field in ("compile_s", "compiles", "trace_s", "lower_s"):
                m[field] += p.get(field, 0)
            m["modules"] = sorted(set(m.get("modules", [])) | set(p["modules"]))
    return sorted(merged.values(), key=lambda m: -m["compile_s"])[:top]


def program_table(rows: list[dict]) -> str:
    head = (
        "| program | compiles | compile seconds | tracing | lowering | modules |\n"
        "|---|---:|---:|---:|---:|---:|"
    )
    body = [
        f"| `{r['name']}` | {r['compiles']} | {r['compile_s']:.1f} | {r['trace_s']:.1f} "
        f"| {r['lower_s']:.1f} | {len(r['modules'])} |"
        for r in rows
    ]
    return "\n".join([head, *body])


def totals(modules: dict[str, dict]) -> dict:
    return {f: sum(m.get(f, 0.0) for m in modules.values()) for f in (*FIELDS, "tests")}


def table(record: dict, top: int) -> str:
    def row(name, m):
        wall = m.get("wall_s", 0.0)
        jax_s = sum(m.get(f, 0.0) for f in FIELDS[1:])
        share = f"{100 * jax_s / wall:.0f}%" if wall else ""
        cells = [f"{m.get(f, 0.0):.1f}" for f in FIELDS]
        return f"| {name} | {int(m.get('tests', 0))} | " + " | ".join(cells) + f" | {share} |"

    head = (
        "| module | tests | seconds | tracing | lowering | compiling | cache loads | "
        "JAX's share |\n|---|---:|---:|---:|---:|---:|---:|---:|"
    )
    modules = record["modules"]
    ranked = sorted(modules, key=lambda m: -modules[m].get("wall_s", 0.0))[:top]
    rows = [row("**all**", record["totals"]), *(row(f"`{m}`", modules[m]) for m in ranked)]
    m = record["machine"]
    marker = f' -m "{record["marker"]}"' if record["marker"] else ""
    marker += f" -n {record['workers']}" if record.get("workers") else ""
    marker += "".join(f" {p}" for p in record["paths"])
    cache = "warm cache" if record["warm"] else "empty cache"
    foot = (
        f"`python -m pytest{marker}` ({record['pytest']['last_line']}; "
        f"{record['pytest']['seconds']:.0f} s, {cache}) · {m['cpu']}, {m['cores']} cores, "
        f"f32 matmul {m.get('matmul_gflops')} GFLOP/s"
    )
    return "\n".join([head, *rows, "", foot])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--marker", default=None, help='pytest -m expression, e.g. "not slow"')
    ap.add_argument("--warm", action="store_true", help="keep the test compilation cache")
    ap.add_argument("--top", type=int, default=15, help="modules in the table")
    ap.add_argument(
        "--workers", type=int, default=None, help="pytest-xdist processes (default: pyproject's)"
    )
    ap.add_argument("--out", default="results/speed/suite.json")
    ap.add_argument("paths", nargs="*", help="test paths (after --)")
    args = ap.parse_args(argv)
    if args.top < 1:
        print("error: --top must be >= 1", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print("error: --workers must be >= 1", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="navjax-suite-report-") as folder:
        result = run_suite(args.marker, args.paths, args.warm, Path(folder), args.workers)
        modules = merge(Path(folder))
        tests = slowest(Path(folder), args.top)
        compiled = programs(Path(folder), args.top)
    output = result.pop("output")
    if result["returncode"] not in (0, 5) or not modules:
        why = f"pytest exited {result['returncode']}: {result['last_line']}"
        if result["failed"]:
            why += "; failed: " + ", ".join(result["failed"])
        log = Path(args.out).with_suffix(".pytest.log")
        try:
            log.parent.mkdir(parents=True, exist_ok=True)
            log.write_text(output)
            why += f"; pytest's output in {log}"
        except OSError:
            pass
        print(f"error: {why}", file=sys.stderr)
        return 1
    from navjax.xla import configure_cpu, machine

    configure_cpu()
    record = {
        "marker": args.marker,
        "paths": args.paths,
        "warm": args.warm,
        "workers": args.workers,
        "pytest": result,
        "totals": totals(modules),
        "modules": modules,
        "slowest_tests": tests,
        "programs": compiled,
        "machine": machine(),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2))
    print(table(record, args.top))
    print("\n| slowest test | seconds |\n|---|---:|")
    print("\n".join(f"| `{name}` | {sec:.1f} |" for name, sec in tests))
    print("\n" + program_table(compiled))
    return 0


if __name__ == "__main__":
    sys.exit(main())
