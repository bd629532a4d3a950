"""Trained policies: export the actor of a run, load it back as a jittable function.

A policy directory holds ``config.yaml`` (the run's resolved config) and ``actor/``,
an orbax checkpoint of the actor's parameters (well under a megabyte). Training writes
one at ``runs/<name>/policy/``.

    policy = navjax.load_policy("runs/ours")
    action = policy(obs)          # deterministic (mean) action in [-1, 1]^2
    policy.state_space            # "proposed": the observation it expects

A recurrent policy (``agent.gru`` > 0) is a `RecurrentPolicy`: it acts through
``step(carry, obs)`` from ``initial_carry(n)``, as the rollouts drive it.

`Policy` is a pytree whose only leaves are the actor's parameters, so ``jax.jit`` of a
function taking a policy compiles once for every policy of the same architecture.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import struct

from navjax import config as config_lib
from navjax.agents import make_agent
from navjax.env.plan import PLAN_FIELDS
from navjax.storage import checkpointer, contained, describe


class PolicyError(RuntimeError):
    """A missing, partial or mismatched policy checkpoint; the message says which."""


# Environment fields whose values a policy's observation or action depends on beyond
# its state space: a policy is flown with its run's values of them.
POLICY_ENV_FIELDS = (
    "memory_cells",
    "memory_decay",
    *PLAN_FIELDS,
    "residual",
    "residual_near",
    "residual_near_speed",
    "residual_max",
)


@struct.dataclass
class Policy:
    params: Any
    agent: Any = struct.field(pytree_node=False)
    state_space: str = struct.field(pytree_node=False)
    name: str = struct.field(pytree_node=False, default="")
    env_fields: tuple = struct.field(pytree_node=False, default=())

    def env_overrides(self) -> dict:
        """The environment fields this policy flies under: its state space and its
        run's values of `POLICY_ENV_FIELDS` (``params.replace(**policy.env_overrides())``)."""
        return flight_fields(self)

    def __call__(self, obs):
        """Deterministic action(s) in [-1, 1]^2 for observation(s) (..., obs_size)."""
        return self.agent.policy(self.params, obs)


@struct.dataclass
class RecurrentPolicy(Policy):
    """A policy with memory (``agent.gru`` > 0): an episode's steps go through
    ``step`` in order, from ``initial_carry``.

        carry = policy.initial_carry(n)           # n episodes
        action, carry = policy.step(carry, obs)   # obs (n, obs_size)
    """

    def __call__(self, obs):
        raise TypeError(
            "a recurrent policy remembers: call policy.step(carry, obs) from "
            "policy.initial_carry(n), one step of an episode after the other"
        )

    def initial_carry(self, n: int):
        return self.agent.initial_carry(n)

    def step(self, carry, obs):
        return self.agent.policy_step(self.params, carry, obs)


def make_policy(
    params: Any, agent: Any, state_space: str, name: str = "", env_fields: dict | None = None
) -> Policy:
    """The `Policy` of an agent's actor parameters: a `RecurrentPolicy` where the
    agent is recurrent. ``env_fields``: the run's values of `POLICY_ENV_FIELDS` that
    differ from the defaults."""
    kind = RecurrentPolicy if getattr(agent, "recurrent", False) else Policy
    fields = tuple(sorted((env_fields or {}).items()))
    return kind(params=params, agent=agent, state_space=state_space, name=name, env_fields=fields)


def flight_fields(policy) -> dict:
    """The environment fields any policy with a ``state_space`` (a `Policy`, or a
    classical reference) flies under: that, and a `Policy`'s run's `env_fields`."""
    return {"state_space": policy.state_space, **dict(getattr(policy, "env_fields", ()))}


def policy_env_fields(cfg) -> dict:
    """A config's values of `POLICY_ENV_FIELDS` (those it sets in ``env.params``)."""
    given = dict(cfg.env.params or {})
    return {k: given[k] for k in POLICY_ENV_FIELDS if k in given}


def nonfinite_leaf(params: Any) -> str | None:
    """The path of the first leaf of ``params`` holding a NaN or an infinity, or None."""
    for path, leaf in jax.tree_util.tree_leaves_with_path(params):
        leaf = np.asarray(leaf)
        if np.issubdtype(leaf.dtype, np.floating) and not np.all(np.isfinite(leaf)):
            return jax.tree_util.keystr(path)
    return None


def save_policy(directory: str | Path, cfg: config_lib.Config, actor_params: Any) -> Path:
    """Write ``actor_params`` and ``cfg`` as a policy directory.

    Raises PolicyError, writing nothing, if a parameter is NaN or infinite; OSError if
    the directory cannot be written (orbax's own failures included).
    """

    params = jax.device_get(actor_params)
    bad = nonfinite_leaf(params)
    if bad is not None:
        raise PolicyError(f"the actor holds NaN or infinite values (in {bad}); not exported")
    directory = Path(directory).absolute()
    directory.mkdir(parents=True, exist_ok=True)
    try:
        with contained():
            ckpt = checkpointer()  # orbax imported here: 0.2 s that a package import skips
            ckpt.save(directory / "actor", params, force=True)
    except OSError:
        raise
    except Exception as err:  # orbax and tensorstore raise many kinds
        raise OSError(describe(err)) from None
    tmp = directory / f"config.yaml.tmp-{os.getpid()}"
    try:
        tmp.write_text(config_lib.to_yaml(cfg))
        tmp.replace(directory / "config.yaml")
    finally:
        tmp.unlink(missing_ok=True)
    return directory


def _policy_dir(path: Path) -> Path:
    if (path / "policy" / "config.yaml").exists() or (path / "policy").is_dir():
        return path / "policy"
    return path


def load_policy(run_dir: str | Path) -> Policy:
    """The deterministic policy of a run directory or a policy directory.

    Raises PolicyError when the directory, its config or its actor checkpoint is
    missing, when the checkpoint is incomplete, or when it does not match the config.
    """
    cfg, actor_dir = _read_config(Path(run_dir))
    agent = make_agent(cfg.agent)
    obs_size = config_lib.observation_size(cfg)
    template = jax.eval_shape(
        lambda: agent.actor_params(agent.init(jax.random.key(0), obs_size, 2))
    )
    params = _restore(actor_dir, template, cfg)
    bad = nonfinite_leaf(params)
    if bad is not None:
        raise PolicyError(
            f"non-finite actor: {str(actor_dir)!r} holds NaN or infinite values (in {bad})"
        )
    # Device arrays, as a trained actor's: programs taking a policy compile once for both.
    params = jax.device_put(params)
    return make_policy(params, agent, cfg.env.state_space, cfg.name, policy_env_fields(cfg))


def _read_config(path: Path) -> tuple[config_lib.Config, Path]:
    """A policy's config and its actor checkpoint's folder."""
    if not path.is_dir():
        raise PolicyError(f"no such run or policy directory: {str(path)!r}")
    pdir = _policy_dir(path)
    cfg_file = pdir / "config.yaml"
    if not cfg_file.is_file():
        raise PolicyError(f"missing config: {str(cfg_file)!r} does not exist")
    actor_dir = pdir / "actor"
    if not actor_dir.is_dir():
        raise PolicyError(f"missing checkpoint: {str(actor_dir)!r} does not exist")
    try:
        cfg = config_lib.load(cfg_file)
    except config_lib.ConfigError as err:
        raise PolicyError(f"bad config {str(cfg_file)!r}: {err}") from None
    missing = [f for f in ("_CHECKPOINT_METADATA", "_METADATA") if not (actor_dir / f).is_file()]
    if missing:
        raise PolicyError(
            f"partial checkpoint: {str(actor_dir)!r} lacks {missing[0]} (an interrupted save?)"
        )
    return cfg, actor_dir


def _restore(actor_dir: Path, template, cfg: config_lib.Config):
    """The actor's parameters, checked against the shapes its config gives them."""
    ckpt = checkpointer()
    try:
        with contained():
            stored = ckpt.metadata(actor_dir.absolute())
    except (FileNotFoundError, ValueError, OSError) as err:
        raise PolicyError(
            f"partial checkpoint: {str(actor_dir)!r} cannot be read ({type(err).__name__})"
        ) from None
    want = {
        jax.tree_util.keystr(k): v.shape for k, v in jax.tree_util.tree_leaves_with_path(template)
    }
    have = _shapes(stored)
    if have is not None and have and have != want:
        diff = sorted(set(have.items()) ^ set(want.items()))[:2]
        raise PolicyError(
            f"mismatched checkpoint: {str(actor_dir)!r} does not fit the actor of its config "
            f"(agent.algo={cfg.agent.algo}, agent.hidden={list(cfg.agent.hidden)}, "
            f"state_space={cfg.env.state_space}): first differences {diff}"
        )
    try:
        with contained():
            return ckpt.restore(actor_dir.absolute(), template)
    except Exception as err:  # orbax and tensorstore raise many kinds
        first = describe(err)
        kind = (
            "partial"
            if isinstance(err, OSError)
            or "error while reading" in str(err).lower()
            or "not found" in first.lower()
            else "mismatched"
        )
        raise PolicyError(f"{kind} checkpoint: {str(actor_dir)!r}: {first}") from None


def _shapes(metadata) -> dict | None:
    """Leaf path -> shape of an orbax metadata tree, or None if it has no shapes."""
    tree = getattr(metadata, "item_metadata", metadata)
    tree = getattr(tree, "tree", tree)
    try:
        leaves = jax.tree_util.tree_leaves_with_path(
            tree, is_leaf=lambda x: hasattr(x, "shape") and not isinstance(x, dict)
        )
        return {jax.tree_util.keystr(k): tuple(v.shape) for k, v in leaves}
    except AttributeError:
        return None
