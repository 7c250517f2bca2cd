"""The lower level's environments: the configurable Reacher, configuration spaces over
MuJoCo fields, the batched TorchRL envs, and closed-form stand-ins of a lane.

- :class:`ConfigurableReacher`: gymnasium's Reacher-v5 whose target is a
  persistent configuration (dense, or seed 001's sparse reward).
- :func:`make_reacher_env`, :func:`set_targets`, :func:`get_targets`: the
  batched TorchRL env over it, reconfigurable in place.
- :func:`make_gym_env`, :func:`check_env_id`: any gymnasium env with flat Box spaces
  (Hopper-v5, ...) as a batched TorchRL env with the same keys, for the inner learner.
- :class:`ConfigSpace`, :class:`Param`, :class:`ConfigurableMujocoEnv`: d-dimensional
  configurations of MuJoCo model parameters (masses, frictions, gravity, gears,
  positions, held joints) for any gymnasium MuJoCo env; Reacher's target is
  :func:`reacher_target_space`.
- :class:`AnalyticLane`, :class:`TabularLane`: a lane whose J is closed form (no
  learning), for exact tests of the upper level. (The upper MDP as a TorchRL env is
  ``trainer.ConfiguratorEnv``.)

Importing this package registers ``bilevel_torchrl/ConfigurableReacher-v0`` and
``bilevel_torchrl/SparseConfigurableReacher-v0`` with gymnasium (50-step episodes).
"""

import gymnasium as _gym

from .config import ReacherConfig
from .config_space import ConfigSpace
from .env_config import InnerEnvConfig
from .gym_envs import GymBatchEnv, check_env_id, make_gym_env, set_env_config
from .mujoco_env import REACHER_RESET_NOISE, ConfigurableMujocoEnv
from .params import Param
from .reacher import ConfigurableReacher, sparse_reacher_heuristic
from .spaces import (
    SPACES,
    halfcheetah_friction_space,
    hopper_physics_space,
    make_space,
    reacher_target_space,
)
from .standins import (
    AnalyticLane,
    SingleLane,
    TabularLane,
    grid_points,
    reacher_episode_lane,
    reacher_grid_mdp,
)
from .torchrl_envs import ReacherBatchEnv, get_targets, make_reacher_env, set_targets

DENSE_ID = "bilevel_torchrl/ConfigurableReacher-v0"
SPARSE_ID = "bilevel_torchrl/SparseConfigurableReacher-v0"


def _register() -> None:
    entry = "bilevel_torchrl.envs.reacher:ConfigurableReacher"
    for env_id, kwargs in ((DENSE_ID, {}), (SPARSE_ID, {"sparse": True})):
        if env_id not in _gym.registry:  # re-imports must not warn about re-registration
            _gym.register(id=env_id, entry_point=entry, max_episode_steps=50, kwargs=kwargs)


_register()

__all__ = [
    "DENSE_ID",
    "REACHER_RESET_NOISE",
    "SPACES",
    "SPARSE_ID",
    "AnalyticLane",
    "ConfigSpace",
    "ConfigurableMujocoEnv",
    "ConfigurableReacher",
    "GymBatchEnv",
    "InnerEnvConfig",
    "SingleLane",
    "Param",
    "ReacherBatchEnv",
    "ReacherConfig",
    "TabularLane",
    "check_env_id",
    "get_targets",
    "grid_points",
    "halfcheetah_friction_space",
    "hopper_physics_space",
    "make_gym_env",
    "make_space",
    "set_env_config",
    "make_reacher_env",
    "reacher_episode_lane",
    "reacher_target_space",
    "reacher_grid_mdp",
    "set_targets",
    "sparse_reacher_heuristic",
]
