"""navjax: UAV navigation through dense and moving obstacle fields, end to end in JAX.

The names below are imported when first asked for (``navjax.make_env``, ``from navjax
import load_policy``): ``import navjax`` alone, and a command such as ``python -m
navjax.distributed`` whose watching process needs none of them, do not import JAX.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from navjax.env import (
        EnvParams,
        EnvState,
        NavEnv,
        Obstacles,
        VecEnv,
        VecEnvState,
        make_env,
        make_mixed_env,
    )
    from navjax.policy import Policy, PolicyError, RecurrentPolicy, load_policy

__all__ = [
    "EnvParams",
    "EnvState",
    "NavEnv",
    "Obstacles",
    "Policy",
    "PolicyError",
    "RecurrentPolicy",
    "VecEnv",
    "VecEnvState",
    "load_policy",
    "make_env",
    "make_mixed_env",
]
_POLICY = ("Policy", "PolicyError", "RecurrentPolicy", "load_policy")
_WHERE = {name: "navjax.policy" if name in _POLICY else "navjax.env" for name in __all__}
__version__ = "0.1.0"


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name]), name)
        globals()[name] = value
        return value
    if not name.startswith("_"):  # a subpackage or module: ``navjax.env.make_params``
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module 'navjax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])
