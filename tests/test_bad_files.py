"""Every kind of file a user hands navjax, wrong in each way we know of, through the
command that reads it: exit code 2 and one line on stderr, ``error: ...``, naming the
file and what is wrong; no traceback, and nothing written.

The kinds: config files (``navjax.train --config``), scene files (``--scenario``,
``env.scenario``), suite files (``navjax.suite show``, ``navjax.evaluate --suite``) and
policy directories (``navjax.evaluate --run``, ``navjax.export --run``). Nothing here
compiles: every file is refused before any program is built.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from navjax import evaluate, export, suite
from navjax import train as train_lib

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "results" / "default-run" / "policy"
SUITE = ROOT / "suites" / "density-1.npz"

YAML_TAG = "name: !!python/object/apply:os.system ['echo hi']\n"
BAD_YAML = "train: [1, 2\n"
NOT_UTF8 = b"\xff\xfe\x00 not text"
A_LIST = "- 1\n- 2\n"


def _write(path: Path, content: str | bytes) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


def _config(tmp, content):
    return ["--config", str(_write(tmp / "bad.yaml", content)), f"run_dir={tmp / 'runs'}"]


def _scene(tmp, content):
    return [
        "--config",
        str(ROOT / "configs" / "smoke.yaml"),
        f"run_dir={tmp / 'runs'}",
        f"env.scenario={_write(tmp / 'scene.yaml', content)}",
    ]


def _policy(tmp, break_it):
    """A copy of the published default policy, broken by ``break_it(dir)``."""
    directory = tmp / "policy"
    shutil.copytree(POLICY, directory)
    break_it(directory)
    return directory


def _torn_actor(directory: Path):
    for f in (directory / "actor").rglob("*"):
        if f.is_file() and f.stat().st_size > 64:
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 3])


def _torn_suite(tmp):
    return _write(tmp / "torn.npz", SUITE.read_bytes()[: SUITE.stat().st_size // 2])


def _foreign_suite(tmp):
    np.savez(tmp / "foreign.npz", x=np.zeros(3))
    return tmp / "foreign.npz"


# (label, the command's main, its arguments made in a temporary folder, the message)
CASES = [
    # Config files.
    (
        "config: a Python tag",
        train_lib.main,
        lambda t: _config(t, YAML_TAG),
        "is not valid YAML at line 1, column 7: could not determine a constructor",
    ),
    (
        "config: broken YAML",
        train_lib.main,
        lambda t: _config(t, BAD_YAML),
        "is not valid YAML at line 2",
    ),
    (
        "config: not UTF-8",
        train_lib.main,
        lambda t: _config(t, NOT_UTF8),
        "cannot be read (UnicodeDecodeError",
    ),
    ("config: a list", train_lib.main, lambda t: _config(t, A_LIST), "must hold a mapping of keys"),
    ("config: an unknown key", train_lib.main, lambda t: _config(t, "trian: {}\n"), "trian"),
    (
        "config: a directory",
        train_lib.main,
        lambda t: ["--config", str(t), f"run_dir={t / 'runs'}"],
        "is a directory",
    ),
    (
        "config: missing",
        train_lib.main,
        lambda t: ["--config", str(t / "none.yaml")],
        "does not exist",
    ),
    # Scene files.
    (
        "scene: a Python tag",
        train_lib.main,
        lambda t: _scene(t, "start: !!python/object/apply:os.system ['echo hi']\n"),
        "not valid YAML",
    ),
    ("scene: a list", train_lib.main, lambda t: _scene(t, A_LIST), "expected a mapping"),
    ("scene: not UTF-8", train_lib.main, lambda t: _scene(t, NOT_UTF8), "cannot be read"),
    (
        "scene: no goal",
        train_lib.main,
        lambda t: _scene(t, "start: [0, 0]\n"),
        "missing field 'goal'",
    ),
    (
        "scene: bad scene for evaluate",
        evaluate.main,
        lambda t: ["--run", str(POLICY), "--scenario", str(_write(t / "s.yaml", BAD_YAML))],
        "not valid YAML at line",
    ),
    # Suite files.
    (
        "suite: torn",
        suite.main,
        lambda t: ["show", str(_torn_suite(t))],
        "not a readable suite file",
    ),
    (
        "suite: foreign",
        suite.main,
        lambda t: ["show", str(_foreign_suite(t))],
        "not a navjax suite",
    ),
    ("suite: missing", suite.main, lambda t: ["show", str(t / "none.npz")], "no such suite file"),
    (
        "suite: torn, for evaluate",
        evaluate.main,
        lambda t: ["--run", str(POLICY), "--suite", str(_torn_suite(t))],
        "not a readable suite file",
    ),
    # Policy directories.
    (
        "policy: missing",
        evaluate.main,
        lambda t: ["--run", str(t / "none")],
        "no such run or policy directory",
    ),
    (
        "policy: no config",
        evaluate.main,
        lambda t: ["--run", str(_policy(t, lambda d: (d / "config.yaml").unlink()))],
        "missing config",
    ),
    (
        "policy: a Python tag in its config",
        evaluate.main,
        lambda t: ["--run", str(_policy(t, lambda d: _write(d / "config.yaml", YAML_TAG)))],
        "bad config",
    ),
    (
        "policy: no checkpoint",
        evaluate.main,
        lambda t: ["--run", str(_policy(t, lambda d: shutil.rmtree(d / "actor")))],
        "missing checkpoint",
    ),
    (
        "policy: a torn checkpoint",
        evaluate.main,
        lambda t: ["--run", str(_policy(t, _torn_actor))],
        "checkpoint",
    ),
    (
        "policy: a torn checkpoint, for export",
        export.main,
        lambda t: ["--run", str(_policy(t, _torn_actor)), "--onnx", str(t / "p.onnx")],
        "checkpoint",
    ),
]


@pytest.mark.parametrize("label,main,make_args,message", CASES, ids=[c[0] for c in CASES])
def test_a_bad_file_gets_one_line(tmp_path, capsys, label, main, make_args, message):
    args = make_args(tmp_path)
    before = sorted(p for p in tmp_path.rglob("*"))
    assert main(args) == 2
    out = capsys.readouterr()
    err = out.err.strip()
    assert err.startswith("error: "), (label, out.err)
    assert "\n" not in err and "Traceback" not in out.err + out.out, (label, out.err)
    assert message in err, (label, err)
    # Nothing written: no run folder, no ONNX file, no new file anywhere.
    assert sorted(p for p in tmp_path.rglob("*")) == before, label
