"""The inner (lower-level) learner: SAC on TorchRL parts, with HuRL.

- :class:`SACConfig`, :class:`HuRLConfig`: typed, validated settings.
- :class:`SACLearner`: ``train(frames)``, ``evaluate(episodes)``,
  ``configure(target)`` (in place; buffer and weights persist),
  ``state_dict()`` / ``load_state_dict()`` / ``save`` / ``load``.
- ``build``: the learner on this project's envs (:func:`sac_from_env_config`,
  :func:`sac_for_reacher`, :func:`sac_for_gym`).
- ``backends``: the two update paths (TorchRL's ``SACLoss``, or the fused one).
- ``hurl``: reshaping ``r + (1 - lam) gamma h(s')`` with discount ``lam gamma``,
  lam schedules, heuristics (zero, sparse-Reacher distance, Monte-Carlo
  regression, the previous configuration's critic).
- ``bc``: behaviour-cloning warm start of the actor.
"""

from .backends import FusedBackend, TorchRLBackend
from .bc import behavior_clone
from .build import reacher_env_factory, sac_for_gym, sac_for_reacher, sac_from_env_config
from .config import HuRLConfig, SACConfig
from .hurl import (
    MCHeuristic,
    PrevCriticHeuristic,
    discounted_returns,
    lam_schedule,
    load_offline,
    make_distance_heuristic,
    reshape_batch,
    reshape_reward,
    zero_heuristic,
)
from .sac import SACLearner

__all__ = [
    "FusedBackend",
    "HuRLConfig",
    "MCHeuristic",
    "PrevCriticHeuristic",
    "SACConfig",
    "SACLearner",
    "TorchRLBackend",
    "behavior_clone",
    "discounted_returns",
    "lam_schedule",
    "load_offline",
    "make_distance_heuristic",
    "reacher_env_factory",
    "reshape_batch",
    "reshape_reward",
    "sac_for_gym",
    "sac_for_reacher",
    "sac_from_env_config",
    "zero_heuristic",
]
