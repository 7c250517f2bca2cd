"""The inner (lower-level) learner: SAC on TorchRL parts, with HuRL.

- :class:`SACConfig`, :class:`HuRLConfig`: typed, validated settings.
- :class:`SACLearner`: ``train(frames)``, ``evaluate(episodes)``,
  ``configure(target)`` (in place; buffer and weights persist),
  ``state_dict()`` / ``load_state_dict()`` / ``save`` / ``load``.
- ``hurl``: reshaping ``r + (1 - lam) gamma h(s')`` with discount ``lam gamma``,
  lam schedules, heuristics (zero, sparse-Reacher distance, Monte-Carlo
  regression, the previous configuration's critic).
- ``bc``: behaviour-cloning warm start of the actor.
"""

from ..checkpoint import atomic_torch_save as atomic_save
from .bc import behavior_clone
from .config import HuRLConfig, SACConfig
from .hurl import (
    MCHeuristic,
    PrevCriticHeuristic,
    discounted_returns,
    lam_schedule,
    make_distance_heuristic,
    reshape_batch,
    reshape_reward,
    zero_heuristic,
)
from .sac import FusedBackend, SACLearner, TorchRLBackend, reacher_env_factory

__all__ = [
    "FusedBackend",
    "HuRLConfig",
    "MCHeuristic",
    "PrevCriticHeuristic",
    "SACConfig",
    "SACLearner",
    "TorchRLBackend",
    "atomic_save",
    "behavior_clone",
    "discounted_returns",
    "lam_schedule",
    "make_distance_heuristic",
    "reacher_env_factory",
    "reshape_batch",
    "reshape_reward",
    "zero_heuristic",
]
