"""A command's end, made short.

At exit Python's garbage collector walks every object still alive. After JAX, a run's
programs and its arrays, that took 0.4 to 1.1 s on the 2-core AMD EPYC, after the run
had written everything. `exit` freezes those objects first (`gc.freeze`), and the
operating system takes them back with the process. The atexit handlers still run and
threads are still joined, so nothing written is lost; only finalizers of objects in
reference cycles do not run, which Python does not promise at exit anyway.
"""

from __future__ import annotations

import gc
import sys
from typing import NoReturn


def exit(status: int | None = 0) -> NoReturn:
    """``sys.exit(status)`` after freezing the garbage collector's objects."""
    gc.freeze()
    sys.exit(status)
