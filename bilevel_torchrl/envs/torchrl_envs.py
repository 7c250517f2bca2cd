"""TorchRL factories over :class:`ConfigurableReacher`.

``make_reacher_env`` returns ``TransformedEnv(ReacherBatchEnv, DoubleToFloat,
StepCounter, InitTracker, RewardSum)``. ``ReacherBatchEnv`` steps its gymnasium
sub-envs one after the other in this process and writes their outputs into one
batch. On a 2-core CPU this was faster than the alternatives measured (see
docs/envs.md): a ``GymWrapper`` over a gymnasium ``SyncVectorEnv`` spends more
time merging info dicts and converting outputs, and subprocess batches
(``ParallelEnv``, ``AsyncVectorEnv``) pay inter-process latency on every step.

The target of every sub-env can be changed in place with :func:`set_targets`:
the collector that steps the env keeps running across configurations, and each
sub-env picks its new target up at its next reset.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import (
    Compose,
    DoubleToFloat,
    EnvBase,
    InitTracker,
    RewardSum,
    StepCounter,
    TransformedEnv,
)

from ..guards import NonFiniteError
from .config import ReacherConfig
from .reacher import ConfigurableReacher, check_xy

__all__ = ["ReacherBatchEnv", "get_targets", "make_reacher_env", "set_targets"]

OBS_DIM = 10


class ReacherBatchEnv(EnvBase):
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
        super().__init__(device=device or cfg.device, batch_size=torch.Size([n]))
        self.cfg = cfg
        self.num_envs = n
        self.envs = [ConfigurableReacher(**cfg.env_kwargs()) for _ in range(n)]
        self._t = np.zeros(n, dtype=np.int64)
        self._pending_seeds: list[int] | None = None
        self._obs = np.zeros((n, OBS_DIM), dtype=np.float64)
        if targets is not None:
            self.set_targets(targets)

        self.observation_spec = Composite(
            observation=Unbounded((n, OBS_DIM), dtype=torch.float64, device=self.device),
            shape=(n,), device=self.device)
        self.action_spec = Bounded(-1.0, 1.0, (n, 2), dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded((n, 1), dtype=torch.float64, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            shape=(n,), device=self.device)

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

    def mujoco_warnings(self) -> int:
        """MuJoCo's instability warnings (bad accelerations, contact or constraint overflow,
        ...) counted over all sub-envs since they were built."""
        return int(sum(int(env.unwrapped.data.warning[i].number)
                       for env in self.envs for i in range(len(env.unwrapped.data.warning))))

    # ---------------------------------------------------------------------- EnvBase
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            idx = range(self.num_envs)
        else:
            idx = np.flatnonzero(mask.reshape(self.num_envs).cpu().numpy())
        seeds = self._pending_seeds
        # The last step returned a view of self._obs: write into a copy.
        self._obs = self._obs.copy()
        for i in idx:
            seed = None if seeds is None else seeds[i]
            self._obs[i] = self.envs[i].reset(seed=seed)[0]
            self._t[i] = 0
        if seeds is not None and mask is None:
            self._pending_seeds = None
        elif seeds is not None:
            # Seeds not used by this partial reset wait for the sub-env's next reset.
            for i in idx:
                seeds[i] = None
            if all(s is None for s in seeds):
                self._pending_seeds = None
        false = torch.zeros(self.num_envs, 1, dtype=torch.bool)
        return TensorDict(
            {"observation": torch.from_numpy(self._obs), "done": false,
             "terminated": false.clone(), "truncated": false.clone()},
            batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get("action").detach().cpu().numpy()
        n = self.num_envs
        obs = np.empty((n, OBS_DIM), dtype=np.float64)
        reward = np.empty((n, 1), dtype=np.float64)
        for i, env in enumerate(self.envs):
            o, r, _, _, _ = env.step(actions[i])
            obs[i] = o
            reward[i, 0] = r
        if not (np.isfinite(obs).all() and np.isfinite(reward).all()):
            bad = [i for i in range(n) if not (np.isfinite(obs[i]).all() and np.isfinite(reward[i]).all())]
            raise NonFiniteError(
                f"ReacherBatchEnv: non-finite observation or reward in sub-env(s) {bad} "
                f"(MuJoCo warnings so far: {self.mujoco_warnings()}; targets "
                f"{self.get_targets()[bad].tolist()})")
        self._obs = obs
        self._t += 1
        truncated = torch.from_numpy(self._t >= self.cfg.max_episode_steps).unsqueeze(-1)
        return TensorDict(
            {"observation": torch.from_numpy(obs), "reward": torch.from_numpy(reward),
             "done": truncated.clone(), "terminated": torch.zeros_like(truncated),
             "truncated": truncated},
            batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        # Sub-env i gets seed + i (as a SerialEnv would seed it): its noise
        # stream at once, so that targets set next are reproducible, and its
        # arm's stream at its next reset.
        if seed is None:
            self._pending_seeds = None
            return
        self._pending_seeds = [int(seed) + i for i in range(self.num_envs)]
        for env, s in zip(self.envs, self._pending_seeds, strict=True):
            env.seed_config(s)

    def close(self, *, raise_if_closed: bool = True):
        for env in getattr(self, "envs", []):
            env.close()
        super().close(raise_if_closed=raise_if_closed)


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
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ValueError(f"seed: must be an int or None, got {seed!r}")
    target = _check_targets(target, cfg.num_envs)  # before building anything
    base = ReacherBatchEnv(cfg)
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(), InitTracker(),
                                       RewardSum()))
    if seed is not None:
        env.set_seed(seed)
    if target is not None:  # after seeding: the configuration noise is then reproducible
        base.set_targets(target)
    return env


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
