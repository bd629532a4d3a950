"""XLA settings for the CPU, applied by navjax's entry points before JAX starts.

- ``--xla_force_host_platform_device_count=<cores>``: one JAX device per core, so
  that programs can shard environments across cores (`jax.pmap`). On a 2-core machine
  this runs the environment about 1.5x faster than one device whose every kernel is
  split across both cores. Single-device programs are unaffected.
- ``--xla_cpu_prefer_vector_width=512``: XLA's CPU compiler prefers 256-bit vectors
  by default; on CPUs with AVX-512 the wider vectors speed up the LiDAR loop.

Flags are appended to ``XLA_FLAGS`` only where the user has not set them, and only
before JAX's backend starts; ``NAVJAX_XLA_DEFAULTS=0`` leaves ``XLA_FLAGS`` alone.
"""

from __future__ import annotations

import os
import sys


def cpu_flags() -> tuple[str, ...]:
    return (
        f"--xla_force_host_platform_device_count={os.cpu_count() or 1}",
        "--xla_cpu_prefer_vector_width=512",
    )


def configure_cpu() -> bool:
    """Append navjax's CPU flags to XLA_FLAGS. Returns whether anything was added."""
    if os.environ.get("NAVJAX_XLA_DEFAULTS", "1") == "0":
        return False
    if "jax" in sys.modules:
        try:
            from jax._src import xla_bridge

            if xla_bridge.backends_are_initialized():
                return False
        except (ImportError, AttributeError):
            return False
    flags = os.environ.get("XLA_FLAGS", "")
    extra = [f for f in cpu_flags() if f.split("=")[0] not in flags]
    if extra:
        os.environ["XLA_FLAGS"] = " ".join([flags, *extra]).strip()
    return bool(extra)


def machine() -> dict:
    """What the figures of a benchmark were measured on."""
    import platform
    from pathlib import Path

    import jax

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "python": sys.version.split()[0],
    }
