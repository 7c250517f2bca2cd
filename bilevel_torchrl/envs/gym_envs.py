"""Any gymnasium env with flat Box spaces (the MuJoCo suite: Hopper-v5, HalfCheetah-v5, ...)
as a batched TorchRL env, for the inner learner.

``make_gym_env`` returns ``TransformedEnv(GymBatchEnv, DoubleToFloat, StepCounter,
InitTracker, RewardSum)``, the same keys as :func:`make_reacher_env`. ``GymBatchEnv``
steps its ``gymnasium.make`` sub-envs one after the other in this process (as
``ReacherBatchEnv`` does: ``batch.SubEnvBatch``, for the reasons measured in docs/envs.md). ``terminated`` is
the env's own (Hopper falls), ``truncated`` its time limit; TorchRL resets a finished
sub-env at the next step.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from torchrl.envs import TransformedEnv

from .batch import SubEnvBatch, check_seed, wrap_batch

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


class GymBatchEnv(SubEnvBatch):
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
        max_episode_steps = int(max_episode_steps or spec.max_episode_steps)
        envs = [gym.make(env_id, max_episode_steps=max_episode_steps, **kwargs)
                for _ in range(num_envs)]
        if space is not None:
            from .mujoco_env import ConfigurableMujocoEnv

            envs = [ConfigurableMujocoEnv(e, space) for e in envs]
        obs_space = _box(envs[0].observation_space, "observation", env_id)
        act_space = _box(envs[0].action_space, "action", env_id)
        super().__init__(envs, obs_space.shape[0], act_space.low, act_space.high, device)
        self.env_id = env_id
        self.max_episode_steps = max_episode_steps
        self.space = space

    def _name(self) -> str:
        return f"GymBatchEnv({self.env_id})"

    def _seed_sub(self, env, seed: int) -> None:
        env.action_space.seed(seed)
        if self.space is not None:
            env.seed_config(seed)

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


def make_gym_env(env_id: str, *, num_envs: int = 1, seed: int | None = None,
                 max_episode_steps: int | None = None, device="cpu", space=None,
                 config=None) -> TransformedEnv:
    """A gymnasium env as a batched TorchRL env with the keys of :func:`make_reacher_env`.

    Returns ``TransformedEnv(GymBatchEnv, Compose(DoubleToFloat(), StepCounter(),
    InitTracker(), RewardSum()))``; ``seed`` seeds sub-env i with ``seed + i``. With a
    ``space`` (``config_space.ConfigSpace``) the sub-envs are configurable
    (:func:`set_env_config`), from ``config`` (``[d]`` or ``[num_envs, d]``) on when given.
    """
    check_seed(seed)
    base = GymBatchEnv(env_id, num_envs=num_envs, max_episode_steps=max_episode_steps,
                       device=device, space=space)
    return wrap_batch(base, seed, None if config is None else lambda b: b.set_config(config))


def set_env_config(env, values) -> torch.Tensor:
    """Configure an env of :func:`make_gym_env` built with a space (see
    ``GymBatchEnv.set_config``); returns the realized configurations ``[num_envs, d]``."""
    base = env.base_env if isinstance(env, TransformedEnv) else env
    if not isinstance(base, GymBatchEnv):
        raise ValueError(f"env: must be built by make_gym_env, got {type(env).__name__}")
    return base.set_config(values)
