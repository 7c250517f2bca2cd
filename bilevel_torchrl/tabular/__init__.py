"""Exact finite-MDP math of both seeds, in torch, batched over kernels.

See docs/theory.md for the map from each equation to its function.
"""

from .bilevel import BilevelMDP, BilevelResult, bilevel_value_iteration
from .mdp import (
    LowerLevelResult,
    bellman_q,
    lower_level_vi,
    policy_evaluation,
    policy_iteration,
    state_visitation,
)
from .upper import UpperLevelResult, upper_level_vi, upper_policy_evaluation, upper_reward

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

from .bounds import (  # noqa: E402
    bilevel_error_bound,
    estimation_error_bound,
    max_tv_distance,
    perturb_kernel,
    propagated_reward_error_bound,
    tv_distance,
)
from .examples import configurable_gridworld, random_bilevel_mdp  # noqa: E402
from .hurl import (  # noqa: E402
    HuRLDecomposition,
    corollary_4_1_bound,
    discounted_future_sum,
    heuristic_offset_error,
    hurl_decomposition,
    is_improvable,
    prop_4_1_regret,
    prop_4_2_bounds,
    prop_4_3_bound,
    reshape_mdp,
    reshaped_optimal_advantage,
)

__all__ += [
    "HuRLDecomposition",
    "bilevel_error_bound",
    "configurable_gridworld",
    "corollary_4_1_bound",
    "discounted_future_sum",
    "estimation_error_bound",
    "heuristic_offset_error",
    "hurl_decomposition",
    "is_improvable",
    "max_tv_distance",
    "perturb_kernel",
    "prop_4_1_regret",
    "prop_4_2_bounds",
    "prop_4_3_bound",
    "propagated_reward_error_bound",
    "random_bilevel_mdp",
    "reshape_mdp",
    "reshaped_optimal_advantage",
    "tv_distance",
]
