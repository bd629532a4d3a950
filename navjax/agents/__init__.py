"""The learners: SAC, TD3, DDPG and a recurrent SAC as pure functions over
struct-dataclass states."""

from __future__ import annotations

from navjax.agents.common import Agent, Transition
from navjax.agents.ddpg import DDPG
from navjax.agents.recurrent import RecurrentSAC
from navjax.agents.sac import SAC
from navjax.agents.td3 import TD3


def make_agent(cfg, axis_name: str | None = None) -> Agent:
    """The learner an `AgentConfig` names, with its hyperparameters; ``axis_name``: the
    mapped axis its gradients are averaged over (data-parallel training)."""
    hidden = tuple(cfg.hidden)
    common = dict(
        hidden=hidden,
        actor_lr=cfg.actor_lr,
        critic_lr=cfg.critic_lr,
        gamma=cfg.gamma,
        tau=cfg.tau,
        reward_scale=cfg.reward_scale,
        critic_layer_norm=cfg.critic_layer_norm,
        axis_name=axis_name,
    )
    if cfg.algo == "sac" and cfg.gru:
        return RecurrentSAC(
            units=cfg.gru,
            seq_len=cfg.seq_len,
            burn_in=cfg.burn_in,
            n_step=cfg.n_step,
            alpha_lr=cfg.alpha_lr,
            init_alpha=cfg.init_alpha,
            target_entropy=cfg.target_entropy,
            **common,
        )
    if cfg.algo == "sac":
        return SAC(
            alpha_lr=cfg.alpha_lr,
            init_alpha=cfg.init_alpha,
            target_entropy=cfg.target_entropy,
            crossq=cfg.crossq,
            critic_bins=cfg.critic_bins,
            value_min=cfg.value_min,
            value_max=cfg.value_max,
            imitation=cfg.imitation,
            imitation_filter=cfg.imitation_filter,
            **common,
        )
    if cfg.algo == "td3":
        return TD3(
            policy_delay=cfg.policy_delay,
            target_noise=cfg.target_noise,
            noise_clip=cfg.noise_clip,
            explore_noise=cfg.explore_noise,
            **common,
        )
    if cfg.algo == "ddpg":
        return DDPG(explore_noise=cfg.explore_noise, **common)
    raise ValueError(f"agent.algo={cfg.algo!r} must be one of ('sac', 'td3', 'ddpg')")


__all__ = ["DDPG", "SAC", "TD3", "RecurrentSAC", "Agent", "Transition", "make_agent"]
