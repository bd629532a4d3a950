"""Shared test settings: a CPU-friendly hypothesis profile, and a loader for the
scripts of benchmarks/."""

import importlib.util
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# One persistent compilation cache for the whole session, child processes (the
# command-line and fault tests, notebook kernels) included: a program compiled by one
# test loads in a fraction of its compile time in every other.
os.environ.setdefault("NAVJAX_CACHE_DIR", os.path.join(tempfile.gettempdir(), "navjax-tests-xla"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.3")

# Two CPU devices whatever the machine, for the data-parallel tests (programs of one
# device run on the first, as everywhere).
os.environ.setdefault("JAX_NUM_CPU_DEVICES", "2")

# The tests check behaviour, not speed: XLA's backend optimisation level 1 compiles
# their programs in about three quarters of the default's time and gives the same
# results (the whole suite, cold cache, 2-core Intel Xeon: 332 s against 417 s).
# NAVJAX_TEST_XLA_OPT=default keeps XLA's default level.
if os.environ.get("NAVJAX_TEST_XLA_OPT", "1") != "default" and (
    "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", "")
):
    level = os.environ.get("NAVJAX_TEST_XLA_OPT", "1")
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + f" --xla_backend_optimization_level={level}"
    ).strip()

from navjax.xla import configure_cache  # noqa: E402

configure_cache()

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"

settings.register_profile(
    "navjax",
    max_examples=int(os.environ.get("NAVJAX_HYPOTHESIS_EXAMPLES", 30)),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.load_profile("navjax")


@pytest.fixture(scope="session")
def load_benchmark():
    """``load_benchmark("sweep")``: a script of benchmarks/ imported as a module."""

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture(scope="module")
def ray_local():
    """A Ray of 2 CPUs started on this machine for the test module."""
    pytest.importorskip("ray")
    from navjax import cluster

    cluster.connect(cluster.LOCAL, num_cpus=2)
    yield cluster.LOCAL
    cluster.shutdown()


# The longest modules first: xdist hands modules to whichever worker is free, and a long
# module started last leaves the other core idle until it ends.
LONGEST_FIRST = [
    "test_faults.py",
    "test_runner.py",
    "test_notebooks.py",
    "test_train.py",
    "test_sweep.py",
    "test_evaluate.py",
    "test_reproduce.py",
    "test_wrappers.py",
    "test_agents.py",
    "test_nav_env.py",
    "test_mix.py",
]


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
