"""A wrapper that makes any gymnasium MuJoCo env configurable through a
:class:`~.config_space.ConfigSpace`: :class:`ConfigurableMujocoEnv`."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

from .config_space import ConfigSpace
from .params import _finite

#: Reacher-v5's reset noise (qpos uniform +-0.1, qvel uniform +-0.005): with it,
#: ConfigurableMujocoEnv draws a held reset exactly as ConfigurableReacher does.
REACHER_RESET_NOISE = (0.1, 0.005)


class ConfigurableMujocoEnv(gym.Wrapper):
    """A gymnasium MuJoCo env configurable through a :class:`ConfigSpace`.

    Args:
        env: a gymnasium MuJoCo env (``gymnasium.make("Hopper-v5")``...).
        space: the configuration space; its names are checked against the model now.
        config: the initial configuration; None keeps the model's own (nominal) values
            and the env's own reset, until :meth:`set_config` is called.
        reset_noise: ``(qpos_noise, qvel_noise)`` for a space with ``joint_qpos``
            parameters: a configured reset draws ``qpos = init_qpos + U(-qpos_noise,
            qpos_noise)``, ``qvel = init_qvel + U(-qvel_noise, qvel_noise)`` from the env's
            own generator, then holds the configured joints. None runs the env's own
            ``reset_model`` and overwrites the held joints after it. Reacher-v5's own reset
            also samples a random goal, so :data:`REACHER_RESET_NOISE` is needed for the
            random draws of :class:`ConfigurableReacher`.
        seed: seeds the realization-noise generator (``reset(seed=...)`` re-seeds it too),
            kept apart from the env's own generator.

    A configuration set by :meth:`set_config` takes effect at the next :meth:`reset`
    (the episode in progress keeps its dynamics) and persists until it is changed. The
    reset's ``info`` holds ``config_requested``, ``config_ideal`` (clipped) and
    ``config`` (realized, read back from MuJoCo). The env's observation is the env's own
    ``_get_obs()`` after a held reset, so wrappers that transform observations belong
    outside this one.
    """

    def __init__(self, env: gym.Env, space: ConfigSpace, config=None, *,
                 reset_noise: tuple[float, float] | None = None, seed: int | None = None):
        if not isinstance(space, ConfigSpace):
            raise ValueError(f"space: must be a ConfigSpace, got {type(space).__name__}")
        if not isinstance(env, gym.Env) or not isinstance(
                getattr(env.unwrapped, "model", None), mujoco.MjModel):
            raise ValueError(f"env: must be a gymnasium MuJoCo env, got {env!r}")
        if reset_noise is not None:
            try:
                a, b = reset_noise
            except (TypeError, ValueError):
                raise ValueError(f"reset_noise: must be a pair (qpos_noise, qvel_noise) or "
                                 f"None, got {reset_noise!r}") from None
            reset_noise = (_finite("reset_noise[0]", a), _finite("reset_noise[1]", b))
            if min(reset_noise) < 0:
                raise ValueError(f"reset_noise: must be >= 0, got {reset_noise}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"seed: must be an int or None, got {seed!r}")
        super().__init__(env)
        self.space = space
        self.reset_noise = reset_noise
        self._ids = space.resolve(env.unwrapped.model)
        self.nominal = space.read(env)
        self._requested: np.ndarray | None = None
        self._ideal: np.ndarray | None = None
        self._realized: np.ndarray | None = None
        self._rng = np.random.default_rng()
        if seed is not None:
            self.seed_config(seed)
        if config is not None:
            self.set_config(config)

    @property
    def config(self) -> np.ndarray:
        """The configuration in effect, read from the MuJoCo model (and data)."""
        return self.space.read(self.env)

    @property
    def pending_config(self) -> np.ndarray | None:
        """The realized configuration the next reset applies; None for the nominal one."""
        return None if self._realized is None else self._realized.copy()

    def set_config(self, values) -> np.ndarray | None:
        """Configure the env from the next reset on: clipped, then noisy; returns the
        realized values. None goes back to the nominal model and the env's own reset.
        A bad ``values`` raises ValueError and changes nothing."""
        if values is None:
            self._requested = self._ideal = self._realized = None
            return None
        req = self.space.check(values)
        ideal, real = self.space.realize(req, self._rng)
        self._requested, self._ideal, self._realized = req, ideal, real
        return real.copy()

    def seed_config(self, seed: int) -> None:
        """Seed the realization-noise generator."""
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ValueError(f"seed: must be an int, got {seed!r}")
        self._rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
        u = self.env.unwrapped
        values = self.nominal if self._realized is None else self._realized
        self.space._write_model(u.model, self._ids, values)
        if self._realized is None or not self.space.has_state:
            obs, info = self.env.reset(seed=seed, options=options)
        else:
            obs, info = self._held_reset(u, seed, options)
        real = self.config
        info = dict(info)
        info["config_requested"] = real if self._requested is None else self._requested.copy()
        info["config_ideal"] = real if self._ideal is None else self._ideal.copy()
        info["config"] = real
        return obs, info

    def _held_reset(self, u, seed, options):
        own = vars(u).get("reset_model")
        original = u.reset_model
        values = self._realized

        def held_reset_model():
            if self.reset_noise is None:
                original()
                qpos, qvel = u.data.qpos.copy(), u.data.qvel.copy()
            else:
                a, b = self.reset_noise
                qpos = u.np_random.uniform(low=-a, high=a, size=u.model.nq) + u.init_qpos
                qvel = u.init_qvel + u.np_random.uniform(low=-b, high=b, size=u.model.nv)
            self.space._write_state(qpos, qvel, self._ids, values)
            u.set_state(qpos, qvel)
            return u._get_obs()

        u.reset_model = held_reset_model
        try:
            return self.env.reset(seed=seed, options=options)
        finally:
            if own is None:
                del u.reset_model
            else:
                u.reset_model = own
