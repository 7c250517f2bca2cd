"""Gymnasium sub-envs stepped one after another in this process, as one batched TorchRL env.

The one loop behind :class:`ReacherBatchEnv` and :class:`GymBatchEnv`: a partial reset of
the sub-envs that finished, a step that writes every sub-env's output into one batch and
stops on a non-finite observation or reward, seeding of sub-env i with ``seed + i``. On a
2-core CPU this was faster than the alternatives measured (docs/envs.md): a ``GymWrapper``
over a gymnasium ``SyncVectorEnv`` spends more time merging info dicts and converting
outputs, and subprocess batches (``ParallelEnv``, ``AsyncVectorEnv``) pay inter-process
latency on every step.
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


class SubEnvBatch(EnvBase):
    """``envs`` (gymnasium envs with flat Box spaces) as one TorchRL env of batch size
    ``[len(envs)]``. Outputs are float64 (MuJoCo's): :func:`wrap_batch` adds
    ``DoubleToFloat``. Subclasses set the episode ends (:meth:`_ends`), what a non-finite
    output names (:meth:`_nonfinite_detail`) and what a seed also seeds (:meth:`_seed_sub`).
    """

    def __init__(self, envs: list, obs_dim: int, act_low, act_high, device):
        n = len(envs)
        super().__init__(device=device, batch_size=torch.Size([n]))
        self.envs = envs
        self.num_envs = n
        self.obs_dim = obs_dim
        self._obs = np.zeros((n, obs_dim), dtype=np.float64)
        self._pending_seeds: list[int | None] | None = None
        act_low = torch.as_tensor(act_low, dtype=torch.float32).expand(n, -1).clone()
        act_high = torch.as_tensor(act_high, dtype=torch.float32).expand(n, -1).clone()
        self.observation_spec = Composite(
            observation=Unbounded((n, obs_dim), dtype=torch.float64, device=self.device),
            shape=(n,), device=self.device)
        self.action_spec = Bounded(act_low, act_high, (n, act_low.shape[-1]),
                                   dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded((n, 1), dtype=torch.float64, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            shape=(n,), device=self.device)

    def mujoco_warnings(self) -> int:
        """MuJoCo's instability warnings (bad accelerations, contact or constraint overflow,
        ...) counted over all sub-envs since they were built (0 for a non-MuJoCo env)."""
        total = 0
        for env in self.envs:
            data = getattr(env.unwrapped, "data", None)
            for w in getattr(data, "warning", ()):
                total += int(w.number)
        return total

    # ------------------------------------------------------------------ hooks
    def _on_reset(self, idx) -> None:
        """Sub-envs ``idx`` were reset."""

    def _ends(self, term: np.ndarray, trunc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``terminated`` and ``truncated`` ``[n, 1]`` from the sub-envs' own flags."""
        return term, trunc & ~term

    def _nonfinite_detail(self, bad: list[int]) -> str:
        return ""

    def _seed_sub(self, env, seed: int) -> None:
        """Seed what sub-env ``env`` draws before its next reset (its noise streams)."""

    # ---------------------------------------------------------------- EnvBase
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        idx = range(self.num_envs) if mask is None else \
            np.flatnonzero(mask.reshape(self.num_envs).cpu().numpy())
        seeds = self._pending_seeds
        self._obs = self._obs.copy()  # the last step returned a view of it
        for i in idx:
            seed = None if seeds is None else seeds[i]
            self._obs[i] = self.envs[i].reset(seed=seed)[0]
            if seeds is not None:  # a seed not used by a partial reset waits for its sub-env
                seeds[i] = None
        if seeds is not None and all(s is None for s in seeds):
            self._pending_seeds = None
        self._on_reset(idx)
        false = torch.zeros(self.num_envs, 1, dtype=torch.bool)
        return TensorDict(
            {"observation": torch.from_numpy(self._obs), "done": false,
             "terminated": false.clone(), "truncated": false.clone()},
            batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get("action").detach().cpu().numpy()
        n = self.num_envs
        obs = np.empty((n, self.obs_dim), dtype=np.float64)
        reward = np.empty((n, 1), dtype=np.float64)
        term = np.zeros((n, 1), dtype=bool)
        trunc = np.zeros((n, 1), dtype=bool)
        for i, env in enumerate(self.envs):
            o, r, te, tr, _ = env.step(actions[i])
            obs[i], reward[i, 0], term[i, 0], trunc[i, 0] = o, r, te, tr
        if not (np.isfinite(obs).all() and np.isfinite(reward).all()):
            bad = [i for i in range(n)
                   if not (np.isfinite(obs[i]).all() and np.isfinite(reward[i]).all())]
            raise NonFiniteError(f"{self._name()}: non-finite observation or reward in "
                                 f"sub-env(s) {bad}{self._nonfinite_detail(bad)}")
        self._obs = obs
        term, trunc = self._ends(term, trunc)
        term_t, trunc_t = torch.from_numpy(term), torch.from_numpy(trunc)
        return TensorDict(
            {"observation": torch.from_numpy(obs), "reward": torch.from_numpy(reward),
             "done": term_t | trunc_t, "terminated": term_t, "truncated": trunc_t},
            batch_size=self.batch_size, device=self.device)

    def _name(self) -> str:
        return type(self).__name__

    def _set_seed(self, seed: int | None) -> None:
        # Sub-env i: seed + i at its next reset (its state stream) and now for what it draws
        # before (configuration noise, the action space); later resets continue that
        # stream, so a seeded run is reproducible.
        if seed is None:
            self._pending_seeds = None
            return
        self._pending_seeds = [int(seed) + i for i in range(self.num_envs)]
        for env, s in zip(self.envs, self._pending_seeds, strict=True):
            self._seed_sub(env, s)

    def close(self, *, raise_if_closed: bool = True):
        for env in getattr(self, "envs", []):
            env.close()
        super().close(raise_if_closed=raise_if_closed)


def check_seed(seed) -> None:
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ValueError(f"seed: must be an int or None, got {seed!r}")


def wrap_batch(base: SubEnvBatch, seed: int | None, configure=None) -> TransformedEnv:
    """``TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(), InitTracker(),
    RewardSum()))``, seeded with ``seed`` (sub-env i: ``seed + i``), then ``configure(base)``
    when given: after seeding, so that the configuration noise is reproducible."""
    check_seed(seed)
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(), InitTracker(),
                                       RewardSum()))
    if seed is not None:
        env.set_seed(seed)
    if configure is not None:
        configure(base)
    return env
