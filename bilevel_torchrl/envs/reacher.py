"""ConfigurableReacher: gymnasium's MuJoCo Reacher-v5 whose target is a configuration.

In Reacher-v5 the target is re-sampled at every reset. Here it is the
configuration of seed 000's upper level: it is set (or shifted) by the
configurator, clipped to the box [-bounds, bounds]^2, optionally perturbed by
Gaussian noise on the realized target (``config_noise``, a std in metres; not
seed 000's delta_c, which is a total-variation bound between the ideal and the
real kernel), and it persists across resets until it is changed.
The arm's initial state is still Reacher's random one (the seed's mu0).

The sparse variant is the sparse Reacher of seed 001 (HuRL): reward 0 when the
fingertip is within ``success_radius`` of the target, -1 otherwise.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from gymnasium import utils
from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv

from .config import TARGET_JOINT_LIMIT, _real

__all__ = ["ConfigurableReacher", "check_xy", "sparse_reacher_heuristic"]


def check_xy(value, name: str) -> np.ndarray:
    """``value`` as a finite float64 array of shape ``(2,)``, or ValueError naming it."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a pair of numbers (x, y), got {value!r}") from None
    if arr.shape != (2,):
        raise ValueError(f"{name}: must have shape (2,), got shape {arr.shape}: {value!r}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: must be finite, got {arr.tolist()}")
    return arr


class ConfigurableReacher(ReacherEnv):
    """Reacher-v5 with a persistent, configurable target.

    Args:
        target: the initial target ``(x, y)``; None keeps Reacher-v5's random
            target, re-sampled at every reset, until :meth:`set_target` is called.
        bounds: the target is clipped to [-bounds, bounds]^2 (at most 0.27, the
            range of the target's slide joints in ``reacher.xml``).
        sparse: reward 0 within ``success_radius`` of the target, -1 otherwise.
        success_radius: distance (m) that counts as success.
        config_noise: std (m) of the Gaussian noise added to the clipped target
            (noise on the realized target, not seed 000's TV bound delta_c). The
            noisy target is clipped to the joint range [-0.27, 0.27]^2 so that
            MuJoCo's target body sits exactly at it.
        reward_dist_weight, reward_control_weight: Reacher-v5's reward weights.
        seed: seeds the configuration noise at once (so that ``target`` is
            realized reproducibly); ``reset(seed=...)`` re-seeds it as well.
        **kwargs: passed to Reacher-v5 (``xml_file``, ``frame_skip``, ``render_mode``...).

    A new target takes effect at the next :meth:`reset`. Use the registered ids
    (``bilevel_torchrl/ConfigurableReacher-v0`` and
    ``bilevel_torchrl/SparseConfigurableReacher-v0``) through ``gymnasium.make``
    to get Reacher-v5's 50-step time limit.

    ``info`` of every step holds ``reward_dist``, ``reward_ctrl`` (as in
    Reacher-v5), ``distance`` (fingertip-target, m) and ``is_success``; ``info``
    of a reset holds ``target_requested`` (as last asked for), ``target_ideal``
    (clipped to the box) and ``target`` (realized, where MuJoCo's body is).
    """

    def __init__(self, target=None, bounds: float = 0.25, sparse: bool = False,
                 success_radius: float = 0.01, config_noise: float = 0.0,
                 reward_dist_weight: float = 1.0, reward_control_weight: float = 1.0,
                 seed: int | None = None, **kwargs):
        o = "ConfigurableReacher"
        bounds = _real(o, "bounds", bounds, low=0.0, low_open=True, high=TARGET_JOINT_LIMIT)
        success_radius = _real(o, "success_radius", success_radius, low=0.0, low_open=True)
        config_noise = _real(o, "config_noise", config_noise, low=0.0)
        reward_dist_weight = _real(o, "reward_dist_weight", reward_dist_weight)
        reward_control_weight = _real(o, "reward_control_weight", reward_control_weight)
        if not isinstance(sparse, bool):
            raise ValueError(f"{o}.sparse: must be a bool, got {sparse!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"{o}.seed: must be an int or None, got {seed!r}")
        target = None if target is None else check_xy(target, "target")
        super().__init__(reward_dist_weight=reward_dist_weight,
                         reward_control_weight=reward_control_weight, **kwargs)
        # Reacher-v5 records its own positional arguments for pickling; record
        # ours instead, so that copies (vector envs, subprocesses) are identical.
        utils.EzPickle.__init__(self, target=None if target is None else target.tolist(),
                                bounds=bounds, sparse=sparse, success_radius=success_radius,
                                config_noise=config_noise,
                                reward_dist_weight=reward_dist_weight,
                                reward_control_weight=reward_control_weight, seed=seed,
                                **kwargs)
        self.bounds = bounds
        self.sparse = sparse
        self.success_radius = success_radius
        self.config_noise = config_noise
        # Body ids, so that a step reads positions without name look-ups.
        self._fingertip_id = self.model.body("fingertip").id
        self._target_id = self.model.body("target").id
        self._requested: np.ndarray | None = None
        self._ideal: np.ndarray | None = None
        self._realized: np.ndarray | None = None
        # Separate stream for the configuration noise, so that it does not shift
        # the arm's initial-state stream; see seed_config.
        self._config_rng = np.random.default_rng()
        if seed is not None:
            self.seed_config(seed)
        if target is not None:
            self.set_target(target)

    # ------------------------------------------------------------------ configuration
    @property
    def target(self) -> np.ndarray:
        """The realized target: configured one, else the current (random) MuJoCo target."""
        if self._realized is not None:
            return self._realized.copy()
        return self.data.qpos[2:4].copy()

    def set_target(self, xy) -> np.ndarray | None:
        """Configure the target; it takes effect at the next reset.

        ``xy`` is clipped to the box, then perturbed by ``config_noise``. Returns
        the realized target ``(2,)``. ``None`` goes back to Reacher-v5's random
        target (and returns None). A NaN, inf or wrongly shaped ``xy`` raises
        ValueError and leaves the env as it was.
        """
        if xy is None:
            self._requested = self._ideal = self._realized = None
            return None
        req = check_xy(xy, "target")
        ideal = np.clip(req, -self.bounds, self.bounds)
        real = ideal
        if self.config_noise > 0:
            real = ideal + self._config_rng.normal(0.0, self.config_noise, size=2)
            real = np.clip(real, -TARGET_JOINT_LIMIT, TARGET_JOINT_LIMIT)
        self._requested, self._ideal, self._realized = req, ideal, real
        return real.copy()

    def shift_target(self, dxy) -> np.ndarray:
        """Move the target by ``dxy`` from the realized one; same rules as :meth:`set_target`.

        The shift starts from the realized target because that is the upper
        level's state (the configurator observes where the target really is).
        """
        d = check_xy(dxy, "shift")
        return self.set_target(self.target + d)

    def seed_config(self, seed: int) -> None:
        """Seed the configuration-noise stream (``reset(seed=...)`` also re-seeds it).

        The two use different streams of the same seed, so the noise drawn after
        a seeded reset does not repeat the noise drawn before it.
        """
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"seed: must be an int, got {seed!r}")
        self._config_rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))

    # ------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._config_rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        return super().reset(seed=seed, options=options)

    def reset_model(self):
        if self._realized is None:
            # Reacher-v5's own reset, random target included (same random stream).
            return super().reset_model()
        qpos = self.np_random.uniform(low=-0.1, high=0.1, size=self.model.nq) + self.init_qpos
        # The target joints' ref equals the body's rest position, so qpos is
        # the target's world (x, y).
        qpos[-2:] = self._realized
        self.goal = self._realized.copy()
        qvel = self.init_qvel + self.np_random.uniform(low=-0.005, high=0.005,
                                                      size=self.model.nv)
        qvel[-2:] = 0
        self.set_state(qpos, qvel)
        return self._get_obs()

    def _get_reset_info(self) -> dict:
        real = self.target
        return {
            "target_requested": real if self._requested is None else self._requested.copy(),
            "target_ideal": real if self._ideal is None else self._ideal.copy(),
            "target": real,
        }

    def step(self, action):
        self.do_simulation(action, self.frame_skip)
        xpos = self.data.xpos
        vec = xpos[self._fingertip_id] - xpos[self._target_id]
        dist = math.sqrt(vec[0] * vec[0] + vec[1] * vec[1] + vec[2] * vec[2])
        reward_dist = -dist * self._reward_dist_weight
        # In the action's own dtype, as Reacher-v5 computes it (float32 actions
        # give a float32 cost), so that both envs return identical rewards.
        reward_ctrl = float(-np.square(action).sum() * self._reward_control_weight)
        success = dist <= self.success_radius
        if self.sparse:
            reward = 0.0 if success else -1.0
        else:
            reward = reward_dist + reward_ctrl
        obs = self._obs_from(vec)
        info = {"reward_dist": reward_dist, "reward_ctrl": reward_ctrl, "distance": dist,
                "is_success": success}
        if self.render_mode == "human":
            self.render()
        return obs, reward, False, False, info

    def _get_obs(self):
        xpos = self.data.xpos
        return self._obs_from(xpos[self._fingertip_id] - xpos[self._target_id])

    def _obs_from(self, vec: np.ndarray) -> np.ndarray:
        # Same layout as Reacher-v5: cos q, sin q, target xy, joint velocities,
        # fingertip - target (x, y).
        qpos, qvel = self.data.qpos, self.data.qvel
        obs = np.empty(10, dtype=np.float64)
        obs[0:2] = np.cos(qpos[:2])
        obs[2:4] = np.sin(qpos[:2])
        obs[4:6] = qpos[2:4]
        obs[6:8] = qvel[:2]
        obs[8:10] = vec[:2]
        return obs


def sparse_reacher_heuristic(obs: torch.Tensor, gamma: float | None = None,
                             success_radius: float = 0.01, scale: float = 100.0) -> torch.Tensor:
    """The distance heuristic of seed 001's sparse Reacher, batched.

    h(s) = r(s) - scale * ||e(s) - g(s)||, with r(s) = 0 if ||e(s) - g(s)|| <=
    success_radius else -1 (the sparse reward) and scale = 100 (seed 001; the
    HuRL code writes it as reward_dist / 0.01). e(s) - g(s), the fingertip minus
    the target, is read from ``obs[..., 8:10]`` of Reacher-v5 observations.

    Args:
        obs: Reacher-v5 observations ``[..., 10]``.
        gamma: None gives the seed's form exactly. With a discount gamma, h is
            clamped from below at -1 / (1 - gamma), the lowest value any policy
            can have in the sparse MDP: the clamp only moves h towards V*.
        success_radius: the sparse reward's radius.
        scale: the weight of the distance (100 in seed 001).

    Returns:
        h of shape ``[...]``, in the dtype of ``obs``.
    """
    if not isinstance(obs, torch.Tensor):
        raise ValueError(f"obs: must be a torch.Tensor, got {type(obs).__name__}")
    if obs.ndim < 1 or obs.shape[-1] != 10:
        raise ValueError(f"obs: must have shape [..., 10] (Reacher-v5), got {list(obs.shape)}")
    o = "sparse_reacher_heuristic"
    if gamma is not None:
        gamma = _real(o, "gamma", gamma, low=0.0, high=1.0, high_open=True)
    success_radius = _real(o, "success_radius", success_radius, low=0.0, low_open=True)
    scale = _real(o, "scale", scale, low=0.0)
    if not torch.is_floating_point(obs):
        obs = obs.to(torch.get_default_dtype())
    dist = torch.linalg.vector_norm(obs[..., 8:10], dim=-1)
    reward = (dist <= success_radius).to(obs.dtype) - 1.0
    h = reward - scale * dist
    if gamma is not None:
        h = h.clamp_min(-1.0 / (1.0 - gamma))
    return h
