"""The upper level: the PPO configurator and the cross-level reward."""

from ..objective import OBJECTIVES, change_cost, configurator_reward, next_target
from .baselines import normalized_score
from .config import PPOConfig
from .ppo import PPOConfigurator

__all__ = ["OBJECTIVES", "PPOConfig", "PPOConfigurator", "change_cost", "configurator_reward",
           "next_target", "normalized_score"]
