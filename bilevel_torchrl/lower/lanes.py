"""The lower level seen by the nested trainer: one call serves every lane.

A *lane* is one independent outer-episode stream with its own configured
env(s). :class:`GroupLanes` is the batched protocol a lane group talks to (the group's
lower level);
:class:`PerLane` lifts single-lane stand-ins (``envs.SingleLane``: the analytic
and tabular ones) to it; ``sac_lanes.SACLanes`` is one SAC learner serving many lanes.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch
from torch import Tensor


@runtime_checkable
class GroupLanes(Protocol):
    """The lower level of ``num_lanes`` lanes.

    One outer step: ``configure(targets)`` -> ``train(frames)`` -> ``evaluate()``.
    """

    num_lanes: int

    def configure(self, targets: Tensor) -> Tensor:
        """Set each lane's target ``[L, 2]``; returns the realized targets ``[L, 2]``."""
        ...

    def train(self, frames: int, should_stop=None) -> dict:
        """One inner phase of ``frames`` inner frames per lane; returns scalars to log.

        An implementation may return early once ``should_stop()`` is true, reporting the
        frames per lane it ran as ``lane_frames``; the trainer then runs the rest later."""
        ...

    def evaluate(self) -> Tensor:
        """J of each lane's current configuration, ``[L]``."""
        ...

    def evaluate_at(self, targets: Tensor) -> Tensor:
        """J of the current agent(s) at arbitrary targets ``[n, 2]`` (no training), ``[n]``."""
        ...


class PerLane:
    """Lanes side by side. Each item is either a single lane (``envs.SingleLane``: a
    configuration ``[d]``, J a float) or :class:`GroupLanes` with its own ``num_lanes``; the
    lanes are laid out in order.

    ``evaluate_at`` uses the first item's (the items of a baseline or a test share
    one J landscape; per-lane learners differ, and the first is then the reference).
    """

    def __init__(self, items: list):
        if not items:
            raise ValueError("items: need at least one lane, got an empty list")
        self.items = list(items)
        self.sizes = [int(getattr(o, "num_lanes", 1)) for o in self.items]
        self.batched = [hasattr(o, "num_lanes") for o in self.items]
        self.num_lanes = sum(self.sizes)

    def _split(self, targets: Tensor):
        return torch.split(targets, self.sizes)

    def configure(self, targets: Tensor) -> Tensor:
        if targets.ndim != 2 or targets.shape[0] != self.num_lanes:
            raise ValueError(f"targets: expected shape [{self.num_lanes}, d], got "
                             f"{list(targets.shape)}")
        out, d = [], targets.shape[-1]
        for o, b, t in zip(self.items, self.batched, self._split(targets), strict=True):
            real = o.configure(t if b else t[0])
            out.append(torch.as_tensor(real, dtype=torch.float32).reshape(-1, d))
        return torch.cat(out)

    def train(self, frames: int, should_stop=None) -> dict:
        infos = [(o.train(frames, should_stop=should_stop) if b else o.train(frames)) or {}
                 for o, b in zip(self.items, self.batched, strict=True)]
        out = {}
        for k in set().union(*infos):  # average numeric scalars over the items
            vals = [float(i[k]) for i in infos if isinstance(i.get(k), int | float)]
            if vals:
                out[k] = sum(vals) / len(vals)
        if any("lane_frames" in i for i in infos):  # a lane stopped early: the least done
            out["lane_frames"] = min(int(i.get("lane_frames", frames)) for i in infos)
        return out

    def evaluate(self) -> Tensor:
        return torch.cat([torch.as_tensor(o.evaluate(), dtype=torch.float32).reshape(-1)
                          for o in self.items])

    def evaluate_at(self, targets: Tensor) -> Tensor:
        fn = getattr(self.items[0], "evaluate_at", None)
        if fn is None:
            raise NotImplementedError(f"{type(self.items[0]).__name__} has no evaluate_at")
        return torch.as_tensor(fn(targets), dtype=torch.float32)

    def state_dict(self) -> dict:
        return {"lanes": [o.state_dict() if hasattr(o, "state_dict") else {} for o in self.items]}

    def load_state_dict(self, state: dict) -> None:
        for o, s in zip(self.items, state["lanes"], strict=True):
            if hasattr(o, "load_state_dict"):
                o.load_state_dict(s)
