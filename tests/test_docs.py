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
