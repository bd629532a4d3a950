"""Trained policies: export the actor of a run, load it back as a jittable function.

A policy directory holds ``config.yaml`` (the run's resolved config) and ``actor/``,
an orbax checkpoint of the actor's parameters (well under a megabyte). Training writes
one at ``runs/<name>/policy/``.

    policy = navjax.load_policy("runs/ours")
    action = policy(obs)          # deterministic (mean) action in [-1, 1]^2
    policy.state_space            # "proposed": the observation it expects

`Policy` is a pytree whose only leaves are the actor's parameters, so ``jax.jit`` of a
function taking a policy compiles once for every policy of the same architecture.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp
from flax import struct

from navjax import config as config_lib
from navjax.agents import make_agent


class PolicyError(RuntimeError):
    """A missing, partial or mismatched policy checkpoint; the message says which."""


@struct.dataclass
class Policy:
    params: Any
    agent: Any = struct.field(pytree_node=False)
    state_space: str = struct.field(pytree_node=False)
    name: str = struct.field(pytree_node=False, default="")

    def __call__(self, obs):
        """Deterministic action(s) in [-1, 1]^2 for observation(s) (..., obs_size)."""
        return self.agent.policy(self.params, obs)


def save_policy(directory: str | Path, cfg: config_lib.Config, actor_params: Any) -> Path:
    """Write ``actor_params`` and ``cfg`` as a policy directory."""
    directory = Path(directory).absolute()
    directory.mkdir(parents=True, exist_ok=True)
    ckpt = ocp.StandardCheckpointer()
    ckpt.save(directory / "actor", jax.device_get(actor_params), force=True)
    ckpt.wait_until_finished()
    (directory / "config.yaml").write_text(config_lib.to_yaml(cfg))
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
    path = Path(run_dir)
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
    agent = make_agent(cfg.agent)
    obs_size = config_lib.observation_size(cfg)
    template = jax.eval_shape(
        lambda: agent.actor_params(agent.init(jax.random.key(0), obs_size, 2))
    )
    missing = [f for f in ("_CHECKPOINT_METADATA", "_METADATA") if not (actor_dir / f).is_file()]
    if missing:
        raise PolicyError(
            f"partial checkpoint: {str(actor_dir)!r} lacks {missing[0]} (an interrupted save?)"
        )
    ckpt = ocp.StandardCheckpointer()
    try:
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
        params = ckpt.restore(actor_dir.absolute(), template)
    except Exception as err:  # orbax and tensorstore raise many kinds
        first = (str(err).strip().splitlines() or [type(err).__name__])[0][:200]
        kind = (
            "partial"
            if isinstance(err, OSError) or "not found" in first.lower()
            else ("mismatched")
        )
        raise PolicyError(f"{kind} checkpoint: {str(actor_dir)!r}: {first}") from None
    return Policy(params=params, agent=agent, state_space=cfg.env.state_space, name=cfg.name)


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
