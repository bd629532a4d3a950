"""Policies outside the training stack: a run's deterministic actor as ONNX.

``python -m navjax.export`` writes one; it needs the ``export`` extra (``pip install
'navjax[export]'``: jax2onnx, onnxruntime).
The model maps ``observation`` (B, 31 or 83) float32, normalised as navjax builds it,
to ``action`` (B, 2) in [-1, 1]: (a_0, a_1) commands v = max_speed (a_0 + 1) / 2 and
yaw rate = max_yaw_rate a_1. Its metadata carry the state space and the scales that
the observation needs (``navjax.*`` keys; `examples/fly_numpy.py` reads them). After
writing, the export runs onnxruntime against JAX on observations from real flights of
the policy and prints the largest difference.
"""

from __future__ import annotations

import functools
import logging
import os
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import navjax
from navjax.env.plan import PLAN_FIELDS
from navjax.policy import Policy

# What a flight loop needs to build the observation and read the action, as ONNX
# metadata (``navjax.<name>``), from the policy's environment parameters.
META_FIELDS = (
    "num_beams",
    "fov",
    "range_min",
    "range_max",
    "max_speed",
    "max_yaw_rate",
    "dt",
    "field_half_size",
    "goal_radius",
    "collision_clearance",
    "memory_decay",
    "memory_cells",
    *PLAN_FIELDS,
)


class ExportError(RuntimeError):
    """The export cannot run or its result disagrees with JAX; one line says why."""


def _quiet_jax2onnx():
    # Its plugin loader logs a traceback for each optional plugin whose library is
    # absent or of another version; none of those is used by an MLP policy.
    logging.getLogger("jax2onnx").setLevel(logging.ERROR)
    try:
        from jax2onnx import to_onnx
    except ImportError:
        raise ExportError("ONNX export needs jax2onnx: pip install 'navjax[export]'") from None
    return to_onnx


def to_onnx_model(policy: Policy, scenario: str = "train"):
    """The ONNX ModelProto of ``policy``'s deterministic action, with a dynamic batch.
    A recurrent policy raises `ExportError`: its action depends on a hidden state that
    this graph of one observation has no input for."""
    if hasattr(policy, "initial_carry"):
        raise ExportError(
            f"{policy.name or 'the policy'} is recurrent (agent.gru={policy.agent.units}): "
            "ONNX export takes feed-forward policies"
        )
    if dict(policy.env_fields).get("residual"):
        raise ExportError(
            f"{policy.name or 'the policy'} corrects the plan follower "
            f"(env.params.residual={dict(policy.env_fields)['residual']}): its action is not "
            "the command; ONNX export takes policies that command the UAV themselves"
        )
    to_onnx = _quiet_jax2onnx()
    _, params = navjax.make_env(scenario, state_space=policy.state_space)
    size = int(params.observation_size)
    with warnings.catch_warnings():  # its plugins' use of deprecated JAX names
        warnings.simplefilter("ignore", DeprecationWarning)
        model = to_onnx(
            lambda obs: policy(obs),
            [("B", size)],
            model_name=f"navjax_{policy.name or 'policy'}".replace("-", "_"),
            input_names=["observation"],
            output_names=["action"],
        )
    meta = {
        "navjax.version": navjax.__version__,
        "navjax.state_space": policy.state_space,
        "navjax.observation_size": str(size),
        **{f"navjax.{k}": repr(float(getattr(params, k))) for k in META_FIELDS},
    }
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.doc_string = (
        "navjax policy: observation (B, n) normalised as navjax.env.observation builds it "
        "-> action (B, 2) in [-1, 1]; v = max_speed (a0 + 1) / 2, yaw rate = max_yaw_rate a1"
    )
    return model


def flight_observations(policy: Policy, n: int = 10_000, scenario: str = "train", seed: int = 0):
    """``n`` observations (n, obs) float32 from flights of ``policy`` on ``scenario``:
    100 environments (auto-reset) stepping with its deterministic actions."""
    envs = min(100, n)
    fly, params = _flight_program(scenario, policy.state_space, envs, -(-n // envs))
    return np.asarray(fly(policy, params, jax.random.key(seed)), np.float32)[:n]


@functools.lru_cache(maxsize=8)
def _flight_program(scenario: str, state_space: str, envs: int, steps: int):
    """The compiled flight of `flight_observations` (policy, params, key) -> every
    observation, and the params it flies: compiled once per shape."""
    from navjax.env import VecEnv

    env, params = navjax.make_env(scenario, state_space=state_space)
    venv = VecEnv(env, envs)

    @jax.jit
    def fly(policy, params, key):
        obs, state = venv.reset(key, params)

        def body(carry, k):
            obs, state = carry
            obs2, state2, *_ = venv.step(k, state, policy(obs), params)
            return (obs2, state2), obs

        _, seen = jax.lax.scan(body, (obs, state), jax.random.split(key, steps))
        return seen.reshape(-1, obs.shape[-1])

    return fly, params


def onnx_actions(path_or_model, obs: np.ndarray) -> np.ndarray:
    """Actions of an ONNX policy (a file or a ModelProto) for ``obs``, by onnxruntime."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise ExportError("running ONNX needs onnxruntime: pip install 'navjax[export]'") from None
    src = path_or_model if isinstance(path_or_model, (str, Path)) else None
    data = str(src) if src is not None else path_or_model.SerializeToString()
    sess = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    return sess.run(["action"], {"observation": np.asarray(obs, np.float32)})[0]


def export_onnx(policy: Policy, path: str | Path, check: int = 10_000) -> float | None:
    """Write ``policy`` as ONNX at ``path`` (whole, then moved into place) and, with
    ``check`` > 0, return the largest |ONNX - JAX| action difference over ``check``
    observations from flights of the policy."""
    path = Path(path)
    model = to_onnx_model(policy)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(model.SerializeToString())
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    if check <= 0:
        return None
    obs = flight_observations(policy, check)
    got = onnx_actions(path, obs)
    want = np.asarray(policy(jnp.asarray(obs)))
    return float(np.max(np.abs(got - want)))
