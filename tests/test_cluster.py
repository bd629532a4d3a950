"""navjax.cluster: a list of calls here or as Ray tasks; what fails in a task is not
retried, a worker that dies is; without Ray asked for, Ray is never imported."""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from navjax import cluster

pytestmark = pytest.mark.slow


def square(x):
    return x * x


def attempt(folder, fail_with=None):
    """Leave a file per try (named by the worker's pid), then fail or return the tries."""
    tries = len(os.listdir(folder))
    (folder / f"try{tries}-{os.getpid()}").touch()
    if fail_with == "raise":
        raise ValueError("env.num_envs=0: must be positive\nsecond line")
    if fail_with == "exit":
        sys.exit("error: bad config: agent.algo")
    if fail_with == "hang" and tries == 0:
        time.sleep(120)
    return tries


def test_here_in_order_with_a_callback():
    seen = []
    got = cluster.run(
        [cluster.Task(square, (k,)) for k in range(4)], on_result=lambda *a: seen.append(a)
    )
    assert got == [0, 1, 4, 9] and seen == [(0, 0), (1, 1), (2, 4), (3, 9)]


def test_here_a_failure_names_its_task(tmp_path):
    task = cluster.Task(attempt, (tmp_path, "raise"), name="ours")
    with pytest.raises(cluster.TaskError) as err:
        cluster.run([task])
    assert str(err.value) == "ours: env.num_envs=0: must be positive"
    assert isinstance(err.value.cause, ValueError)


def test_ray_is_not_imported_unless_asked():
    code = (
        "import sys; sys.path.insert(0, 'benchmarks');"
        "import reproduce, sweep, time_to_success;"
        "from navjax import cluster; cluster.run([cluster.Task(abs, (-1,))]);"
        "assert 'ray' not in sys.modules, 'ray imported'"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    subprocess.run([sys.executable, "-c", code], cwd=root, check=True, capture_output=True)


def test_on_ray_the_same_results_in_order(ray_local):
    landed = []
    got = cluster.run(
        [cluster.Task(square, (k,)) for k in range(5)],
        ray=ray_local,
        on_result=lambda i, v: landed.append(i),
    )
    assert got == [0, 1, 4, 9, 16] and sorted(landed) == list(range(5))


@pytest.mark.parametrize("how", ["raise", "exit"])
def test_on_ray_a_failing_task_is_not_retried(ray_local, tmp_path, how):
    task = cluster.Task(attempt, (tmp_path, how), name="bad-config", retries=3)
    with pytest.raises(cluster.TaskError) as err:
        cluster.run([task], ray=ray_local)
    assert len(os.listdir(tmp_path)) == 1  # tried once
    message = str(err.value)
    assert "\n" not in message and message.startswith("bad-config: ")
    assert ("must be positive" if how == "raise" else "bad config: agent.algo") in message
    assert not err.value.worker_died


def test_on_ray_a_killed_worker_is_retried(ray_local, tmp_path):
    def kill_first():
        deadline = time.monotonic() + 60
        while not os.listdir(tmp_path) and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(int(os.listdir(tmp_path)[0].split("-")[1]), signal.SIGKILL)

    killer = threading.Thread(target=kill_first, daemon=True)
    killer.start()
    got = cluster.run([cluster.Task(attempt, (tmp_path, "hang"), retries=2)], ray=ray_local)
    killer.join()
    assert got == [1]  # the second try ran to its end
    assert len({name.split("-")[1] for name in os.listdir(tmp_path)}) == 2  # two workers


def test_a_missing_ray_is_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails
    with pytest.raises(cluster.RayMissing, match=r"pip install 'navjax\[ray\]'"):
        cluster.run([cluster.Task(square, (2,))], ray=cluster.LOCAL)


class FakeRay:
    """What `navjax.cluster` asks of Ray to start and end it."""

    def __init__(self):
        self.up, self.starts = False, 0

    def is_initialized(self):
        return self.up

    def init(self, **_):
        self.up, self.starts = True, self.starts + 1

    def shutdown(self):
        self.up = False


def test_a_held_ray_outlives_the_commands_and_ends_with_the_outermost_block(monkeypatch):
    ray = FakeRay()
    monkeypatch.setitem(sys.modules, "ray", ray)
    monkeypatch.setattr(cluster, "_import_ray", lambda: ray)
    monkeypatch.setattr(cluster, "_HOLDS", [0])
    with cluster.held(cluster.LOCAL, num_cpus=2) as address:
        assert address == cluster.LOCAL and ray.up
        with cluster.held():
            cluster.connect(cluster.LOCAL)  # a command joins it...
            cluster.shutdown()  # ...and its own shutdown leaves it running
            assert ray.up
        assert ray.up and ray.starts == 1
    assert not ray.up
    cluster.connect(cluster.LOCAL)  # unheld, a command's Ray ends with it
    cluster.shutdown()
    assert not ray.up and ray.starts == 2
