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
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields

from . import _validate as v
from ._structured import ConfigError, build_sections
from .envs import SPACES, ReacherConfig
from .envs.env_config import InnerEnvConfig
from .inner import SACConfig
from .lower import RayConfig
from .outer import PPOConfig, TeacherConfig
from .trainer import TrainerConfig
from .trainer.config import teacher_errors
from .upper import UpperConfig

INNER_KINDS = ("sac", "analytic", "tabular")
SHARING = ("shared", "per_lane")  # the former ``inner_sharing`` key, mapped to lane groups
EXECUTORS = ("serial", "ray")


@dataclass
class InnerConfig:
    """The lower level: which kind, and how its lanes are grouped into learners."""

    kind: str = "sac"
    """"sac" (deep RL on Reacher), or an oracle with no learning: "analytic" (J = -distance
    from the fingertip's start) or "tabular" (exact VI on a grid)."""

    lane_groups: int = 1
    """G: inner learners, each serving ``trainer.lanes / G`` lanes (goal-conditioned within its
    group: Reacher's observation holds the target). 1: one learner shared by all lanes (the
    former ``inner_sharing=shared``); ``trainer.lanes``: one per lane (``per_lane``). A group
    is what an executor places: one Ray actor per group under ``executor: ray``."""

    envs_per_lane: int = 1
    """Reacher sub-envs per lane in its group's training env."""

    def __post_init__(self):
        self.kind = v.choice("inner.kind", self.kind, INNER_KINDS)
        self.lane_groups = v.integer("inner.lane_groups", self.lane_groups, 1)
        self.envs_per_lane = v.integer("inner.envs_per_lane", self.envs_per_lane, 1)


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
    """true: a run_dir that holds another run is cleared first (its checkpoints, lane-group
    files, TensorBoard events and summary); false: such a run_dir stops the run before any
    work, naming the two ways on (``resume=DIR``, or a new run_dir)."""

    executor: str = "serial"
    """Where the lane groups run: "serial" (in this process, one after another) or "ray"
    (one Ray actor per group, all groups of an outer step at once; see ``ray``)."""

    device: str = "auto"
    """Device of both learners: "auto" (CUDA when present), "cpu", "cuda", "cuda:N"."""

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
    d = _fill_box(_migrate(dict(d or {}), warn=warn_renamed))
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
            config_dir: str = CONFIG_DIR) -> dict:
    """A Hydra config of ``configs/`` with command-line ``overrides``, as a plain dict (what
    the scripts pass to :func:`load_config`), for runs started from Python."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=os.path.abspath(config_dir), version_base=None):
        cfg = hydra_compose(config_name=config_name, overrides=list(overrides or []))
    raw = OmegaConf.to_container(cfg, resolve=True)
    raw.pop("hydra", None)
    return raw


#: Keys of the ``upper`` section renamed to one word per idea (docs/glossary.md): the old
#: key is still read, with a deprecation message; given (not null), it wins over the new
#: key's value (which is then the YAML default).
RENAMED_UPPER = {"start_target": "start_config", "inner_frames": "phase_frames"}
#: ``upper.features`` names renamed the same way.
RENAMED_FEATURES = {"inner_frames": "frames_trained"}


def _rename(d: dict, warn: bool) -> None:
    """Today's names for the renamed keys of ``d["upper"]`` (in place)."""
    up = d.get("upper")
    if not isinstance(up, Mapping):
        return
    up, notes = dict(up), []
    for old, new in RENAMED_UPPER.items():
        if old in up:
            value = up.pop(old)
            if value is not None:
                up[new] = value
                notes.append(f"upper.{old} is now upper.{new}")
    feats = up.get("features")
    if isinstance(feats, list | tuple) and any(f in RENAMED_FEATURES for f in feats):
        up["features"] = [RENAMED_FEATURES.get(f, f) for f in feats]
        notes += [f"upper.features: {f!r} is now {RENAMED_FEATURES[f]!r}" for f in feats
                  if f in RENAMED_FEATURES]
    d["upper"] = up
    if warn:
        for n in notes:
            warnings.warn(f"{n} (the old name still works; use the new one)", FutureWarning,
                          stacklevel=4)


def _migrate(d: dict, warn: bool = False) -> dict:
    """Older keys in today's layout: ``inner: KIND`` is ``inner.kind``; the top-level
    ``inner_sharing`` (shared | per_lane) is ``inner.lane_groups`` (1 | trainer.lanes) and
    ``envs_per_lane`` is ``inner.envs_per_lane``; the renamed keys of :data:`RENAMED_UPPER`
    (a deprecation message with ``warn``). A bad old value is reported as itself."""
    _rename(d, warn)
    inner = d.get("inner")
    if isinstance(inner, str):
        inner = {"kind": inner}
    elif inner is None:
        inner = {}
    elif not isinstance(inner, Mapping):
        return d  # reported by _build
    inner = dict(inner)
    for old in ("envs_per_lane", "inner_sharing"):  # null: not given (configs/default.yaml)
        if old in d and d[old] is None:
            del d[old]
    if "envs_per_lane" in d:
        inner["envs_per_lane"] = d.pop("envs_per_lane")
    if "inner_sharing" in d:
        sharing = d.pop("inner_sharing")
        lanes = (d.get("trainer") or {}).get("lanes", TrainerConfig.lanes) \
            if isinstance(d.get("trainer") or {}, Mapping) else TrainerConfig.lanes
        groups = {"shared": 1, "per_lane": lanes}.get(sharing)
        if groups is None:
            inner["lane_groups"] = f"inner_sharing={sharing!r} (must be one of {SHARING})"
        else:
            inner["lane_groups"] = groups
    d["inner"] = inner
    return d


def _fill_box(d: dict) -> dict:
    """With ``env.space`` and no ``upper.low``/``upper.high``, the upper box is the space's."""
    env, up = d.get("env"), d.get("upper")
    if not isinstance(env, Mapping) or not env.get("space") or not isinstance(up or {}, Mapping):
        return d
    if not isinstance(env["space"], str) or env["space"] not in SPACES:
        return d  # reported by the env section
    up = dict(up or {})
    if up.get("low") is None and up.get("high") is None:
        space = SPACES[env["space"]][0]()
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
        if up.low is not None and inn.kind != "analytic":
            errors.append(f"upper.low: a configuration box other than Reacher's target box needs "
                          f"env.space (a configurable gymnasium env) or inner.kind=analytic (the "
                          f"{inn.kind} lower level configures Reacher's target only), got "
                          f"inner.kind={inn.kind!r}")
        return
    if inn.kind == "tabular":
        errors.append(f"inner.kind: 'tabular' is the grid stand-in of Reacher's target, not of "
                      f"env.space={env.space!r}; use sac or analytic")
    if env.config is not None:
        errors.append("env.config: a bi-level run's configuration is the configurator's "
                      "(upper.start_config); leave env.config null")
    space = SPACES[env.space][0]()
    if up.low is None or len(up.low) != space.dim:
        errors.append(f"upper.low: env.space={env.space!r} has {space.dim} parameters "
                      f"{list(space.names)}, the upper box {0 if up.low is None else len(up.low)}")
        return
    for i, (p, lo, hi) in enumerate(zip(space.params, up.low, up.high, strict=True)):
        if lo < p.low or hi > p.high:
            errors.append(f"upper.low/upper.high[{i}] ({p.name}): [{lo:g}, {hi:g}] must lie within "
                          f"the space's bounds [{p.low:g}, {p.high:g}]")


# ---------------------------------------------------------------- resume compatibility
# A resumed run continues the same experiment. Each entry is a dotted field or a whole
# section; the longest entry that matches a field decides, and a field that none matches
# is treated as fixed (tests/test_resume_compat.py checks that every field is classified).
# Adding a field is one line in one of the two tuples.
RESUME_FIXED = (
    "inner",                   # the lower level: kind, lane groups G, sub-envs per lane
    "env",                     # the lower level's env and its configuration space
    "reacher",                 # the env: sparse reward, radii, weights, episode length, bounds
    "upper",                   # the upper MDP: shifts, horizon K, lambda_cost, reset, bounds,
                               # objective, discount, inner frames N, observation features,
                               # J's estimator, the inner reset per outer episode
    "ppo",                     # the configurator's network sizes and its updates
    "teacher",                 # the teachers' buffer and rules
    "sac",                     # the inner learner's network sizes, buffer, updates, HuRL
    "trainer.lanes", "trainer.configurator", "trainer.eval_episodes", "trainer.reward_scale",
    "trainer.oracle_grid", "trainer.oracle_shifts", "trainer.oracle_every", "trainer.seed",
    "trainer.reference_episodes",  # the grid reference's J (the grid oracle acts on it)
    "trainer.warmup_frames",   # the learner every outer iteration started from
    "trainer.reference_phase_frames",  # the grid reference's J
)
RESUME_ALLOWED = (
    "run_dir", "resume", "inner_init", "device", "overwrite",
    "executor", "ray",         # where the groups run: a checkpoint resumes under either
    "trainer.outer_iterations", "trainer.keep_checkpoints", "trainer.progress",
    "trainer.tensorboard", "trainer.figure_every", "trainer.max_group_restarts",
    "trainer.final_evaluation",
    "reacher.num_envs", "reacher.device", "sac.num_envs", "sac.device", "sac.seed",  # set by
    "sac.num_threads",                                                   # the factory
    "sac.hurl.mc_path",  # where the offline data lie (a moved copy of the same file)
)


def resume_rule(name: str) -> str | None:
    """"fixed" or "allowed" for a dotted field, by its longest matching entry; None when no
    entry matches (such a field is treated as fixed)."""
    best, rule = -1, None
    parts = name.split(".")
    for entries, kind in ((RESUME_FIXED, "fixed"), (RESUME_ALLOWED, "allowed")):
        for e in entries:
            n = e.count(".") + 1
            if parts[:n] == e.split(".") and n > best:
                best, rule = n, kind
    return rule


def _leaves(d: Mapping, prefix: str = "") -> dict:
    out = {}
    for k, val in d.items():
        name = f"{prefix}{k}"
        if isinstance(val, Mapping):
            out.update(_leaves(val, name + "."))
        else:
            out[name] = list(val) if isinstance(val, tuple | list) else val
    return out


def check_resume(saved: Mapping, requested: BilevelConfig | Mapping,
                 source: str = "the checkpoint") -> list[str]:
    """Raise :class:`ConfigError` listing, with both values, every field that a resumed run
    cannot change and that differs between the checkpoint's config (``saved``) and the
    requested one; returns the changed fields that are allowed. Fields that only one side
    has (written by another version of the code) are not compared."""
    if isinstance(requested, BilevelConfig):
        requested = requested.to_dict()
    # A checkpoint of the older layout (inner: KIND, inner_sharing) is compared in today's.
    saved = dict(saved)
    if isinstance(saved.get("ppo"), Mapping) and "action" not in saved["ppo"]:
        saved["ppo"] = {**saved["ppo"], "action": "continuous"}  # made before the grid head
    old, new = _leaves(_migrate(saved)), _leaves(_migrate(dict(requested)))
    errors, allowed = [], []
    for name in sorted(set(old) & set(new)):
        if old[name] == new[name]:
            continue
        rule = resume_rule(name)
        if rule == "allowed":
            allowed.append(name)
            continue
        why = "" if rule else " (not classified for resume, so treated as fixed)"
        errors.append(f"{name}: {old[name]!r} in the checkpoint, {new[name]!r} requested{why}")
    if errors:
        raise ConfigError(errors, title=f"resume: {source} was made with other values of "
                                        f"fields that a resumed run cannot change (start a "
                                        f"new run to change them)")
    return allowed
