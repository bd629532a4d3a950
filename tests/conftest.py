"""Shared test settings: a CPU-friendly hypothesis profile, and a loader for the
scripts of benchmarks/."""

import gc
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

# The tests check behaviour, not speed: they compile with XLA's backend optimisation
# level 0 and its older CPU kernel emitters (`--xla_cpu_use_fusion_emitters=false`),
# which compile their programs in well under the default's time; programs run slower.
# Level 0 rounds some sums otherwise than the levels navjax runs at (1 and up): the
# tests that compare floats bit for bit with stored data or between two programs are
# marked `bits` and run at level 1 (`pytest_pyfunc_call` below).
# NAVJAX_TEST_XLA_OPT=default keeps XLA's defaults. Child processes inherit the options
# through XLA_FLAGS.
TEST_LEVEL = "--xla_backend_optimization_level=0"
BITS_LEVEL = "--xla_backend_optimization_level=1"
TEST_XLA_FLAGS = (TEST_LEVEL, "--xla_cpu_use_fusion_emitters=false")
if os.environ.get("NAVJAX_TEST_XLA_OPT", "fast") != "default":
    _flags = os.environ.get("XLA_FLAGS", "").split()
    _names = {f.split("=")[0] for f in _flags}
    _flags += [f for f in TEST_XLA_FLAGS if f.split("=")[0] not in _names]
    os.environ["XLA_FLAGS"] = " ".join(_flags)

    # The training chunk at level 1 (`navjax.training.compiled.chunk_compiler_options`):
    # at level 0 XLA's CPU backend made NaNs in some updates of programs of two seeds.
    os.environ.setdefault("NAVJAX_CHUNK_XLA_LEVEL", "1")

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


@pytest.fixture(scope="session")
def ray_local():
    """A Ray of 2 CPUs started on this machine, one for the whole pytest process: the
    commands run with ``--ray`` join it and leave it running (`navjax.cluster.held`)."""
    pytest.importorskip("ray")
    from navjax import cluster

    with cluster.held(cluster.LOCAL, num_cpus=2) as address:
        yield address


# The longest modules first: xdist hands modules to whichever worker is free, and a long
# module started last leaves the other core idle until it ends. The order of their
# seconds in a whole run (`python benchmarks/suite_time.py`'s modules) on the 2-core AMD
# EPYC. pyproject's `--no-loadscope-reorder` keeps it: pytest-xdist 3.5 and later queue
# the modules by their number of tests otherwise.
LONGEST_FIRST = [
    "test_distributed.py",
    "test_runner.py",
    "test_faults.py",
    "test_sweep.py",
    "test_mjx_env.py",
    "test_train.py",
    "test_paper_protocol.py",
    "test_layouts.py",
    "test_notebooks.py",
    "test_evaluate.py",
    "test_compile_flags.py",
    "test_time_to_success.py",
    "test_suite.py",
    "test_classical.py",
    "test_recurrent.py",
    "test_reproduce.py",
    "test_agents.py",
    "test_feasibility.py",
    "test_stored.py",
    "test_cluster.py",
    "test_export.py",
    "test_geodesic.py",
    "test_wrappers.py",
    "test_mjx_quadrotor.py",
    "test_generalise.py",
    "test_gym.py",
    "test_suite_time.py",
    "test_nav_env.py",
    "test_mix.py",
    "test_memory.py",
    "test_plan.py",
    "test_lidar.py",
    "test_scene.py",
    "test_docs.py",
    "test_config.py",
    "test_plots.py",
    "test_xla.py",
]


def _at_level(flags: list[str], level: str) -> list[str]:
    """XLA options with their optimisation level replaced by ``level``."""
    return [f for f in flags if not f.startswith(level.split("=")[0] + "=")] + [level]


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    """A `bits` test in a process at the tests' level 0 runs in a pytest process of its
    own at level 1, and fails with that process's report."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    if pyfuncitem.get_closest_marker("bits") is None or TEST_LEVEL not in flags:
        return None
    import subprocess
    import sys

    env = dict(os.environ, XLA_FLAGS=" ".join(_at_level(flags, BITS_LEVEL)))
    env.pop("NAVJAX_TEST_COMPILE_REPORT", None)
    cmd = [sys.executable, "-m", "pytest", "-q", "-n0", "-p", "no:cacheprovider"]
    done = subprocess.run(
        [*cmd, pyfuncitem.nodeid],
        cwd=pyfuncitem.config.rootpath,
        env=env,
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        report = (done.stdout[-8000:] + done.stderr[-2000:]).strip()
        pytest.fail(f"at {BITS_LEVEL}, in a process of its own:\n{report}", pytrace=False)
    if " passed" not in done.stdout:
        pytest.skip(f"at {BITS_LEVEL}, in a process of its own: {done.stdout.strip()[-300:]}")
    return True


def pytest_collection_modifyitems(config, items):
    # A `bits` test runs in a pytest process of its own: the quick selection skips it.
    unmarked = [
        i.nodeid for i in items if i.get_closest_marker("bits") and not i.get_closest_marker("slow")
    ]
    if unmarked:
        raise pytest.UsageError(f"a bits test must be marked slow too: {', '.join(unmarked)}")
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


# NAVJAX_TEST_COMPILE_REPORT=FOLDER: each pytest process writes there, per test module,
# its seconds and how many of them JAX spent tracing, lowering, compiling and loading
# programs from the compilation cache, and per program name its tracing, lowering and
# compile seconds and the modules that compiled it (benchmarks/suite_time.py adds them
# up). Child processes that tests start are not counted.
_REPORT = os.environ.get("NAVJAX_TEST_COMPILE_REPORT")
if _REPORT:
    import collections
    import json
    import time

    from jax import monitoring

    _EVENTS = {  # JAX's event: (its seconds, its count)
        "/jax/core/compile/jaxpr_trace_duration": ("trace_s", "traces"),
        "/jax/core/compile/jaxpr_to_mlir_module_duration": ("lower_s", "lowerings"),
        "/jax/core/compile/backend_compile_duration": ("compile_s", "compiles"),
        "/jax/compilation_cache/cache_retrieval_time_sec": ("cache_load_s", "cache_loads"),
    }
    _by_module: dict = collections.defaultdict(collections.Counter)
    _by_test: dict = {}
    _by_program: dict = collections.defaultdict(
        lambda: {"compile_s": 0.0, "compiles": 0, "trace_s": 0.0, "lower_s": 0.0, "modules": []}
    )
    _current = ["(collection)"]

    def _on_event(event: str, seconds: float, fun_name: str = "?", **_) -> None:
        if event not in _EVENTS:
            return
        total, count = _EVENTS[event]
        _by_module[_current[0]][total] += seconds
        _by_module[_current[0]][count] += 1
        if count == "cache_loads":
            return
        # A trace names the function, the lowering and compile its program: "f", "jit(f)".
        program = _by_program[fun_name if fun_name.startswith("jit(") else f"jit({fun_name})"]
        program[total] += seconds
        if count == "compiles":
            program["compiles"] += 1
            if _current[0] not in program["modules"]:
                program["modules"].append(_current[0])

    monitoring.register_event_duration_secs_listener(_on_event)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _current[0] = item.nodeid.split("::")[0]
        t0 = time.perf_counter()
        yield
        seconds = time.perf_counter() - t0
        _by_module[_current[0]]["wall_s"] += seconds
        _by_test[item.nodeid] = seconds
        _by_module[_current[0]]["tests"] += 1

    def pytest_sessionfinish(session):
        if _by_module:
            os.makedirs(_REPORT, exist_ok=True)
            path = os.path.join(_REPORT, f"process-{os.getpid()}.json")
            with open(path, "w") as f:
                json.dump(_by_module, f, indent=1)
            with open(os.path.join(_REPORT, f"tests-{os.getpid()}.json"), "w") as f:
                json.dump(_by_test, f, indent=1)
            with open(os.path.join(_REPORT, f"programs-{os.getpid()}.json"), "w") as f:
                json.dump(_by_program, f, indent=1)


def pytest_unconfigure(config):
    # A pytest process ends as navjax's commands do (`navjax.shutdown`): its objects
    # frozen first, so that the exit does not walk them with the garbage collector.
    # NAVJAX_TEST_EXIT_FREEZE=0 leaves Python's own exit (docs/tests.md measures both).
    if os.environ.get("NAVJAX_TEST_EXIT_FREEZE", "1") != "0":
        gc.freeze()
