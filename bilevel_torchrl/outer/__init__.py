"""The upper level's learners and references: the PPO configurator, the baselines (fixed,
random), the teachers (DR, PLR, robust PLR, ACCEL), PAIRED and the oracles PPO is measured against
(grid, sampling), with the normalized score they define."""

from .baselines import FixedConfigurator, RandomConfigurator
from .config import TEACHER_SCORES, PPOConfig, TeacherConfig
from .oracles import GridOracle, SamplingOracle, normalized_score, shift_grid, undefined_score_reason
from .paired import PAIRED
from .ppo import PPOConfigurator
from .teachers import ACCEL, PLR, TEACHERS, DomainRandomization, LevelBuffer, make_teacher

__all__ = ["ACCEL", "PAIRED", "PLR", "TEACHERS", "TEACHER_SCORES", "DomainRandomization", "LevelBuffer",
           "TeacherConfig", "make_teacher", "FixedConfigurator", "GridOracle", "PPOConfig", "PPOConfigurator",
           "RandomConfigurator", "SamplingOracle", "normalized_score", "shift_grid",
           "undefined_score_reason"]
