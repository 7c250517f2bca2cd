"""The whole bi-level run's typed config, and its validation.

``BilevelConfig`` groups the typed config of every part (each documented field
by field where it is defined):

    inner     InnerConfig              the lower level's kind and its lane groups
    env       envs.InnerEnvConfig      the lower level's env: Reacher (id null) or a gymnasium
                                       MuJoCo env made configurable by a named space
    reacher   envs.ReacherConfig       the configurable Reacher (lower level, env.id null)
    upper     upper.UpperConfig        the upper MDP: shifts, K, lambda_cost, N, reset
    ppo       outer.PPOConfig          the PPO configurator
    teacher   outer.TeacherConfig      the teachers (DR, PLR, robust PLR, ACCEL)
    sac       inner.SACConfig          the SAC inner learner (with its HuRL options)
    trainer   trainer.TrainerConfig    the nested loop
    ray       lower.RayConfig          where the lane groups run under ``executor: ray``

:func:`load_config` builds it from a plain mapping (a Hydra config): OmegaConf merges each
section into its dataclass as a structured config (``_structured``: types checked and
converted), the dataclass checks its values, and one ``ConfigError`` reports *every* bad or
unknown field before any work starts.
:func:`check_resume` compares a checkpoint's config with a requested one, the
same way, before a resume builds anything.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields

from . import _validate as v
from . import plugins
from ._structured import ConfigError, build_sections
from .compat import (  # noqa: F401 (re-exported: the config's API)
    RENAMED_FEATURES,
    RENAMED_UPPER,
    RESUME_ALLOWED,
    RESUME_FIXED,
    check_resume,
    migrate,
    resume_rule,
)
from .envs import ReacherConfig
from .envs.env_config import InnerEnvConfig
from .envs.spaces import build_space, space_label
from .inner import SACConfig
from .lower import RayConfig
from .outer import PPOConfig, TeacherConfig
from .trainer import TrainerConfig
from .trainer.config import MAX_LANES, paired_errors, teacher_errors
from .upper import UpperConfig

INNER_KINDS = ("sac", "analytic", "tabular")
EXECUTORS = ("serial", "ray")


@dataclass
class InnerConfig:
    """The lower level: which kind, and how its lanes are grouped into learners."""

    kind: str = "sac"
    """"sac" (deep RL on Reacher), or an oracle with no learning: "analytic" (J = -distance
    from the fingertip's start) or "tabular" (exact VI on a grid); or a lower level a plugin
    registered (``plugins.register_lower_level``, docs/extending.md)."""

    lane_groups: int = 1
    """G: inner learners, each serving ``trainer.lanes / G`` lanes (goal-conditioned within its
    group: Reacher's observation holds the target). 1: one learner shared by all lanes (the
    former ``inner_sharing=shared``); ``trainer.lanes``: one per lane (``per_lane``). A group
    is what an executor places: one Ray actor per group under ``executor: ray``."""

    envs_per_lane: int = 1
    """Reacher sub-envs per lane in its group's training env."""

    def __post_init__(self):
        if self.kind not in plugins.LOWER_LEVELS:
            self.kind = v.choice("inner.kind", self.kind, INNER_KINDS)
        self.lane_groups = v.integer("inner.lane_groups", self.lane_groups, 1)
        self.envs_per_lane = v.integer("inner.envs_per_lane", self.envs_per_lane, 1, MAX_LANES)


@dataclass
class BilevelConfig:
    """A bi-level run: which inner learner, where it writes, and every part's config."""

    run_dir: str = "runs/bilevel"
    """Folder of TensorBoard events (tb/), checkpoints (checkpoints/), the lane groups' files
    (groups/) and summary.json: one run's, locked while it runs. scripts/train_bilevel.py
    takes it as named on the command line (a folder that holds another run stops it, exit
    2), else the first free of this, this_1, this_2, ...; a -m sweep job writes to
    ``<run_dir>/<job number>_<its overrides>``; ``resume=DIR`` writes to DIR."""

    resume: str | None = None
    """A run folder (its newest good checkpoint) or a checkpoint file to continue from."""

    inner_init: str | None = None
    """A scripts/train_sac.py checkpoint whose weights warm-start the inner learner(s)."""

    overwrite: bool = False
    """true: a run_dir that holds another run is cleared first: its checkpoints, lane-group
    files, TensorBoard events, summary and history, by name (a folder that also holds other
    files stops the run instead, naming them); false: such a run_dir stops the run before any
    work, naming the two ways on (``resume=DIR``, or a new run_dir)."""

    executor: str = "serial"
    """Where the lane groups run: "serial" (in this process, one after another) or "ray"
    (one Ray actor per group, all groups of an outer step at once; see ``ray``)."""

    device: str = "auto"
    """Device of both learners: "auto" (CUDA when present), "cpu", "cuda", "cuda:N"."""

    plugins: tuple[str, ...] = ()
    """Modules of the user's own code (docs/extending.md), imported before the config is
    checked, in this process and in every Ray actor: they may register gymnasium envs,
    configurators, teachers and lower levels. Never imported from a checkpoint: a resumed run
    whose checkpoint names plugins is given them again (or stops, naming them)."""

    inner: InnerConfig = field(default_factory=InnerConfig)
    env: InnerEnvConfig = field(default_factory=InnerEnvConfig)

    reacher: ReacherConfig = field(default_factory=ReacherConfig)
    upper: UpperConfig = field(default_factory=UpperConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    ray: RayConfig = field(default_factory=RayConfig)

    def to_dict(self) -> dict:
        return asdict(self)


SECTIONS = {"inner": InnerConfig, "env": InnerEnvConfig, "reacher": ReacherConfig,
            "upper": UpperConfig, "ppo": PPOConfig, "teacher": TeacherConfig, "sac": SACConfig,
            "trainer": TrainerConfig, "ray": RayConfig}


def load_config(d: Mapping | None = None, warn_renamed: bool = True) -> BilevelConfig:
    """A validated :class:`BilevelConfig` from a mapping; raises :class:`ConfigError`
    listing every bad or unknown field. A renamed key (:data:`RENAMED_UPPER`) is read with a
    deprecation message (``warn_renamed``: off for a checkpoint's own config)."""
    d = _fill_box(migrate(dict(d or {}), warn=warn_renamed))
    errors: list[str] = []
    top_fields = {f.name for f in fields(BilevelConfig)} - set(SECTIONS)
    parts = build_sections(d, SECTIONS, errors, top=tuple(top_fields))
    top = {}
    checks = {
        "executor": lambda x: v.choice("executor", x, EXECUTORS),
        "device": lambda x: (v.device("device", x), x)[1],  # kept as given; resolved when built
        "run_dir": lambda x: v.path("run_dir", x, what="a folder path", optional=False),
        "overwrite": lambda x: v.boolean("overwrite", x),
        "resume": lambda x: v.path("resume", x),
        "inner_init": lambda x: v.path("inner_init", x),
        "plugins": plugins.check_names,
    }
    for k, check in checks.items():
        if k in d:
            try:
                top[k] = check(d[k])
            except ValueError as err:
                errors.append(str(err))
    up, tr = parts["upper"], parts["trainer"]
    if up is not None and tr is not None and tr.configurator == "grid_oracle" \
            and tr.oracle_shifts % 2 == 0:
        errors.append(f"trainer.oracle_shifts: must be odd for the grid oracle (so that 0 is a "
                      f"shift), got {tr.oracle_shifts}")
    inn = parts["inner"]
    if inn is not None and tr is not None and tr.configurator == "paired" \
            and inn.lane_groups == 1:
        # trainer.lanes is each learner's: the protagonist's lanes and as many for the
        # antagonist, one lane group each (equal inner frames per student across teachers)
        inn.lane_groups, tr.lanes = 2, 2 * tr.lanes
    if inn is not None and tr is not None and tr.lanes % inn.lane_groups:
        errors.append(f"inner.lane_groups: must divide trainer.lanes ({tr.lanes}), "
                      f"got {inn.lane_groups}")
    env = parts["env"]
    if up is not None and inn is not None and env is not None:
        _check_box(up, inn, env, errors)
    if tr is not None and inn is not None and env is not None:
        errors += teacher_errors(tr, inn.kind, env.id, parts["teacher"],
                                 up.inner_reset if up is not None else "none",
                                 bool(parts["sac"] is not None and parts["sac"].hurl.enabled))
    if tr is not None and inn is not None and up is not None:
        errors += paired_errors(tr, inn.lane_groups, up.reset_mode, up.objective)
    rc = parts["reacher"]
    if up is not None and rc is not None and up.bounds != rc.bounds:
        errors.append(f"upper.bounds: must equal reacher.bounds ({rc.bounds}), got {up.bounds}")
    if errors:
        raise ConfigError(errors)
    return BilevelConfig(**top, **parts)


CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")


def split_overrides(argv: list[str]) -> tuple[list[str], list[str]]:
    """A script's own arguments and the Hydra overrides after ``--``."""
    if "--" not in argv:
        return list(argv), []
    i = argv.index("--")
    return list(argv[:i]), list(argv[i + 1:])


def compose(config_name: str, overrides: list[str] | None = None,
            config_dir: str = CONFIG_DIR, extra_dirs: list[str] | tuple[str, ...] = ()) -> dict:
    """A Hydra config of ``configs/`` with command-line ``overrides``, as a plain dict (what
    the scripts pass to :func:`load_config`), for runs started from Python. ``extra_dirs``:
    the user's config folders, searched before ``config_dir`` (as a script's
    ``--config-dir``): a config or an env group file there is found by name."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    overrides = list(overrides or [])
    dirs = [os.path.abspath(d) for d in (*extra_dirs, config_dir)]
    for d in dirs[:-1]:
        if not os.path.isdir(d):
            raise ConfigError([f"config_dirs: no such folder {d!r}"])
    # Hydra finds the primary config in the folder it starts from, the rest (the defaults'
    # configs, the env group's files) also on its search path
    primary = next((d for d in dirs if os.path.exists(os.path.join(d, f"{config_name}.yaml"))),
                   dirs[-1])
    others = [d for d in dirs if d != primary]
    if extra_dirs:
        overrides.append("hydra.searchpath=[" + ",".join(f"file://{d}" for d in others) + "]")
    with initialize_config_dir(config_dir=primary, version_base=None):
        cfg = hydra_compose(config_name=config_name, overrides=overrides)
    raw = OmegaConf.to_container(cfg, resolve=True)
    raw.pop("hydra", None)
    return raw


def _fill_box(d: dict) -> dict:
    """With ``env.space`` and no ``upper.low``/``upper.high``, the upper box is the space's."""
    env, up = d.get("env"), d.get("upper")
    if not isinstance(env, Mapping) or not env.get("space") or not isinstance(up or {}, Mapping):
        return d
    try:
        space = build_space(env["space"])
    except ValueError:
        return d  # reported by the env section
    up = dict(up or {})
    if up.get("low") is None and up.get("high") is None:
        up["low"], up["high"] = tuple(space.low.tolist()), tuple(space.high.tolist())
    d["upper"] = up
    return d


def _check_box(up, inn, env, errors: list[str]) -> None:
    """The upper box against the lower level: Reacher's target box unless ``env.space``
    (inside the space's bounds) or the analytic lane (any box)."""
    if env.id is None and (env.sparse, env.target, env.success_radius, env.max_episode_steps) \
            != (False, None, 0.01, None):
        errors.append("env: with env.id null the Reacher is set by the reacher section "
                      "(reacher.sparse, reacher.success_radius, reacher.max_episode_steps); "
                      "env.sparse, env.target, env.success_radius and env.max_episode_steps "
                      "are for scripts/train_sac.py")
    if env.space is None:
        if env.id is not None:
            errors.append(f"env.space: a bi-level run on env.id={env.id!r} needs a configuration "
                          f"space (a shipped name or a list of parameters, docs/extending.md): "
                          f"without one the configurator has nothing to set")
            return
        if up.low is not None and inn.kind != "analytic":
            errors.append(f"upper.low: a configuration box other than Reacher's target box needs "
                          f"env.space (a configurable gymnasium env) or inner.kind=analytic (the "
                          f"{inn.kind} lower level configures Reacher's target only), got "
                          f"inner.kind={inn.kind!r}")
        return
    if inn.kind == "tabular":
        errors.append(f"inner.kind: 'tabular' is the grid stand-in of Reacher's target, not of "
                      f"env.space={space_label(env.space)!r}; use sac or analytic")
    if env.config is not None:
        errors.append("env.config: a bi-level run's configuration is the configurator's "
                      "(upper.start_config); leave env.config null")
    space = build_space(env.space)
    if up.low is None or len(up.low) != space.dim:
        errors.append(f"upper.low: env.space={space_label(env.space)!r} has {space.dim} parameters "
                      f"{list(space.names)}, the upper box {0 if up.low is None else len(up.low)}")
        return
    for i, (p, lo, hi) in enumerate(zip(space.params, up.low, up.high, strict=True)):
        if lo < p.low or hi > p.high:
            errors.append(f"upper.low/upper.high[{i}] ({p.name}): [{lo:g}, {hi:g}] must lie within "
                          f"the space's bounds [{p.low:g}, {p.high:g}]")


