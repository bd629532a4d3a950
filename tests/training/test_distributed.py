"""Data parallel over devices and over processes: two processes of one CPU device each
(connected by JAX's distributed runtime, gloo collectives) train what one process of
two devices trains, to float tolerance; they share a run folder, and when one dies the
other stops in one line, and a resume of both ends as the uninterrupted run does."""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

import navjax

ROOT = Path(__file__).resolve().parents[2]
SMOKE = str(ROOT / "configs" / "smoke.yaml")


# A run folder over two processes: 6 chunks, a checkpoint every 2, held-out every 2.
FOLDER_RUN = [
    "--config",
    SMOKE,
    "--no-progress",
    "train.total_env_steps=2400",
    "train.heldout_every=2",
    "train.heldout_episodes=10",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def child_flags(devices: int) -> str:
    """The tests' XLA options (tests/conftest.py) with ``devices`` CPU devices."""
    kept = [f for f in os.environ.get("XLA_FLAGS", "").split() if "device_count" not in f]
    return " ".join([*kept, f"--xla_force_host_platform_device_count={devices}"])


def launch_one(out, run):
    """The reference: FOLDER_RUN in one process of two CPU devices, its arrays to ``out``."""
    env = {
        **{k: v for k, v in os.environ.items() if k != "JAX_NUM_CPU_DEVICES"},
        "XLA_FLAGS": child_flags(2),
        "JAX_PLATFORMS": "cpu",
    }
    cmd = [sys.executable, "-m", "navjax.distributed", "--coordinator", f"localhost:{free_port()}"]
    cmd += ["--num-processes", "1", "--process-id", "0", *FOLDER_RUN]
    cmd += ["--arrays", str(out), "--run-dir", str(run)]
    return subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def finish(procs, timeout=400):
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=timeout)
        assert p.returncode == 0, err[-3000:]
        outs.append(out)
    return outs


@pytest.mark.slow
def test_two_processes_train_what_one_process_of_two_devices_trains(uninterrupted):
    _, _, one, two = uninterrupted
    assert sorted(one) == sorted(two)
    np.testing.assert_array_equal(one["summary/env_steps"], two["summary/env_steps"])
    np.testing.assert_array_equal(one["summary/updates"], two["summary/updates"])
    assert one["summary/updates"][-1] > 0
    for key in one:
        if "time" in key or "per_s" in key:  # seconds differ from run to run
            continue
        np.testing.assert_allclose(two[key], one[key], rtol=1e-4, atol=1e-5, err_msg=key)


RUNTIME_ERROR = (
    b"E1222 11:40:01.123456   4242 coordination_service_agent.cc:512] Heartbeat failed\n"
)
LOST = b"error: process 1: lost the other processes (peer gone); continue with --resume r\n"


def _relayed(lines, code):
    """What the command prints and returns for a child that printed ``lines`` and ended
    with ``code``."""
    import argparse
    import io

    from navjax import distributed

    out = io.BytesIO()
    relay = distributed._Relay(out)
    for line in lines:
        relay.line(line)
    args = argparse.Namespace(resume=None, run_dir="r", process_id=1)
    status = distributed._ending(code, relay, args)
    return out.getvalue().decode().splitlines(), status


def test_the_childs_own_error_is_the_one_line_whatever_the_runtime_reports_after():
    # The child's error, then the runtime's report of the lost peer: one line, the child's.
    printed, code = _relayed([b"wrote checkpoint\n", LOST, RUNTIME_ERROR], 5)
    assert printed == ["wrote checkpoint", LOST.decode().strip()] and code == 5
    # The runtime first and the child aborted by it: the runtime's report becomes one line.
    printed, code = _relayed([b"I1222 11:40:00.000001   4242 x.cc:1] hello\n", RUNTIME_ERROR], -6)
    assert code == 5 and len(printed) == 1
    assert printed[0].startswith("error: process 1: lost the other processes (JAX's runtime")
    # Its error line, then killed by the runtime: still its line, and the runtime's status.
    printed, code = _relayed([LOST, RUNTIME_ERROR], -6)
    assert printed == [LOST.decode().strip()] and code == 5
    # Killed by a signal with nothing said: one line naming it.
    printed, code = _relayed([], -9)
    assert printed == [
        "error: process 1: ended by SIGKILL; continue with --resume r on every process"
    ]
    assert code == 137
    assert _relayed([b"done\n"], 0) == (["done"], 0)


def test_a_runtime_messages_later_lines_are_not_passed_on():
    # A warning of JAX's runtime whose message runs over three lines, as process 1 prints
    # it when its coordinator dies, then the child's own lines.
    warned = [
        b"W1224 08:11:02.982512   11927 preemption_sync_manager.cc:147] Failed to retrieve"
        b" preemption notice from coordination service: UNAVAILABLE: Socket closed\n",
        b"Additional GRPC error information from remote target coordination_service while"
        b" calling /xla.coordination.CoordinationService/GetKeyValue:\n",
        b':UNKNOWN:Error received from peer  {grpc_status:14, grpc_message:"Socket closed"}\n',
    ]
    printed, code = _relayed([*warned, LOST], 5)
    assert printed == [LOST.decode().strip()] and code == 5
    took = b"warning: took over the lock of process 7 on 'r/process1'\n"
    printed, _ = _relayed([*warned, took, b"a line of its own\n", LOST], 5)
    assert printed == [took.decode().strip(), "a line of its own", LOST.decode().strip()]
    # A progress bar's update ends the message too; a traceback is never hidden.
    printed, _ = _relayed([*warned, b" 40%|####  | 2/5\r", b"Traceback (most recent\n"], 1)
    assert printed == [" 40%|####  | 2/5", "Traceback (most recent"]


@pytest.mark.parametrize(
    "args,match",
    [
        (["--coordinator", "localhost", "--process-id", "1"], "is not of the form HOST:PORT"),
        (["--coordinator", "localhost:{port}", "--process-id", "1"], "no coordinator answers"),
        (["--coordinator", "localhost:1", "--process-id", "5"], "--process-id 5 must be in"),
    ],
)
def test_a_coordinator_that_cannot_be_reached_is_one_line(args, match):
    args = [a.format(port=free_port()) for a in args]
    cmd = [sys.executable, "-m", "navjax.distributed", "--num-processes", "2", "--timeout", "1"]
    out = subprocess.run([*cmd, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and match in lines[0], out.stderr


def test_the_command_that_watches_the_work_imports_no_jax():
    # It checks the coordinator and relays the worker's output: JAX is the worker's.
    code = (
        "import sys, argparse, navjax, navjax.distributed as d; "
        "args = argparse.Namespace(coordinator='localhost:x', process_id=0, num_processes=2,"
        " timeout=1); "
        "assert 'is not of the form' in d._problem(args); "
        "assert 'jax' not in sys.modules, 'jax imported'"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def start(process_id, port, *args):
    env = {
        **{k: v for k, v in os.environ.items() if k != "JAX_NUM_CPU_DEVICES"},
        "XLA_FLAGS": child_flags(1),
        "JAX_PLATFORMS": "cpu",
    }
    cmd = [sys.executable, "-m", "navjax.distributed", "--coordinator", f"localhost:{port}"]
    cmd += ["--num-processes", "2", "--process-id", str(process_id), *args]
    return subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def both(*args, kill=None, run=None):
    """The two processes of one run; with ``kill`` (a process id), its worker is killed
    once both have a checkpoint newer than the newest the run had when they started
    (mid-run: the run's last chunks are still to come). (returncode, stdout, stderr)
    of each."""
    port = free_port()
    procs = [start(i, port, *args) for i in (0, 1)]
    if kill is not None:
        first = max(_steps(run), default=0)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            if (
                max(_steps(run), default=0) > first
                and max(_steps(run / "process1"), default=0) > first
            ):
                lock = run / (".lock" if kill == 0 else "process1/.lock")
                os.kill(json.loads(lock.read_text())["pid"], 9)
                break
            time.sleep(0.05)
    out = []
    for p in procs:
        o, e = p.communicate(timeout=400)
        out.append((p.returncode, o, e))
    return out


def _steps(folder):
    root = folder / "checkpoints"
    return sorted(int(p.name) for p in root.iterdir() if p.name.isdigit()) if root.is_dir() else []


def untimed(run):
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return [
        {
            k: v
            for k, v in json.loads(x).items()
            if "time" not in k and "per_s" not in k and "_at_s" not in k
        }
        for x in lines
    ]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """FOLDER_RUN over two processes and, at the same time, in one process of two
    devices: the two processes' folder, their (returncode, stdout, stderr), and the
    arrays of the reference and of the pair."""
    tmp = tmp_path_factory.mktemp("folders")
    run, one, two = tmp / "straight", tmp / "one.npz", tmp / "two.npz"
    reference = launch_one(one, tmp / "one")
    results = both(*FOLDER_RUN, "--arrays", str(two), "--run-dir", str(run))
    finish([reference])
    for code, _, err in results:
        assert code == 0, err[-3000:]
    return run, results, dict(np.load(one)), dict(np.load(two))


@pytest.mark.slow
def test_two_processes_share_one_run_folder(uninterrupted):
    run, ((_, out0, _), (_, out1, _)), _, _ = uninterrupted
    assert "done in" in out0 and "run:" not in out1  # process 0 speaks for both, 1 is quiet
    records = untimed(run)
    assert [r["chunk"] for r in records] == [1, 2, 3, 4, 5, 6]
    assert all("heldout_Rs" in r for r in records[1::2])
    summary = json.loads((run / "summary.json").read_text())
    assert summary["chunks"] == 6 and summary["stopped_by"] == "steps" and "eval" in summary
    policy = navjax.load_policy(run)
    assert policy(np.zeros(83, np.float32)).shape == (2,)
    assert _steps(run) == [4, 6] and _steps(run / "process1") == [4, 6]  # each its own share
    assert not (run / "process1" / "summary.json").exists()


@pytest.mark.slow
def test_a_process_that_dies_stops_the_other_and_a_resume_ends_as_the_straight_run(
    uninterrupted, tmp_path
):
    straight = uninterrupted[0]
    run = tmp_path / "run"
    # Process 1 dies: process 0 finds its peer gone in a collective.
    (c0, _, e0), (c1, _, _) = both(*FOLDER_RUN, "--run-dir", str(run), kill=1, run=run)
    assert c0 == 5 and c1 == 137, e0
    lines = e0.strip().splitlines()
    assert len(lines) == 1, e0
    assert lines[0].startswith("error: process 0: lost the other processes in chunk ")
    assert f"continue with --resume {run} on every process" in lines[0]
    # Resumed, then process 0 (the coordinator) dies: JAX's runtime ends process 1,
    # whose command says so in one line instead of the runtime's report.
    (c0, _, _), (c1, _, e1) = both("--resume", str(run), "--no-progress", kill=0, run=run)
    assert c1 == 5 and c0 == 137, e1
    # (after the warning that it took over the lock its killed worker left)
    lines = [x for x in e1.strip().splitlines() if not x.startswith("warning: took over")]
    assert len(lines) == 1 and lines[0].startswith("error: process 1: lost the other"), e1
    # Resumed again, to the end: the run of the uninterrupted one, bit for bit.
    for code, _, err in both("--resume", str(run), "--no-progress"):
        assert code == 0, err[-3000:]
    a, b = (jax.tree.leaves(navjax.load_policy(r).params) for r in (straight, run))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert untimed(run) == untimed(straight)


@pytest.mark.slow
def test_a_folder_in_use_or_not_empty_is_one_line_for_each(uninterrupted):
    run = uninterrupted[0]
    for code, _, err in both(*FOLDER_RUN, "--run-dir", str(run)):
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and "is not empty" in lines[0], err


@pytest.mark.slow
def test_a_stop_rule_is_process_0s_decision_for_both(tmp_path):
    # A time budget: each process measures its own clock, process 0's verdict holds.
    run = tmp_path / "budget"
    for code, _, err in both(*FOLDER_RUN, "train.time_budget_s=0.01", "--run-dir", str(run)):
        assert code == 0, err[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stopped_by"] == "time_budget" and summary["chunks"] < 6
    # Both stopped after the same chunk, and checkpointed it.
    assert _steps(run)[-1] == _steps(run / "process1")[-1] == summary["chunks"]


def shared_programs(caches):
    """The two processes of tests/training/shared_programs.py, each with its cache folder
    (``caches``): the JSON line of each."""
    port = free_port()
    procs = []
    for i, cache in enumerate(caches):
        env = {
            **{k: v for k, v in os.environ.items() if k != "JAX_NUM_CPU_DEVICES"},
            "XLA_FLAGS": child_flags(1),
            "JAX_PLATFORMS": "cpu",
            "NAVJAX_CACHE_DIR": str(cache),
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        }
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        cmd = [sys.executable, str(ROOT / "tests" / "training" / "shared_programs.py")]
        procs.append(
            subprocess.Popen(
                [*cmd, str(port), "2", str(i)],
                cwd=ROOT,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
    return [json.loads(out.strip().splitlines()[-1]) for out in finish(procs, timeout=120)]


@pytest.mark.slow
def test_the_processes_of_one_host_compile_a_program_once(tmp_path):
    program = "jit_over_all_devices"
    # Process 0 compiles it and hands it to process 1, which compiles nothing of it.
    first = shared_programs([tmp_path / "cache"] * 2)
    assert [p["shared"] for p in first] == [True, True]
    assert program in first[0]["compiled"] and program not in first[1]["compiled"]
    assert (
        first[0]["value"]
        == first[1]["value"]
        == pytest.approx(np.sum(np.sin(np.r_[0:4, 1:5]) ** 2))
    )
    # A program on a process's own device is its own to compile (and to keep: JAX's
    # cache keeps process 0's alone).
    own = "jit_on_own_device"
    assert all(own in p["compiled"] for p in first)
    assert [p["own"] for p in first] == pytest.approx(
        [np.sum(np.cos(np.r_[0:4] + i) ** 2) for i in (0, 1)]
    )
    # The next processes of the same host load both from the cache: neither compiles.
    again = shared_programs([tmp_path / "cache"] * 2)
    assert all(program not in p["compiled"] and own not in p["compiled"] for p in again)
    assert [p["value"] for p in again] == [p["value"] for p in first]
    assert [p["own"] for p in again] == [p["own"] for p in first]
    # Two cache folders: each process could miss what the other finds, so each compiles.
    apart = shared_programs([tmp_path / "a", tmp_path / "b"])
    assert [p["shared"] for p in apart] == [False, False]
    assert all(program in p["compiled"] for p in apart)


@pytest.mark.slow
def test_the_all_reduce_benchmark_times_both_ways(tmp_path, load_benchmark):
    out = tmp_path / "ar.json"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "all_reduce.py"), "--config", SMOKE]
    cmd += ["--iters", "2", "--rounds", "1", "--out", str(out)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    record = json.loads(out.read_text())
    assert record["leaves"] == 12 and record["processes"] == 2
    for way in ("jax.lax.pmean", "navjax.xla.pmean"):
        assert len(record["ms"][way]) == 1 and record["ms"][way][0] > 0
        assert f"| `{way}` |" in done.stdout
    assert record["machine"]["matmul_gflops"] > 0
    bench = load_benchmark("all_reduce")
    with pytest.raises(SystemExit):
        bench.main(["--processes", "1"])
