"""Any gymnasium env with flat Box spaces (the MuJoCo suite: Hopper-v5, HalfCheetah-v5, ...)
as a batched TorchRL env, for the inner learner.

``make_gym_env`` returns ``TransformedEnv(GymBatchEnv, DoubleToFloat, StepCounter,
InitTracker, RewardSum)``, the same keys as :func:`make_reacher_env`. ``GymBatchEnv``
steps its ``gymnasium.make`` sub-envs one after the other in this process (as
``ReacherBatchEnv`` does, for the reasons measured in docs/envs.md). ``terminated`` is
the env's own (Hopper falls), ``truncated`` its time limit; TorchRL resets a finished
sub-env at the next step.
"""

from __future__ import annotations

import gymnasium as gym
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

__all__ = ["GymBatchEnv", "check_env_id", "make_gym_env", "set_env_config"]


def check_env_id(env_id, name: str = "env.id") -> gym.envs.registration.EnvSpec:
    """The registry entry of ``env_id``, or ValueError naming ``name`` and the id.

    Looks the id up without building the env, so a typo stops a run before any work.
    """
    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"{name}: must be a gymnasium environment id such as 'Hopper-v5', "
                         f"got {env_id!r}")
    try:
        return gym.spec(env_id)
    except gym.error.Error as err:
        raise ValueError(f"{name}: {env_id!r} is not a registered gymnasium environment "
                         f"({type(err).__name__}: {err})") from None


def _box(space, what: str, env_id: str) -> gym.spaces.Box:
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"env.id: {env_id!r} has a {what} space {space}, the inner learner "
                         f"needs a flat Box")
    return space


class GymBatchEnv(EnvBase):
    """``num_envs`` copies of a gymnasium env as one TorchRL env of batch size ``[num_envs]``.

    Args:
        env_id: a gymnasium id with flat Box observation and action spaces.
        num_envs: sub-envs, stepped in this process one after the other.
        max_episode_steps: the time limit; None keeps the registered one.
        device: device of the output tensors.
        space: a ``config_space.ConfigSpace``: each sub-env is wrapped in a
            ``ConfigurableMujocoEnv`` over it, configured with :meth:`set_config` (effective at
            each sub-env's next reset) and read back with :meth:`get_config`.
        **kwargs: passed to ``gymnasium.make``.
    """

    def __init__(self, env_id: str, num_envs: int = 1, max_episode_steps: int | None = None,
                 device="cpu", space=None, **kwargs):
        spec = check_env_id(env_id)
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs: must be an int >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (isinstance(max_episode_steps, bool) or not
                                              isinstance(max_episode_steps, int) or
                                              max_episode_steps < 1):
            raise ValueError(f"env.max_episode_steps: must be an int >= 1 or None, got "
                             f"{max_episode_steps!r}")
        if max_episode_steps is None and spec.max_episode_steps is None:
            raise ValueError(f"env.max_episode_steps: {env_id!r} registers no time limit; "
                             f"set one")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.env_id = env_id
        self.num_envs = num_envs
        self.max_episode_steps = int(max_episode_steps or spec.max_episode_steps)
        self.envs = [gym.make(env_id, max_episode_steps=self.max_episode_steps, **kwargs)
                     for _ in range(num_envs)]
        self.space = space
        if space is not None:
            from .config_space import ConfigurableMujocoEnv

            self.envs = [ConfigurableMujocoEnv(e, space) for e in self.envs]
        obs_space = _box(self.envs[0].observation_space, "observation", env_id)
        act_space = _box(self.envs[0].action_space, "action", env_id)
        self.obs_dim = obs_space.shape[0]
        self._obs = np.zeros((num_envs, self.obs_dim), dtype=np.float64)
        self._pending_seeds: list[int] | None = None
        n = num_envs
        self.observation_spec = Composite(
            observation=Unbounded((n, self.obs_dim), dtype=torch.float64, device=self.device),
            shape=(n,), device=self.device)
        low = torch.as_tensor(act_space.low, dtype=torch.float32).expand(n, -1)
        high = torch.as_tensor(act_space.high, dtype=torch.float32).expand(n, -1)
        self.action_spec = Bounded(low.clone(), high.clone(), (n, act_space.shape[0]),
                                   dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded((n, 1), dtype=torch.float64, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, (n, 1), dtype=torch.bool, device=self.device),
            shape=(n,), device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        idx = range(self.num_envs) if mask is None else \
            np.flatnonzero(mask.reshape(self.num_envs).cpu().numpy())
        seeds = self._pending_seeds
        self._obs = self._obs.copy()  # the last step returned a view of it
        for i in idx:
            seed = None if seeds is None else seeds[i]
            self._obs[i] = self.envs[i].reset(seed=seed)[0]
            if seeds is not None:
                seeds[i] = None
        if seeds is not None and all(s is None for s in seeds):
            self._pending_seeds = None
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
            raise NonFiniteError(f"GymBatchEnv({self.env_id}): non-finite observation or "
                                 f"reward in sub-env(s) {bad}")
        self._obs = obs
        term_t, trunc_t = torch.from_numpy(term), torch.from_numpy(trunc & ~term)
        return TensorDict(
            {"observation": torch.from_numpy(obs), "reward": torch.from_numpy(reward),
             "done": term_t | trunc_t, "terminated": term_t, "truncated": trunc_t},
            batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        # Sub-env i: seed + i at its next reset (its state stream) and now for its action
        # space (and its configuration noise); later resets continue that stream, so a
        # seeded run is reproducible.
        if seed is None:
            self._pending_seeds = None
            return
        self._pending_seeds = [int(seed) + i for i in range(self.num_envs)]
        for env, s in zip(self.envs, self._pending_seeds, strict=True):
            env.action_space.seed(s)
            if self.space is not None:
                env.seed_config(s)

    # ------------------------------------------------------------ configuration
    def _need_space(self, what: str):
        if self.space is None:
            raise ValueError(f"{what}: GymBatchEnv({self.env_id}) was built without a "
                             f"configuration space (space=None)")

    def set_config(self, values) -> torch.Tensor:
        """Configure every sub-env from its next reset on: ``values`` ``[d]`` (shared) or
        ``[num_envs, d]``; clipped to the space's bounds, then its realization noise. Every
        row is checked before any sub-env changes. Returns the realized ``[num_envs, d]``."""
        self._need_space("set_config")
        d, n = self.space.dim, self.num_envs
        arr = np.asarray(values.detach().cpu().numpy() if isinstance(values, torch.Tensor)
                         else values, dtype=np.float64)
        if arr.shape == (d,):
            arr = np.broadcast_to(arr, (n, d))
        if arr.shape != (n, d):
            raise ValueError(f"config: must have shape [{d}] or [{n}, {d}] "
                             f"{list(self.space.names)}, got {list(arr.shape)}")
        rows = [self.space.check(arr[i], f"config[{i}]") for i in range(n)]
        real = [env.set_config(r) for env, r in zip(self.envs, rows, strict=True)]
        return torch.as_tensor(np.stack(real), dtype=torch.float32)

    def get_config(self) -> torch.Tensor:
        """The configuration in effect in each sub-env, read from MuJoCo, ``[num_envs, d]``."""
        self._need_space("get_config")
        return torch.as_tensor(np.stack([env.config for env in self.envs]), dtype=torch.float32)

    def close(self, *, raise_if_closed: bool = True):
        for env in getattr(self, "envs", []):
            env.close()
        super().close(raise_if_closed=raise_if_closed)


def make_gym_env(env_id: str, *, num_envs: int = 1, seed: int | None = None,
                 max_episode_steps: int | None = None, device="cpu", space=None,
                 config=None) -> TransformedEnv:
    """A gymnasium env as a batched TorchRL env with the keys of :func:`make_reacher_env`.

    Returns ``TransformedEnv(GymBatchEnv, Compose(DoubleToFloat(), StepCounter(),
    InitTracker(), RewardSum()))``; ``seed`` seeds sub-env i with ``seed + i``. With a
    ``space`` (``config_space.ConfigSpace``) the sub-envs are configurable
    (:func:`set_env_config`), from ``config`` (``[d]`` or ``[num_envs, d]``) on when given.
    """
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ValueError(f"seed: must be an int or None, got {seed!r}")
    base = GymBatchEnv(env_id, num_envs=num_envs, max_episode_steps=max_episode_steps,
                       device=device, space=space)
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(), InitTracker(),
                                       RewardSum()))
    if seed is not None:
        env.set_seed(seed)
    if config is not None:  # after seeding: the realization noise is then reproducible
        base.set_config(config)
    return env


def set_env_config(env, values) -> torch.Tensor:
    """Configure an env of :func:`make_gym_env` built with a space (see
    ``GymBatchEnv.set_config``); returns the realized configurations ``[num_envs, d]``."""
    base = env.base_env if isinstance(env, TransformedEnv) else env
    if not isinstance(base, GymBatchEnv):
        raise ValueError(f"env: must be built by make_gym_env, got {type(env).__name__}")
    return base.set_config(values)
