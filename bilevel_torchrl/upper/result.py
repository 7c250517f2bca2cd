"""What the lower level reports to the upper MDP for one outer step: :class:`InnerResult`,
and the interface the upper MDP calls (:class:`LowerLevel`).

The upper MDP owns these types; the lower-level runtime (``lower``: lane groups, serial
and Ray executors) implements them. Nothing else crosses between the two levels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import torch
from torch import Tensor


@dataclass
class InnerResult:
    """What the lower level returns for one outer step (all lanes, or one group's)."""

    targets: Tensor
    """Realized targets ``[lanes, 2]`` (after clipping and realization noise)."""

    J: Tensor | None
    """J of each lane's realized target ``[lanes]``; None when the phase was cut short."""

    frames: int
    """Inner frames per lane run by this call (the least over the groups)."""

    stopped: bool = False
    """A stop request ended the inner phase before ``frames`` reached the phase's length."""

    mujoco_warnings: int = 0
    """MuJoCo instability warnings raised during the phase (summed over the groups)."""

    metrics: dict[str, float] = field(default_factory=dict)
    """Inner scalars to log (losses, fps, ...): the mean over the groups."""

    timings: dict[str, float] = field(default_factory=dict)
    """Seconds a group spent configuring and training (``phase_s``) and evaluating J
    (``evaluate_s``): the slowest group's (the cost model of docs/scaling.md reads these)."""

    J_stderr: Tensor | None = None
    """Standard error of each lane's J over its evaluation episodes ``[lanes]`` (0 for a
    closed-form J, NaN for one episode); None when J is."""

    scores: dict[str, Tensor] = field(default_factory=dict)
    """Per-lane ``[lanes]`` quantities the teachers score configurations by, from J's
    evaluation episodes (``lower.sac_lanes``): ``positive_value_loss``, ``value_mean``,
    ``return_max``, ``success_rate`` (goal tasks). Empty for lanes that report none."""

    @staticmethod
    def merge(parts: list[InnerResult]) -> InnerResult:
        """One result from the groups' results, lanes laid out in group order."""
        metrics: dict[str, float] = {}
        for k in set().union(*(p.metrics for p in parts)):
            vals = [p.metrics[k] for p in parts if k in p.metrics]
            metrics[k] = sum(vals) / len(vals)
        stopped = any(p.stopped for p in parts)
        J_stderr = None if stopped or any(p.J_stderr is None for p in parts) else \
            torch.cat([p.J_stderr for p in parts])
        return InnerResult(
            targets=torch.cat([p.targets for p in parts]),
            J=None if stopped or any(p.J is None for p in parts) else torch.cat([p.J for p in parts]),
            frames=min(p.frames for p in parts), stopped=stopped,
            mujoco_warnings=sum(p.mujoco_warnings for p in parts), metrics=metrics,
            timings={k: max(p.timings.get(k, 0.0) for p in parts)
                     for k in set().union(*(p.timings for p in parts))},
            J_stderr=J_stderr, scores=merge_scores([p.scores for p in parts], stopped))


def merge_scores(parts: list[dict], stopped: bool = False) -> dict[str, Tensor]:
    """The groups' per-lane scores laid out in group order (the keys all groups report)."""
    if stopped or not parts:
        return {}
    keys = set(parts[0]).intersection(*parts[1:])
    return {k: torch.cat([torch.as_tensor(p[k]).reshape(-1) for p in parts]) for k in sorted(keys)}


@runtime_checkable
class LowerLevel(Protocol):
    """The lower level of ``num_lanes`` lanes as the upper MDP drives it (an executor)."""

    num_lanes: int

    def reset(self, configs: Tensor, with_J: bool) -> tuple[Tensor, Tensor | None]:
        """Configure each lane's reset configuration ``[L, d]``; returns the realized ones and,
        with ``with_J``, J of them."""
        ...

    def step(self, configs: Tensor | None, frames: int) -> InnerResult:
        """Configure ``configs`` (None: go on with the current ones), run an inner phase of
        ``frames`` inner frames per lane, evaluate J."""
        ...
