"""Seed 000's upper-level MDP M_U, batched over lanes: the one definition of reset,
observation and step, shared by the nested trainer and ``envs.ConfiguratorEnv``.

State: each lane's realized target (x, y) in [-bounds, bounds]^2, the outer step k
and J of the current target. Action b_k = (dx, dy). One outer step:

    requested = clip(target + clip(b_k, -max_shift, max_shift), -bounds, bounds)
    the lower level configures it (realized target), trains N inner frames, evaluates J
    R_k = +/-J - lambda_cost ||clip(b_k)||_2

An outer episode is K = ``horizon`` steps from a fixed start or a uniform draw over
the box. The lower level is an executor (``bilevel_torchrl.executors``): one call per
outer step for all lanes.

Observation ``[lanes, 2 + len(features)]``: target / bounds (in [-1, 1]), then the
features in ``cfg.features`` order: "time" = k / K, "return" = J * ``return_scale``
(the trainer passes its reward scale, so that the configurator sees J and R alike),
"inner_frames" = log(1 + F / (K N)) for the F inner frames per lane the learner has trained
on (since the run's start; since the episode's start with ``inner_reset: per_episode``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from .envs.config import ConfiguratorConfig
from .guards import check_finite
from .objective import change_cost, configurator_reward, next_target


@dataclass
class UpperState:
    """Where each lane of M_U is: realized targets ``[L, 2]``, J of them ``[L]``, step k, and
    the inner frames per lane the learner has trained on (the "inner_frames" feature)."""

    targets: Tensor
    J: Tensor
    k: int = 0
    frames: int = 0

    def to_dict(self) -> dict:
        return {"targets": self.targets, "J": self.J, "k": self.k, "frames": self.frames}

    @classmethod
    def from_dict(cls, d: dict) -> UpperState:
        return cls(d["targets"], d["J"], int(d["k"]), int(d.get("frames", 0)))


@dataclass
class UpperStep:
    """One outer step's outcome per lane: the next state, R, the applied shift and its cost."""

    state: UpperState
    reward: Tensor
    shift: Tensor
    cost: Tensor
    done: bool


class UpperMDP:
    """M_U over ``lower.num_lanes`` lanes.

    Args:
        cfg: the upper MDP's config (shifts, K, lambda_cost, N, resets, objective, features).
        lower: an executor (``reset``, ``step``; ``num_lanes``).
        generator: the stream of uniform reset draws (a fresh one seeded 0 when None).
        return_scale: the factor of the "return" feature.
    """

    def __init__(self, cfg: ConfiguratorConfig, lower, generator: torch.Generator | None = None,
                 return_scale: float = 1.0):
        if not isinstance(cfg, ConfiguratorConfig):
            raise ValueError(f"cfg: must be a ConfiguratorConfig, got {type(cfg).__name__}")
        self.cfg, self.lower = cfg, lower
        self.num_lanes = int(lower.num_lanes)
        self.gen = generator if generator is not None else torch.Generator().manual_seed(0)
        self.return_scale = float(return_scale)
        self.obs_dim = observation_dim(cfg)

    def start_targets(self) -> Tensor:
        """Each lane's reset configuration ``[L, 2]`` (draws from ``gen`` when uniform)."""
        L, b = self.num_lanes, self.cfg.bounds
        if self.cfg.reset_mode == "fixed":
            return torch.tensor(self.cfg.start_target, dtype=torch.float32).expand(L, 2).clone()
        return ((torch.rand(L, 2, generator=self.gen) * 2 - 1) * b).float()

    def reset(self, frames: int = 0) -> UpperState:
        """Start an outer episode: configure the reset targets (J of them with "return").
        ``frames``: inner frames per lane the lower level has trained on so far (the
        "inner_frames" feature; 0 with ``inner_reset: per_episode``, which restarts it)."""
        with_J = "return" in self.cfg.features
        targets, J = self.lower.reset(self.start_targets(), with_J)
        if J is None:
            J = torch.zeros(self.num_lanes)
        else:
            self._check_J(J, "reset (oracle.evaluate)")
        frames = 0 if self.cfg.inner_reset == "per_episode" else int(frames)
        return UpperState(targets.float(), J.float(), 0, frames)

    def observation(self, s: UpperState) -> Tensor:
        feats = [s.targets / self.cfg.bounds]
        L = s.targets.shape[0]
        for f in self.cfg.features:
            if f == "time":
                feats.append(torch.full((L, 1), s.k / self.cfg.horizon))
            elif f == "return":
                feats.append(s.J.reshape(-1, 1) * self.return_scale)
            else:  # "inner_frames": outer episodes' worth of inner training, log-scaled
                episode = max(1, self.cfg.horizon * self.cfg.inner_frames)
                feats.append(torch.full((L, 1), math.log1p(s.frames / episode)))
        return torch.cat(feats, -1).float()

    def propose(self, s: UpperState, action: Tensor) -> tuple[Tensor, Tensor]:
        """The configuration step: ``(requested targets, applied shift)``."""
        action = torch.as_tensor(action).detach().cpu().float().reshape(self.num_lanes, 2)
        if not bool(torch.isfinite(action).all()):
            raise ValueError(f"action: must be a finite (dx, dy), got {action.tolist()}")
        return next_target(s.targets, action, self.cfg.max_shift, self.cfg.bounds)

    def step(self, s: UpperState, action: Tensor, where: str | None = None):
        """One outer step for all lanes: ``(UpperStep, InnerResult, shift)``; the UpperStep is
        None when a stop request cut the inner phase short (finish it with :meth:`finish`).
        ``where`` names the step in a non-finite-J error."""
        requested, shift = self.propose(s, action)
        res = self.lower.step(requested, self.cfg.inner_frames)
        return (None if res.stopped else self.transition(s, shift, res, where)), res, shift

    def finish(self, s: UpperState, shift: Tensor, frames_left: int, where: str | None = None):
        """The rest of an inner phase that a stop request cut short, then the transition."""
        res = self.lower.step(None, frames_left)
        # the frames the cut phase ran before the stop count towards the learner's frames
        s = UpperState(s.targets, s.J, s.k, s.frames + self.cfg.inner_frames - int(frames_left))
        return (None if res.stopped else self.transition(s, shift, res, where)), res

    def transition(self, s: UpperState, shift: Tensor, res, where: str | None = None) -> UpperStep:
        """R and the next state from the lower level's result (realized targets and J)."""
        J = res.J.float()
        self._check_J(J, where or f"outer step {s.k} (oracle.evaluate)")
        R = configurator_reward(J, shift, self.cfg.lambda_cost, self.cfg.objective)
        nxt = UpperState(res.targets.float(), J, s.k + 1, s.frames + int(res.frames))
        return UpperStep(nxt, R, shift, change_cost(shift, self.cfg.lambda_cost),
                         nxt.k >= self.cfg.horizon)

    @staticmethod
    def _check_J(J: Tensor, where: str) -> None:
        check_finite(where, J=J)


def observation_dim(cfg: ConfiguratorConfig) -> int:
    """Size of the configurator's observation: the target, then ``cfg.features``."""
    return 2 + len(cfg.features)
