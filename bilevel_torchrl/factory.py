"""Builds a NestedTrainer from a validated BilevelConfig: small ``make_*`` factories.

The only module (with ``config``) that sees the whole run config: every part below gets
its own section or the parts already built. The lower-level runtime gets a picklable
build function (:func:`build_lanes` over the config's dict), so it never reads the config.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os

from . import box as box_module
from . import plugins
from .box import GRID_ORACLE_MAX_DIM
from .checkpoint import CheckpointError, load_checkpoint
from .config import BilevelConfig, ConfigError, check_resume, load_config
from .device import resolve_device
from .envs import AnalyticLane, ConfigSpace, TabularLane, make_gym_env, make_space
from .envs import set_env_config as _set_env_config
from .envs.spaces import build_space
from .inner import memory, sac_from_env_config
from .lower import PerLane, RayExecutor, SACLanes, SerialExecutor, connect_ray
from .outer import PAIRED, TEACHERS, FixedConfigurator, PPOConfigurator, RandomConfigurator, make_teacher
from .seeding import seed_everything
from .trainer import NestedTrainer, read_checkpoint
from .trainer.run_folder import claim
from .upper import default_box, observation_dim


def make_sac_learner(cfg: BilevelConfig, num_envs: int, seed: int):
    """A SAC learner with ``num_envs`` sub-envs on the run's env (ConfigurableReacher, or the
    gymnasium env of ``env.id`` configurable through ``env.space``), by the builder that
    scripts/train_sac.py uses too (``inner.sac_from_env_config``)."""
    device = str(resolve_device(cfg.device))
    sac = dataclasses.replace(cfg.sac, num_envs=num_envs, seed=seed, device=device,
                              frames_per_batch=_round_up(cfg.sac.frames_per_batch, num_envs))
    rc = dataclasses.replace(cfg.reacher, num_envs=num_envs, device=device)
    learner = sac_from_env_config(sac, cfg.env, reacher_cfg=rc)
    if cfg.inner_init:
        load_inner_weights(learner, cfg.inner_init)
    return learner, rc


def _space_eval_env(cfg: BilevelConfig, device: str):
    """``(make_eval_env(num_envs), set_env_config)`` of a configurable gymnasium env: the
    evaluation env behind J (the space's realization noise off)."""
    space = make_space(cfg.env.space, cfg.env.id)
    exact = ConfigSpace([dataclasses.replace(p, noise=0.0) for p in space.params])

    def make_eval_env(num_envs: int):
        return make_gym_env(cfg.env.id, num_envs=num_envs, max_episode_steps=cfg.env.max_episode_steps,
                            device=device, space=exact)

    return make_eval_env, _set_env_config


def _round_up(x: int, k: int) -> int:
    return -(-x // k) * k


def load_inner_weights(learner, path: str) -> None:
    """Warm start from a scripts/train_sac.py checkpoint: actor, critics, temperature and
    optimizers; the random warm-up is skipped since the policy is already trained."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"inner_init: no such file {path!r}")
    state = load_checkpoint(path, map_location=learner.device)
    state = state.get("learner", state)
    if "actor" not in state or "backend" not in state:
        raise CheckpointError(f"{path}: not a train_sac.py checkpoint (no actor/backend)")
    if state.get("backend_name") not in (None, learner.backend.name):
        raise CheckpointError(f"{path}: written by the {state.get('backend_name')!r} backend, "
                              f"the inner learner uses {learner.backend.name!r}")
    try:
        learner.actor_net.load_state_dict(state["actor"])
        learner.backend.load_state_dict(state["backend"])
    except (RuntimeError, KeyError) as err:
        c = state.get("config", {})
        raise CheckpointError(
            f"{path}: its networks do not fit sac.actor_hidden={list(learner.cfg.actor_hidden)}, "
            f"sac.critic_hidden={list(learner.cfg.critic_hidden)} (the checkpoint has "
            f"{c.get('actor_hidden')} and {c.get('critic_hidden')}): {str(err).splitlines()[0]}"
        ) from None
    learner.frames = max(learner.frames, learner.cfg.init_random_frames)


def make_lanes(cfg: BilevelConfig, index: int = 0):
    """The lower level of lane group ``index``: ``trainer.lanes / inner.lane_groups`` lanes,
    one SAC learner on their sub-envs (seed ``trainer.seed + 1000 * index``), or oracles."""
    G = cfg.inner.lane_groups
    n, seed = cfg.trainer.lanes // G, cfg.trainer.seed + 1000 * index
    up, first = cfg.upper, index * n  # global index of the group's first lane
    if cfg.inner.kind in plugins.LOWER_LEVELS:  # a plugin's (docs/extending.md)
        return plugins.LOWER_LEVELS[cfg.inner.kind](cfg, index)
    if cfg.inner.kind == "analytic":
        box = None if up.low is None else default_box(up)  # None: Reacher's J and box
        return PerLane([AnalyticLane(bounds=up.bounds, config_noise=cfg.reacher.config_noise,
                                       seed=cfg.trainer.seed + first + i, box=box)
                        for i in range(n)])
    if cfg.inner.kind == "tabular":
        base = TabularLane.reacher_grid(n=default_box(up).grid_sizes(cfg.trainer.oracle_grid)[0],
                                          bounds=up.bounds)
        return PerLane([TabularLane(base.points, base.returns, bounds=up.bounds)
                        for _ in range(n)])
    learner, rc = make_sac_learner(cfg, n * cfg.inner.envs_per_lane, seed)
    make_eval_env = set_config = None
    if cfg.env.space is not None:
        make_eval_env, set_config = _space_eval_env(cfg, str(learner.device))
    return SACLanes(learner, rc, n, eval_episodes=cfg.trainer.eval_episodes, seed=seed,
                    j_estimator=cfg.upper.j_estimator, make_eval_env=make_eval_env,
                    set_config=set_config)


def make_box(cfg: BilevelConfig):
    """The upper level's configuration box, its dimensions named after ``env.space``'s
    parameters when there is one."""
    names = None
    if cfg.env.space is not None:
        names = build_space(cfg.env.space).names
    return default_box(cfg.upper, names)


def make_configurator(cfg: BilevelConfig, obs_dim: int, box=None):
    """The outer learner (or a baseline) over the shifts of ``box`` (default: the config's);
    a user's (a registered name or ``"module:Class"`` of a loaded plugin) is built with the
    keyword arguments of docs/extending.md and ``trainer.configurator_args``."""
    kind = cfg.trainer.configurator
    box = box or make_box(cfg)
    if kind in plugins.CONFIGURATORS or plugins.is_spec(kind):
        build = plugins.CONFIGURATORS.get(kind) or plugins.resolve(kind, "trainer.configurator")
        return build(box=box, lanes=cfg.trainer.lanes, seed=cfg.trainer.seed, obs_dim=obs_dim,
                     upper=cfg.upper, device=str(resolve_device(cfg.device)),
                     **cfg.trainer.configurator_args)
    if kind in ("ppo", "paired"):  # PAIRED: the main job's PPO as the adversary of two learners
        ppo = PPOConfigurator(obs_dim, box.max_shift, cfg.ppo,
                              upper_discount=cfg.upper.upper_discount,
                              device=str(resolve_device(cfg.device)), act_dim=box.dim)
        return ppo if kind == "ppo" else PAIRED(ppo, cfg.trainer.lanes, cfg.trainer.reward_scale)
    if kind == "fixed":
        return FixedConfigurator()
    if kind == "random":
        return RandomConfigurator(box.max_shift, seed=cfg.trainer.seed)
    if kind in TEACHERS:
        return make_teacher(kind, box, cfg.trainer.lanes, cfg.teacher, seed=cfg.trainer.seed)
    return None  # grid_oracle: the trainer's own reference


def group_seeds(cfg: BilevelConfig) -> list[int]:
    """Each lane group's seed, ``trainer.seed + 1000 * g`` (the same in any process)."""
    return [cfg.trainer.seed + 1000 * g for g in range(cfg.inner.lane_groups)]


def build_lanes(config: dict, index: int, threads: int = 0, paths: tuple[str, ...] = ()):
    """The lanes of group ``index`` of the run whose config (a plain dict) is ``config``: the
    picklable build function a Ray actor is sent (``threads`` overrides ``sac.num_threads``
    there). The config's plugins are imported first (``paths``: the folders the driver
    found them in); the config is the driver's, never a checkpoint's."""
    plugins.load(plugins.check_names(config.get("plugins")), paths=paths)
    cfg = load_config(config)
    if threads:
        cfg = dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac, num_threads=threads))
    return make_lanes(cfg, index)


def make_executor(cfg: BilevelConfig):
    """The executor of ``cfg.executor`` with ``cfg.inner.lane_groups`` lane groups."""
    seeds, reset = group_seeds(cfg), cfg.upper.inner_reset
    if cfg.executor == "ray":
        raw = cfg.to_dict()
        build = functools.partial(build_lanes, raw, threads=cfg.ray.threads_per_actor,
                                  paths=plugins.search_paths(cfg.plugins))
        return RayExecutor(build, seeds, cfg.trainer.lanes // cfg.inner.lane_groups, cfg.ray,
                           inner_reset=reset)
    return SerialExecutor.build(functools.partial(make_lanes, cfg), seeds, inner_reset=reset)


def _check_saved(cfg: BilevelConfig, saved: dict, source: str) -> None:
    check_resume(saved, cfg, source)


def memory_estimate(cfg: BilevelConfig) -> tuple[int, str]:
    """``(bytes, what)``: what the run's learners (``inner.memory``), sub-envs and oracle
    grid take, roughly; ``what`` says how."""
    subenvs = cfg.trainer.lanes * cfg.inner.envs_per_lane
    total, parts = subenvs * memory.ENV_BYTES, [f"{subenvs} sub-envs"]
    if cfg.inner.kind == "sac":
        obs, act = memory.env_dims(cfg.env.id)
        one, what = memory.learner_bytes(cfg.sac, obs, act)
        G = cfg.inner.lane_groups
        total += G * one
        parts[:0] = [f"{G} x {what[0]}", *what[1:]]
    grid = _grid_bytes(cfg)
    if grid:
        total += grid[0]
        parts.append(grid[1])
    return total, " and ".join(parts)


def _grid_bytes(cfg: BilevelConfig) -> tuple[int, str] | None:
    """The oracle grid's upper MDP: m points x B shifts of a next index, a cost and the
    step's float64 temporaries (``upper.grid.grid_upper_mdp``); None without a grid."""
    box = default_box(cfg.upper)  # its sizes only: no names needed
    if box.dim > GRID_ORACLE_MAX_DIM:
        return None
    m = math.prod(box.grid_sizes(cfg.trainer.oracle_grid))
    B = cfg.trainer.oracle_shifts ** box.dim
    need = m * B * (16 + 3 * 8 * box.dim) + 8 * box_module.NEAREST_CHUNK
    if need < 2**27:
        return None
    return need, (f"an oracle grid of {m} points x {B} shifts (trainer.oracle_grid, "
                  f"trainer.oracle_shifts)")


def check_memory(cfg: BilevelConfig, available: int | None = None) -> None:
    """A ConfigError, before any work, when the run would need more memory than this process
    may use (``available``: its bytes; default: ``inner.memory.machine_bytes``)."""
    need, what = memory_estimate(cfg)
    memory.check(need, what, "sac.buffer_size, trainer.lanes or inner.envs_per_lane, or the "
                 "fields the estimate names", available)


def make_trainer(cfg: BilevelConfig, resume: str | None = None, write: bool = True,
                 configurator=None) -> NestedTrainer:
    """Everything of a run, wired: the executor of the lane groups (lower level), the
    configurator (upper level), the trainer; with ``resume`` (a run folder or a checkpoint
    file), continued from it, its config checked against ``cfg`` before anything is built.

    With ``write`` the trainer writes into ``cfg.run_dir``, which it claims first (one run
    per folder, one writer: ``trainer.run_folder.claim``; ``cfg.overwrite`` clears a folder
    that holds another run); without, it writes nothing (an evaluation).

    Seeds Python, NumPy and torch from ``trainer.seed`` first: this is the one place for
    the driver's streams; each lane group seeds and keeps its own (``lower.group``).

    ``configurator``: an object of the configurator protocol to use instead of building one
    (docs/extending.md); ``cfg.trainer.configurator`` names it in the run's records.
    """
    check_memory(cfg)
    point = None
    if resume:
        point = read_checkpoint(resume)
        saved = point.state.get("config") or {}
        need = plugins.missing(saved, plugins.requested(cfg.to_dict()))
        if need:  # never imported from the file: the command line names them, or nothing runs
            raise ConfigError([plugins.missing_message(f"resume: {point.path}", need)])
        check_resume(saved, cfg, point.path)
    # resumed in its own folder: the run's files there are its own
    own = point is not None and os.path.realpath(point.run_dir) == os.path.realpath(cfg.run_dir)
    if cfg.executor == "ray":  # an unreachable cluster stops the run before its folder exists
        connect_ray(cfg.ray)
    lock = claim(cfg.run_dir, resumed=own, overwrite=cfg.overwrite) if write else None
    try:
        seed_everything(cfg.trainer.seed)
        executor = make_executor(cfg)
        box = make_box(cfg)
        if configurator is None:
            configurator = make_configurator(cfg, observation_dim(cfg.upper, box.dim), box)
        trainer = NestedTrainer(cfg.trainer, cfg.upper, executor, configurator,
                                run_dir=cfg.run_dir if write else None,
                                resolved_config=cfg.to_dict(), box=box)
    except BaseException:
        if lock is not None:
            lock.release()
        raise
    trainer.run_lock = lock
    trainer.resume_check = functools.partial(_check_saved, cfg)
    if point is not None:
        try:
            trainer.resume(point)
        except BaseException:
            trainer.close()
            raise
    return trainer
