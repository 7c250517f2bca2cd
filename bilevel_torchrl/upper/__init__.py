"""The upper level's MDP (seed 000's M_U), defined once: its config, its reset,
observation and step over lanes, the result the lower level reports per outer step, and
the finite upper MDP of a configuration grid.

- :class:`UpperConfig`: shifts, K, lambda_cost, N, resets, objective, features.
- :class:`UpperMDP`, :class:`UpperState`, :class:`UpperStep`: M_U batched over lanes.
- :class:`InnerResult`, :class:`LowerLevel`: what crosses between the levels.
- :func:`grid_upper_mdp`: ``(Q, cost)`` of a grid for exact upper value iteration.
"""

from .config import FEATURES, INNER_RESETS, J_ESTIMATORS, UpperConfig
from .grid import grid_upper_mdp
from .mdp import UpperMDP, UpperState, UpperStep, default_box, observation_dim
from .result import InnerResult, LowerLevel

__all__ = ["FEATURES", "INNER_RESETS", "J_ESTIMATORS", "InnerResult", "LowerLevel",
           "UpperConfig", "UpperMDP", "UpperState", "UpperStep", "default_box", "grid_upper_mdp",
           "observation_dim"]
