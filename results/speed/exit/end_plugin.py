"""A pytest plugin that writes the Unix time of pytest_unconfigure (after the tests and
their summary) to /tmp/navjax-pytest-end-<worker>.txt: what the process's exit takes
after it is the time the command ends, less that.

    PYTHONPATH=results/speed/exit python -m pytest tests/agents tests/env/test_lidar.py \\
        -p end_plugin -p no:xdist -o addopts="" -q; date +%s.%N

Registered after the tests' conftest, its hook runs after the conftest's freeze.
"""

import time


def pytest_unconfigure(config):
    who = getattr(config, "workerinput", {}).get("workerid", "main")
    with open(f"/tmp/navjax-pytest-end-{who}.txt", "w") as f:
        f.write(repr(time.time()))
