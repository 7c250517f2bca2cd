"""Exact finite-MDP math of both seeds, in torch, batched over kernels.

See docs/theory.md for the map from each equation to its function.
"""

from .mdp import (
    BilevelMDP,
    BilevelResult,
    LowerLevelResult,
    UpperLevelResult,
    bellman_q,
    bilevel_value_iteration,
    lower_level_vi,
    policy_evaluation,
    policy_iteration,
    state_visitation,
    upper_level_vi,
    upper_policy_evaluation,
    upper_reward,
)

__all__ = [
    "BilevelMDP",
    "BilevelResult",
    "LowerLevelResult",
    "UpperLevelResult",
    "bellman_q",
    "bilevel_value_iteration",
    "lower_level_vi",
    "policy_evaluation",
    "policy_iteration",
    "state_visitation",
    "upper_level_vi",
    "upper_policy_evaluation",
    "upper_reward",
]
