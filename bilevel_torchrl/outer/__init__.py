"""The upper level: the PPO configurator and the cross-level reward."""

from ..objective import OBJECTIVES, change_cost, configurator_reward, next_target
from .config import PPOConfig
from .ppo import PPOConfigurator

__all__ = ["OBJECTIVES", "PPOConfig", "PPOConfigurator", "change_cost", "configurator_reward",
           "next_target"]
