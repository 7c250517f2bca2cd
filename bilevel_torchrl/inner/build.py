"""The builders of the SAC inner learner on this project's envs: the only inner module that
knows the lower level's envs (ConfigurableReacher, gymnasium MuJoCo envs, configuration
spaces). :func:`sac_from_env_config` is the one builder that scripts/train_sac.py and the
lane groups of a bi-level run both use."""

from __future__ import annotations

import dataclasses

from torchrl.envs import EnvBase

from ..device import resolve_device
from ..envs import (
    ReacherConfig,
    check_env_id,
    make_gym_env,
    make_reacher_env,
    make_space,
    set_env_config,
    set_targets,
)
from . import hurl as hurl_mod
from .config import SACConfig
from .sac import EnvFactory, SACLearner


def reacher_env_factory(reacher_cfg=None, *, target=None) -> EnvFactory:
    """``make_env(num_envs, seed)`` over ``bilevel_torchrl.envs.make_reacher_env``."""

    def make_env(num_envs: int, seed: int) -> EnvBase:
        return make_reacher_env(reacher_cfg, target=target, seed=seed, num_envs=num_envs)

    return make_env


def sac_for_reacher(cfg: SACConfig, reacher_cfg=None, *, target=None,
                    heuristic: hurl_mod.Heuristic | None = None) -> SACLearner:
    """A learner on ConfigurableReacher (``bilevel_torchrl.envs``), ``target`` None = random."""
    rc = ReacherConfig() if reacher_cfg is None else reacher_cfg
    # Env outputs on the learner's device, so rollouts need no copies of their own.
    rc = dataclasses.replace(rc, device=str(resolve_device(cfg.device)))
    return SACLearner(cfg, reacher_env_factory(rc, target=target), set_targets=set_targets,
                      max_episode_steps=rc.max_episode_steps, success_radius=rc.success_radius,
                      heuristic=heuristic, targets=target)


def sac_for_gym(cfg: SACConfig, env_id: str, *, max_episode_steps: int | None = None,
                heuristic: hurl_mod.Heuristic | None = None, space=None,
                config=None) -> SACLearner:
    """A learner on any gymnasium env with flat Box spaces (``Hopper-v5``, ...).

    The env id is checked before anything is built. Without a ``space`` there is
    nothing to configure (``configure`` raises); with one (``envs.ConfigSpace``),
    ``configure`` sets its parameters (``[d]`` or ``[num_envs, d]``) in place, and
    ``config`` is the one the envs start from (None: the model's own values). There is
    no goal, so ``evaluate`` reports the return only.
    """
    spec = check_env_id(env_id)
    steps = max_episode_steps or spec.max_episode_steps
    if not steps:
        raise ValueError(f"env.max_episode_steps: {env_id!r} registers no time limit; set one")
    dev = str(resolve_device(cfg.device))

    def make_env(num_envs: int, seed: int) -> EnvBase:
        return make_gym_env(env_id, num_envs=num_envs, seed=seed, max_episode_steps=steps,
                            device=dev, space=space, config=config)

    def no_targets(env, targets):
        raise ValueError(f"configure: {env_id} has no target to configure (only the "
                         f"ConfigurableReacher has; give a configuration space)")

    if space is None:
        return SACLearner(cfg, make_env, set_targets=no_targets, max_episode_steps=int(steps),
                          heuristic=heuristic, distance_fn=None)
    return SACLearner(cfg, make_env, set_targets=set_env_config, max_episode_steps=int(steps),
                      heuristic=heuristic, distance_fn=None, targets=config,
                      config_dim=space.dim)


def sac_from_env_config(cfg: SACConfig, env_cfg, *, heuristic: hurl_mod.Heuristic | None = None,
                        reacher_cfg=None) -> SACLearner:
    """The one builder of the inner learner, for stand-alone runs (scripts/train_sac.py)
    and for the lane groups of bi-level runs: ``env_cfg`` is an ``InnerEnvConfig``
    (``id: null``, the ConfigurableReacher, or a gymnasium id, with ``space`` a
    configurable one). ``reacher_cfg`` (a bi-level run's ``reacher`` section) replaces
    the Reacher settings of ``env_cfg`` when given."""
    if env_cfg.is_reacher:
        if reacher_cfg is not None:
            return sac_for_reacher(cfg, dataclasses.replace(reacher_cfg, num_envs=cfg.num_envs),
                                   heuristic=heuristic)
        kw = {} if env_cfg.max_episode_steps is None else \
            {"max_episode_steps": env_cfg.max_episode_steps}
        rc = ReacherConfig(sparse=env_cfg.sparse, success_radius=env_cfg.success_radius,
                           num_envs=cfg.num_envs, **kw)
        target = None if env_cfg.target is None else list(env_cfg.target)
        return sac_for_reacher(cfg, rc, target=target, heuristic=heuristic)
    space = None if env_cfg.space is None else make_space(env_cfg.space, env_cfg.id)
    return sac_for_gym(cfg, env_cfg.id, max_episode_steps=env_cfg.max_episode_steps,
                       heuristic=heuristic, space=space,
                       config=None if env_cfg.config is None else list(env_cfg.config))
