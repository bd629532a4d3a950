"""Shared test settings: a CPU-friendly hypothesis profile."""

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "navjax",
    max_examples=int(os.environ.get("NAVJAX_HYPOTHESIS_EXAMPLES", 30)),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.load_profile("navjax")
