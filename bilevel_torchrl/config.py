"""The whole bi-level run's typed config, and its validation.

``BilevelConfig`` groups the typed config of every part (each documented field
by field where it is defined):

    reacher   envs.ReacherConfig       the configurable Reacher (lower level)
    upper     envs.ConfiguratorConfig  the upper MDP: shifts, K, lambda_cost, N, reset
    ppo       outer.PPOConfig          the PPO configurator
    sac       inner.SACConfig          the SAC inner learner (with its HuRL options)
    trainer   trainer.TrainerConfig    the nested loop

:func:`load_config` builds it from a plain mapping (a Hydra config) and reports
*every* bad or unknown field in one ``ConfigError`` before any work starts.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields

from . import _validate as v
from .envs.config import ConfiguratorConfig, ReacherConfig
from .inner.config import HuRLConfig, SACConfig
from .outer.config import PPOConfig
from .trainer import TrainerConfig

INNER_KINDS = ("sac", "analytic", "tabular")
SHARING = ("shared", "per_lane")


class ConfigError(ValueError):
    """A config with bad fields; ``errors`` lists one message per field."""

    def __init__(self, errors: list[str]):
        self.errors = errors
        super().__init__("invalid config:\n  - " + "\n  - ".join(errors))


@dataclass
class BilevelConfig:
    """A bi-level run: which inner learner, where it writes, and every part's config."""

    run_dir: str = "runs/bilevel"
    """Folder of TensorBoard events (tb/) and checkpoints (checkpoints/)."""

    resume: str | None = None
    """A run folder (its newest good checkpoint) or a checkpoint file to continue from."""

    inner_init: str | None = None
    """A scripts/train_sac.py checkpoint whose weights warm-start the inner learner(s)."""

    inner: str = "sac"
    """The lower level: "sac" (deep RL on Reacher), or an oracle with no learning:
    "analytic" (J = -distance from the fingertip's start) or "tabular" (exact VI on a grid)."""

    inner_sharing: str = "shared"
    """"shared": one goal-conditioned SAC for all lanes; "per_lane": one SAC per lane."""

    envs_per_lane: int = 1
    """Reacher sub-envs per lane in the inner learner's training env."""

    device: str = "auto"
    """Device of both learners: "auto" (CUDA when present), "cpu", "cuda", "cuda:N"."""

    reacher: ReacherConfig = field(default_factory=ReacherConfig)
    upper: ConfiguratorConfig = field(default_factory=ConfiguratorConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)

    def to_dict(self) -> dict:
        return asdict(self)


SECTIONS = {"reacher": ReacherConfig, "upper": ConfiguratorConfig, "ppo": PPOConfig,
            "sac": SACConfig, "trainer": TrainerConfig}
_TUPLE_FIELDS = {"hidden", "actor_hidden", "critic_hidden", "mc_hidden", "features",
                 "start_target"}


def _normalise(d: Mapping) -> dict:
    """Lists from YAML become tuples where the dataclasses hold tuples."""
    return {k: tuple(val) if k in _TUPLE_FIELDS and isinstance(val, list) else val
            for k, val in d.items()}


def _build(cls, section: str, d, errors: list[str]):
    """Each field on its own first (so that every bad one is reported), then all together."""
    if d is None:
        d = {}
    if not isinstance(d, Mapping):
        errors.append(f"{section}: must be a mapping of fields, got {d!r}")
        return None
    d = _normalise(d)
    known = {f.name for f in fields(cls)}
    for k in sorted(set(d) - known):
        errors.append(f"{section}.{k}: unknown field (known: {', '.join(sorted(known))})")
    d = {k: val for k, val in d.items() if k in known}
    before = len(errors)
    for k, val in d.items():
        if cls is SACConfig and k == "hurl":
            _build(HuRLConfig, f"{section}.hurl", val, errors)
            continue
        try:
            cls(**{k: val})
        except (ValueError, TypeError) as err:
            errors.append(f"{section}.{k}: {_strip(str(err))}")
    if len(errors) > before:
        return None
    try:
        if cls is SACConfig:
            return SACConfig.from_dict(d)
        return cls(**d)
    except (ValueError, TypeError) as err:  # a check across fields
        errors.append(f"{section}: {err}")
        return None


def _strip(msg: str) -> str:
    # "PPOConfig.lr: must be > 0, got -1" -> "must be > 0, got -1" (the section names the field)
    head, sep, tail = msg.partition(": ")
    return tail if sep and " " not in head else msg


def load_config(d: Mapping | None = None) -> BilevelConfig:
    """A validated :class:`BilevelConfig` from a mapping; raises :class:`ConfigError`
    listing every bad or unknown field."""
    d = dict(d or {})
    errors: list[str] = []
    known = {f.name for f in fields(BilevelConfig)}
    for k in sorted(set(d) - known):
        errors.append(f"{k}: unknown field (known: {', '.join(sorted(known))})")
    parts = {name: _build(cls, name, d.get(name), errors) for name, cls in SECTIONS.items()}
    top = {}
    checks = {
        "inner": lambda x: v.choice("inner", x, INNER_KINDS),
        "inner_sharing": lambda x: v.choice("inner_sharing", x, SHARING),
        "envs_per_lane": lambda x: v.integer("envs_per_lane", x, 1),
        "device": lambda x: (v.device("device", x), x)[1],  # kept as given; resolved when built
        "run_dir": lambda x: x if isinstance(x, str) and x else _bad("run_dir", x, "a folder path"),
        "resume": lambda x: x if x is None or isinstance(x, str) else _bad("resume", x, "a path"),
        "inner_init": lambda x: x if x is None or isinstance(x, str) else _bad("inner_init", x,
                                                                                 "a path"),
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
    rc = parts["reacher"]
    if up is not None and rc is not None and up.bounds != rc.bounds:
        errors.append(f"upper.bounds: must equal reacher.bounds ({rc.bounds}), got {up.bounds}")
    if errors:
        raise ConfigError(errors)
    return BilevelConfig(**top, **parts)


def _bad(name, value, what):
    raise ValueError(f"{name}: must be {what}, got {value!r}")
