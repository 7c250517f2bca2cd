"""The cross-level reward and the configuration step, as pure functions (seed 000).

The upper MDP (``upper.UpperMDP``, and through it ``trainer.ConfiguratorEnv`` and the
nested trainer), the box and the grid references call these, so the cross-level reward is
defined in one place.
"""

from __future__ import annotations

import torch
from torch import Tensor

OBJECTIVES = ("cooperative", "adversarial")


def change_cost(delta: Tensor, lambda_cost: float) -> Tensor:
    """C(P, b) = lambda_cost * ||b||_2 over the last dimension of ``delta`` (d entries; (dx, dy)
    on Reacher). Per-dimension weights: ``box.ConfigBox.cost``."""
    return lambda_cost * torch.linalg.vector_norm(delta, dim=-1)


def configurator_reward(J: Tensor, cost: Tensor, objective: str = "cooperative") -> Tensor:
    """Seed 000's upper reward, the one definition: R = J - C (cooperative) or R = -J - C
    (adversarial: the configurator hurts the agent), with C the change cost of the applied
    shift (:func:`change_cost`, or a box's weighted ``box.ConfigBox.cost``).

    ``J`` and ``cost`` are ``[...]`` (one entry per lane).
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective: must be one of {OBJECTIVES}, got {objective!r}")
    sign = 1.0 if objective == "cooperative" else -1.0
    return sign * J - cost


def next_target(target: Tensor, shift: Tensor, max_shift: float, bounds: float) -> tuple[Tensor, Tensor]:
    """The configuration step: clip the shift to [-max_shift, max_shift]^d, then the
    requested target ``target + shift`` to the box [-bounds, bounds]^d (a box of other
    bounds: ``box.ConfigBox.step``).

    Returns ``(requested_target, applied_shift)``; the cost is that of the applied shift.
    """
    shift = shift.clamp(-max_shift, max_shift)
    return (target + shift).clamp(-bounds, bounds), shift
