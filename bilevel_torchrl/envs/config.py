"""The typed, validated config of the configurable Reacher (the lower level's env).

Every field is checked in ``__post_init__``; a bad value raises ``ValueError``
naming the field and the value, before any env is built.
"""

from __future__ import annotations

from dataclasses import dataclass

from .._validate import MAX_STEPS
from .._validate import owned_integer as _int
from .._validate import owned_real as _real

#: Range of Reacher's target slide joints in ``reacher.xml``: a target outside
#: it would be pushed back by the joint limit, so no box may extend past it.
TARGET_JOINT_LIMIT = 0.27



@dataclass
class ReacherConfig:
    """The configurable MuJoCo Reacher (lower level) and its TorchRL batch."""

    sparse: bool = False
    """Sparse reward of seed 001: 0 within ``success_radius`` of the target, -1 elsewhere."""

    success_radius: float = 0.01
    """Fingertip-target distance (m) that counts as success (seed 001 uses 0.01)."""

    bounds: float = 0.25
    """Targets are clipped to the box [-bounds, bounds]^2 (seed 000: 0.25); at most 0.27,
    the range of Reacher's target joints."""

    config_noise: float = 0.0
    """Std (m) of the Gaussian noise added to the clipped target: noise on the realized
    target. It is not the delta_c of seed 000's lemmas, which bounds the total
    variation TV(P_c(.|s,a), P(.|s,a)) between the ideally configured and the real
    kernel; no such bound follows from this std, and the lemmas' figures are not
    computed from it."""

    reward_dist_weight: float = 1.0
    """Reacher-v5's weight of -||fingertip - target|| in the dense reward."""

    reward_control_weight: float = 1.0
    """Reacher-v5's weight of -||action||^2 in the dense reward (1.0 in its code)."""

    max_episode_steps: int = 50
    """Inner frames per episode (Reacher-v5's time limit)."""

    num_envs: int = 1
    """Sub-envs stepped together in one TorchRL env (all in-process)."""

    device: str = "cpu"
    """Device of the TorchRL env's output tensors."""

    def __post_init__(self):
        o = "ReacherConfig"
        if not isinstance(self.sparse, bool):
            raise ValueError(f"{o}.sparse: must be a bool, got {self.sparse!r}")
        self.success_radius = _real(o, "success_radius", self.success_radius, low=0.0,
                                    low_open=True)
        self.bounds = _real(o, "bounds", self.bounds, low=0.0, low_open=True,
                            high=TARGET_JOINT_LIMIT)
        self.config_noise = _real(o, "config_noise", self.config_noise, low=0.0)
        self.reward_dist_weight = _real(o, "reward_dist_weight", self.reward_dist_weight)
        self.reward_control_weight = _real(o, "reward_control_weight",
                                           self.reward_control_weight)
        self.max_episode_steps = _int(o, "max_episode_steps", self.max_episode_steps, 1,
                                      MAX_STEPS)
        self.num_envs = _int(o, "num_envs", self.num_envs, 1)
        if not isinstance(self.device, str):
            raise ValueError(f"{o}.device: must be a str, got {self.device!r}")

    def env_kwargs(self) -> dict:
        """Keyword arguments of :class:`ConfigurableReacher` taken from this config."""
        return dict(bounds=self.bounds, sparse=self.sparse, success_radius=self.success_radius,
                    config_noise=self.config_noise, reward_dist_weight=self.reward_dist_weight,
                    reward_control_weight=self.reward_control_weight)
