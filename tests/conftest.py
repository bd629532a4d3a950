"""Shared test settings: a CPU-friendly hypothesis profile, and a loader for the
scripts of benchmarks/."""

import importlib.util
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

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
