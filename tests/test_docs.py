"""The docs: the mkdocs site builds with --strict; the README stays a short front door."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(
    importlib.util.find_spec("mkdocs") is None,
    reason="mkdocs is not installed (it comes with the dev extra: pip install -e '.[dev]')",
)
def test_docs_build_strict(tmp_path):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-40:])
    assert proc.returncode == 0, f"mkdocs build --strict failed ({proc.returncode}):\n{tail}"


def test_readme_is_short_and_keeps_the_two_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) <= 150, f"README.md has {len(lines)} lines, at most 150"
    first_block = re.search(r"^```[^\n]*\n(.*?)^```", text, flags=re.S | re.M)
    assert first_block is not None, "README.md has no fenced block"
    assert "python -m navjax.train" in first_block.group(1)
    assert "python -m pytest" in first_block.group(1)


def test_the_readme_default_table_is_the_default_commands_run():
    """README.md's "What the default run gives": results/quick-run, the first command's
    own run from a fresh clone (its summary, metrics and command.log)."""
    import json

    run = ROOT / "results" / "quick-run"
    summary = json.loads((run / "summary.json").read_text())
    log = (run / "command.log").read_text()
    wall = float(re.search(r"rc=0 wall=([\d.]+)", log).group(1))
    assert "python -m navjax.train'" in log.splitlines()[0]  # the README's command, no --config
    rs = summary["eval"]["Rs"]
    lo, hi = rs["ci95"]
    expected = [
        f"| the first command under `date`, fresh clone, install included | "
        f"{int(wall // 60)} min {round(wall % 60)} s |",
        f"| the runner's clock: to the exported policy; to its evaluation on 1,000 episodes | "
        f"{summary['train_seconds']:.0f} s; {summary['total_seconds']:.0f} s |",
        f"| final deterministic policy, its training mix, 1,000 fresh episodes | "
        f"**Rs {rs['value']:.1f}%** [{lo:.1f}, {hi:.1f}] |",
        f"| trained | {summary['env_steps'] // 1000}k env steps, {summary['episodes']} episodes, "
        f"{summary['chunks']} chunks |",
        f"f32 matmul {summary['machine']['matmul_gflops']:.0f} GFLOP/s right after",
    ]
    readme = (ROOT / "README.md").read_text()
    for line in expected:
        assert line in readme, line
    assert summary["eval"]["episodes"] == 1000 and (run / "config.yaml").is_file()
    assert "name: generalist-quick" in (run / "config.yaml").read_text()
