"""The nested trainer: the one package that knows both levels.

- :class:`NestedTrainer` (``loop``): the schedule (roll out the upper MDP, update, fire
  callbacks); :class:`TrainerConfig` its typed config.
- ``reference``: the grid / sampling oracle on the current learners (W*, W_fixed).
- ``figures``, ``callbacks`` (progress bars, stop signals, dashboard, checkpoints),
  ``persistence`` (a run's checkpoints written and read back).
- :class:`ConfiguratorEnv`: the upper MDP over one lane as a TorchRL env.
- ``final``: the final evaluation (the configurator's mean policy on the final learner).
"""

from .callbacks import Callback, default_callbacks
from .config import CONFIGURATORS, TrainerConfig
from .configurator_env import ConfiguratorEnv
from .final import final_evaluation
from .loop import Interrupted, NestedTrainer
from .persistence import TRAINER_KIND, ResumePoint, read_checkpoint, write_checkpoint
from .reference import neighbour_diff, oracle_grid_size

__all__ = ["CONFIGURATORS", "TRAINER_KIND", "Callback", "ConfiguratorEnv", "Interrupted",
           "NestedTrainer", "ResumePoint", "TrainerConfig", "default_callbacks",
           "final_evaluation", "neighbour_diff", "oracle_grid_size", "read_checkpoint",
           "write_checkpoint"]
