"""Whether JAX's distributed runtime can start: `check_coordinator`, with sockets alone.

JAX's runtime aborts the process (with a C++ stack trace) when it cannot reach the
coordinator, so the command asks first. This module imports neither JAX nor the rest
of navjax: ``python -m navjax.distributed`` checks, and watches the process that does
the work, without paying for either.
"""

from __future__ import annotations

import socket
import time


def check_coordinator(coordinator: str, process_id: int, timeout: float) -> str | None:
    """Why the distributed runtime could not start, or None: process 0 must be able to
    listen on the port, the others to connect to it within ``timeout`` seconds."""
    host, _, port = coordinator.rpartition(":")
    if not host or not port.isdigit():
        return f"--coordinator {coordinator!r} is not of the form HOST:PORT"
    if process_id == 0:
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(("", int(port)))
            except OSError as err:
                return f"process 0 cannot listen on port {port}: {err.strerror}"
        return None
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=2):
                return None
        except OSError as err:
            if time.monotonic() > deadline:
                return f"no coordinator answers at {coordinator} ({err.strerror or err})"
            time.sleep(0.5)
