"""A command's end (`navjax.shutdown.exit`): its exit status, the atexit handlers run
and what they write kept, the garbage collector's objects frozen; every command ends
through it."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROGRAM = """
import atexit, gc, sys
from navjax import shutdown

def last_words():
    with open(sys.argv[1], "w") as f:
        f.write(f"frozen {gc.get_freeze_count() > 0}")

atexit.register(last_words)
shutdown.exit(int(sys.argv[2]))
"""


@pytest.mark.parametrize("status", [0, 3])
def test_the_status_is_kept_and_atexit_still_writes(tmp_path, status):
    out = tmp_path / "atexit.txt"
    p = subprocess.run(
        [sys.executable, "-c", PROGRAM, str(out), str(status)], cwd=ROOT, capture_output=True
    )
    assert p.returncode == status, p.stderr
    assert out.read_text() == "frozen True" and p.stderr == b""


@pytest.mark.parametrize("command", ["train", "evaluate", "suite", "export", "distributed"])
def test_every_command_ends_through_it(command):
    source = (ROOT / "navjax" / f"{command}.py").read_text()
    assert source.rstrip().endswith("shutdown.exit(main())")
