"""The upper level's learners and references: the PPO configurator, the baselines (fixed,
random) and the oracles PPO is measured against (grid, sampling), with the normalized
score they define."""

from .baselines import FixedConfigurator, RandomConfigurator
from .config import PPOConfig
from .oracles import GridOracle, SamplingOracle, normalized_score, shift_grid
from .ppo import PPOConfigurator

__all__ = ["FixedConfigurator", "GridOracle", "PPOConfig", "PPOConfigurator",
           "RandomConfigurator", "SamplingOracle", "normalized_score", "shift_grid"]
