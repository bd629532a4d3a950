"""DDPG (Lillicrap et al. 2016) with Gaussian exploration noise 0.1 (SPEC 6).

DDPG is TD3's update with one critic, no target policy smoothing and an actor update
at every step, so it is that configuration of `navjax.agents.td3.TD3` rather than a
second copy of the same code.
"""

from __future__ import annotations

from dataclasses import dataclass

from navjax.agents.td3 import TD3, TD3State

DDPGState = TD3State


@dataclass(frozen=True)
class DDPG(TD3):
    policy_delay: int = 1
    target_noise: float = 0.0
    num_critics: int = 1
