"""Data parallel over devices and over processes: two processes of one CPU device each
(connected by JAX's distributed runtime, gloo collectives) train what one process of
two devices trains, to float tolerance."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SMOKE = str(ROOT / "configs" / "smoke.yaml")
CHUNKS = 2


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def launch(process_id, num_processes, port, devices, out):
    env = {
        **{k: v for k, v in os.environ.items() if k != "JAX_NUM_CPU_DEVICES"},
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
        "JAX_PLATFORMS": "cpu",
        "NAVJAX_COMPILATION_CACHE": "0",
    }
    cmd = [sys.executable, "-m", "navjax.distributed", "--coordinator", f"localhost:{port}"]
    cmd += ["--num-processes", str(num_processes), "--process-id", str(process_id)]
    cmd += ["--config", SMOKE, "--chunks", str(CHUNKS), "--arrays", str(out)]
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


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("distributed")
    one, two = tmp / "one.npz", tmp / "two.npz"
    # Both at once: the two-process run's processes and the reference.
    port_a, port_b = free_port(), free_port()
    procs = [launch(0, 1, port_a, 2, one)]
    procs += [launch(i, 2, port_b, 1, two if i == 0 else tmp / "unused.npz") for i in range(2)]
    outs = finish(procs)
    return dict(np.load(one)), dict(np.load(two)), outs


@pytest.mark.slow
def test_two_processes_train_what_one_process_of_two_devices_trains(runs):
    one, two, outs = runs
    assert sorted(one) == sorted(two)
    assert f"chunk {CHUNKS}/{CHUNKS}" in outs[1] and "chunk" not in outs[2]  # 1 is quiet
    np.testing.assert_array_equal(one["summary/env_steps"], two["summary/env_steps"])
    np.testing.assert_array_equal(one["summary/updates"], two["summary/updates"])
    assert one["summary/updates"][-1] > 0
    for key in one:
        np.testing.assert_allclose(two[key], one[key], rtol=1e-4, atol=1e-5, err_msg=key)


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
