"""TorchRL factories over :class:`ConfigurableReacher`.

``make_reacher_env`` returns ``TransformedEnv(ReacherBatchEnv, DoubleToFloat,
StepCounter, InitTracker, RewardSum)``. ``ReacherBatchEnv`` steps its gymnasium
sub-envs one after the other in this process and writes their outputs into one
batch (``batch.SubEnvBatch``, shared with ``GymBatchEnv``).

The target of every sub-env can be changed in place with :func:`set_targets`:
the collector that steps the env keeps running across configurations, and each
sub-env picks its new target up at its next reset.
"""

from __future__ import annotations

import numpy as np
import torch
from torchrl.envs import TransformedEnv

from .batch import SubEnvBatch, check_seed, wrap_batch
from .config import ReacherConfig
from .reacher import ConfigurableReacher, check_xy

__all__ = ["ReacherBatchEnv", "get_targets", "make_reacher_env", "set_targets"]

OBS_DIM = 10


class ReacherBatchEnv(SubEnvBatch):
    """``num_envs`` ConfigurableReachers as one TorchRL env of batch size ``[num_envs]``.

    Each sub-env (a lane, when targets differ) runs Reacher's 50-step episodes
    (``cfg.max_episode_steps``); ``truncated`` is set at the time limit and the
    env never terminates, as in Reacher-v5. Outputs are float64 (MuJoCo's), so
    :func:`make_reacher_env` adds ``DoubleToFloat``.

    Args:
        cfg: the Reacher config (its ``num_envs`` is the batch size).
        targets: None (Reacher-v5's random targets), ``[2]`` shared, or
            ``[num_envs, 2]`` one per sub-env.
        device: device of the output tensors; ``cfg.device`` by default.
    """

    def __init__(self, cfg: ReacherConfig, targets=None, device=None):
        if not isinstance(cfg, ReacherConfig):
            raise ValueError(f"cfg: must be a ReacherConfig, got {type(cfg).__name__}")
        n = cfg.num_envs
        targets = _check_targets(targets, n)  # before building anything
        super().__init__([ConfigurableReacher(**cfg.env_kwargs()) for _ in range(n)], OBS_DIM,
                         -np.ones(2), np.ones(2), device or cfg.device)
        self.cfg = cfg
        self._t = np.zeros(n, dtype=np.int64)
        if targets is not None:
            self.set_targets(targets)

    # ---------------------------------------------------------------- configuration
    def set_targets(self, targets) -> torch.Tensor:
        """Configure every sub-env (``[2]`` shared or ``[num_envs, 2]``); see :func:`set_targets`."""
        t = _check_targets(targets, self.num_envs)
        if t is None:
            raise ValueError("targets: must be [2] or [num_envs, 2], got None")
        for env, xy in zip(self.envs, t, strict=True):
            env.set_target(xy)
        return self.get_targets()

    def get_targets(self) -> torch.Tensor:
        """Realized targets ``[num_envs, 2]`` (float32, on the env's device)."""
        out = np.stack([env.target for env in self.envs])
        return torch.as_tensor(out, dtype=torch.float32, device=self.device)

    # ---------------------------------------------------------------- SubEnvBatch
    def _on_reset(self, idx) -> None:
        self._t[idx] = 0

    def _ends(self, term, trunc):
        # Reacher-v5 never terminates; its episode is cut at the time limit.
        self._t += 1
        truncated = (self._t >= self.cfg.max_episode_steps)[:, None]
        return np.zeros_like(truncated), truncated

    def _nonfinite_detail(self, bad: list[int]) -> str:
        return (f" (MuJoCo warnings so far: {self.mujoco_warnings()}; targets "
                f"{self.get_targets()[bad].tolist()})")

    def _seed_sub(self, env, seed: int) -> None:
        # Its noise stream at once, so that targets set next are reproducible.
        env.seed_config(seed)


def _check_targets(targets, n: int) -> np.ndarray | None:
    """None, or a finite ``[n, 2]`` float64 array from a ``[2]`` or ``[n, 2]`` input."""
    if targets is None:
        return None
    if isinstance(targets, torch.Tensor):
        targets = targets.detach().cpu().numpy()
    try:
        arr = np.array(targets, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"targets: must be numbers of shape [2] or [{n}, 2], got "
                         f"{targets!r}") from None
    if arr.shape == (2,):
        arr = np.broadcast_to(arr, (n, 2))
    if arr.shape != (n, 2):
        raise ValueError(f"targets: must have shape [2] or [{n}, 2], got {list(arr.shape)}")
    for i in range(n):
        check_xy(arr[i], f"targets[{i}]")
    return arr


def _batch_env(env) -> ReacherBatchEnv:
    base = env.base_env if isinstance(env, TransformedEnv) else env
    if not isinstance(base, ReacherBatchEnv):
        raise ValueError(f"env: must be built by make_reacher_env, got {type(env).__name__}")
    return base


def make_reacher_env(cfg: ReacherConfig | None = None, *, target=None, seed: int | None = None,
                     num_envs: int | None = None, device=None) -> TransformedEnv:
    """The configurable Reacher as a batched TorchRL env.

    Args:
        cfg: Reacher config; ``ReacherConfig()`` by default.
        target: None (Reacher-v5's random target at every reset), ``[2]``
            shared by all sub-envs, or ``[num_envs, 2]``, one per sub-env.
        seed: seeds sub-env i with ``seed + i`` (arm initial states and
            configuration noise); None leaves them unseeded.
        num_envs: overrides ``cfg.num_envs``.
        device: overrides ``cfg.device``.

    Returns:
        ``TransformedEnv(ReacherBatchEnv, Compose(DoubleToFloat(), StepCounter(),
        InitTracker(), RewardSum()))`` of batch size ``[num_envs]``; keys
        ``observation`` ``[10]``, ``action`` ``[2]``, ``reward``, ``done``,
        ``terminated``, ``truncated``, ``step_count``, ``is_init``, ``episode_reward``.
    """
    cfg = ReacherConfig() if cfg is None else cfg
    if not isinstance(cfg, ReacherConfig):
        raise ValueError(f"cfg: must be a ReacherConfig or None, got {type(cfg).__name__}")
    if num_envs is not None or device is not None:
        kw = dict(vars(cfg))
        if num_envs is not None:
            kw["num_envs"] = num_envs
        if device is not None:
            kw["device"] = str(device)
        cfg = ReacherConfig(**kw)  # validates the overrides
    check_seed(seed)
    target = _check_targets(target, cfg.num_envs)  # before building anything
    return wrap_batch(ReacherBatchEnv(cfg), seed,
                      None if target is None else lambda b: b.set_targets(target))


def set_targets(env, targets) -> torch.Tensor:
    """Change the target of every sub-env of ``env`` in place, without rebuilding it.

    Args:
        env: an env built by :func:`make_reacher_env` (or its ``ReacherBatchEnv``).
        targets: ``[2]`` (shared) or ``[num_envs, 2]``.

    Each target is clipped to the box and perturbed by ``config_noise``; it
    takes effect at each sub-env's next reset (an episode in progress keeps its
    target). A NaN, inf or wrongly shaped input raises ValueError before any
    sub-env changes.

    Returns:
        The realized targets ``[num_envs, 2]`` (float32).
    """
    return _batch_env(env).set_targets(targets)


def get_targets(env) -> torch.Tensor:
    """Realized targets ``[num_envs, 2]`` of an env built by :func:`make_reacher_env`."""
    return _batch_env(env).get_targets()
