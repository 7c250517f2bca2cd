"""Seed 000's upper-level MDP M_U, batched over lanes: the one definition of reset,
observation and step, shared by the nested trainer and ``trainer.ConfiguratorEnv``.

State: each lane's realized configuration theta in a box of d dimensions (``box.ConfigBox``:
Reacher's target (x, y) in [-bounds, bounds]^2 by default), the outer step k and J of the
current configuration. Action b_k: a shift of theta (d entries). One outer step:

    requested = clip(theta + clip(b_k, -max_shift, max_shift), low, high)
    the lower level configures it (realized theta), trains N inner frames, evaluates J
    R_k = +/-J - lambda_cost ||w * clip(b_k)||_2        (w: the box's cost weights, or 1)

An outer episode is K = ``horizon`` steps from a fixed start or a uniform draw over
the box. The lower level is an executor (``bilevel_torchrl.lower``, a :class:`~.result.LowerLevel`):
one call per outer step for all lanes.

Observation ``[lanes, d + len(features)]``: theta scaled to [-1, 1]^d (target / bounds on
Reacher), then the
features in ``cfg.features`` order: "time" = k / K, "return" = J * ``return_scale``
(the trainer passes its reward scale, so that the configurator sees J and R alike),
"frames_trained" = log(1 + F / (K N)) for the F inner frames per lane the learner has trained
on (since the run's start; since the episode's start with ``inner_reset: per_episode``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from ..box import ConfigBox
from ..guards import check_finite
from ..objective import configurator_reward
from .config import UpperConfig
from .result import InnerResult, LowerLevel


@dataclass
class UpperState:
    """Where each lane of M_U is: realized configurations ``[L, d]``, J of them ``[L]``, step k, and
    the inner frames per lane the learner has trained on (the "frames_trained" feature)."""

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
        box: the configuration space (:class:`~bilevel_torchrl.box.ConfigBox`); None is
            Reacher's target box ``[-cfg.bounds, cfg.bounds]^2`` with ``cfg.max_shift``.
    """

    def __init__(self, cfg: UpperConfig, lower: LowerLevel, generator: torch.Generator | None = None,
                 return_scale: float = 1.0, box: ConfigBox | None = None):
        if not isinstance(cfg, UpperConfig):
            raise ValueError(f"cfg: must be a UpperConfig, got {type(cfg).__name__}")
        self.box = default_box(cfg) if box is None else box
        if not isinstance(self.box, ConfigBox):
            raise ValueError(f"box: must be a ConfigBox, got {type(self.box).__name__}")
        if cfg.reset_mode == "fixed":
            self.start = self.box.check(cfg.start_config, "upper.start_config").float()
        self.cfg, self.lower = cfg, lower
        self.dim = self.box.dim
        self.num_lanes = int(lower.num_lanes)
        self.gen = generator if generator is not None else torch.Generator().manual_seed(0)
        self.return_scale = float(return_scale)
        self.obs_dim = observation_dim(cfg, self.dim)

    def start_targets(self) -> Tensor:
        """Each lane's reset configuration ``[L, d]`` (draws from ``gen`` when uniform)."""
        L = self.num_lanes
        if self.cfg.reset_mode == "fixed":
            return self.start.expand(L, self.dim).clone()
        return self.box.uniform(L, self.gen)

    def reset(self, frames: int = 0) -> UpperState:
        """Start an outer episode: configure the reset targets (J of them with "return").
        ``frames``: inner frames per lane the lower level has trained on so far (the
        "frames_trained" feature; 0 with ``inner_reset: per_episode``, which restarts it)."""
        with_J = "return" in self.cfg.features
        targets, J = self.lower.reset(self.start_targets(), with_J)
        if J is None:
            J = torch.zeros(self.num_lanes)
        else:
            self._check_J(J, "reset (lower level's J)")
        frames = 0 if self.cfg.inner_reset == "per_episode" else int(frames)
        return UpperState(targets.float(), J.float(), 0, frames)

    def observation(self, s: UpperState) -> Tensor:
        feats = [self.box.normalize(s.targets)]
        L = s.targets.shape[0]
        for f in self.cfg.features:
            if f == "time":
                feats.append(torch.full((L, 1), s.k / self.cfg.horizon))
            elif f == "return":
                feats.append(s.J.reshape(-1, 1) * self.return_scale)
            else:  # "frames_trained": outer episodes' worth of inner training, log-scaled
                episode = max(1, self.cfg.horizon * self.cfg.phase_frames)
                feats.append(torch.full((L, 1), math.log1p(s.frames / episode)))
        return torch.cat(feats, -1).float()

    def propose(self, s: UpperState, action: Tensor) -> tuple[Tensor, Tensor]:
        """The configuration step: ``(requested targets, applied shift)``."""
        action = torch.as_tensor(action).detach().cpu().float()
        if action.numel() != self.num_lanes * self.dim:
            raise ValueError(f"action: must have {self.dim} entries per lane "
                             f"({list(self.box.names)}) for {self.num_lanes} lanes, got shape "
                             f"{list(action.shape)}")
        action = action.reshape(self.num_lanes, self.dim)
        if not bool(torch.isfinite(action).all()):
            raise ValueError(f"action: must be a finite shift {list(self.box.names)}, "
                             f"got {action.tolist()}")
        return self.box.step(s.targets, action)

    def step(self, s: UpperState, action: Tensor, where: str | None = None):
        """One outer step for all lanes: ``(UpperStep, InnerResult, shift)``; the UpperStep is
        None when a stop request cut the inner phase short (finish it with :meth:`finish`).
        ``where`` names the step in a non-finite-J error."""
        requested, shift = self.propose(s, action)
        res = self.lower.step(requested, self.cfg.phase_frames)
        return (None if res.stopped else self.transition(s, shift, res, where)), res, shift

    def place(self, s: UpperState, configs: Tensor, where: str | None = None):
        """A teacher's outer step: each lane configured at ``configs`` ``[L, d]`` (clipped
        into the box; the applied shift is the whole change, whatever its size), then the
        inner phase and J, as :meth:`step` (the same return, with no change cost: a teacher
        places configurations, it does not pay for moving them)."""
        requested = self.box.clip(self._configs(configs))
        shift = requested - s.targets.float()
        res = self.lower.step(requested, self.cfg.phase_frames)
        return (None if res.stopped else self.transition(s, shift, res, where, free=True)), \
            res, shift

    def probe(self, configs: Tensor) -> InnerResult:
        """J and the teachers' scores at ``configs`` ``[L, d]`` (clipped into the box), each
        lane configured there with no inner phase: no learner update (robust PLR's new
        configurations, ACCEL's edits). The next step configures the lanes again."""
        return self.lower.step(self.box.clip(self._configs(configs)), 0)

    def _configs(self, configs: Tensor) -> Tensor:
        c = torch.as_tensor(configs).detach().cpu().float()
        if c.numel() != self.num_lanes * self.dim or not bool(torch.isfinite(c).all()):
            raise ValueError(f"configs: must be {self.num_lanes} finite configurations "
                             f"{list(self.box.names)}, got {c.tolist()}")
        return c.reshape(self.num_lanes, self.dim)

    def finish(self, s: UpperState, shift: Tensor, frames_left: int, where: str | None = None):
        """The rest of an inner phase that a stop request cut short, then the transition."""
        res = self.lower.step(None, frames_left)
        # the frames the cut phase ran before the stop count towards the learner's frames
        s = UpperState(s.targets, s.J, s.k, s.frames + self.cfg.phase_frames - int(frames_left))
        return (None if res.stopped else self.transition(s, shift, res, where)), res

    def transition(self, s: UpperState, shift: Tensor, res: InnerResult,
                   where: str | None = None, free: bool = False) -> UpperStep:
        """R and the next state from the lower level's result (realized targets and J);
        ``free``: no change cost (a teacher's placement)."""
        J = res.J.float()
        self._check_J(J, where or f"outer step {s.k} (lower level's J)")
        cost = torch.zeros_like(J) if free else self.box.cost(shift, self.cfg.lambda_cost)
        R = configurator_reward(J, cost, self.cfg.objective)
        nxt = UpperState(res.targets.float(), J, s.k + 1, s.frames + int(res.frames))
        return UpperStep(nxt, R, shift, cost, nxt.k >= self.cfg.horizon)

    @staticmethod
    def _check_J(J: Tensor, where: str) -> None:
        check_finite(where, J=J)


def default_box(cfg: UpperConfig, names=None) -> ConfigBox:
    """The box of the config: ``[cfg.low, cfg.high]`` when given, else Reacher's target box
    ``[-cfg.bounds, cfg.bounds]^2``; shifts of ``cfg.max_shift``, cost weights
    ``cfg.cost_weights``."""
    if cfg.low is not None:
        return ConfigBox(cfg.low, cfg.high, cfg.max_shift, cfg.cost_weights, names)
    return ConfigBox.symmetric(cfg.bounds, cfg.max_shift, weights=cfg.cost_weights)


def observation_dim(cfg: UpperConfig, dim: int = 2) -> int:
    """Size of the configurator's observation: the ``dim`` configuration entries, then
    ``cfg.features``."""
    return dim + len(cfg.features)
