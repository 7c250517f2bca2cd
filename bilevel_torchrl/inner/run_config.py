"""The typed config of a stand-alone inner run (``scripts/train_sac.py``): its env, its
learner and its schedule, every bad field listed at once."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .. import _validate as _v
from .._structured import ConfigError, build_sections
from ..envs.env_config import InnerEnvConfig
from .config import SACConfig


def _int(name: str, v: Any, lo: int | None = None) -> int:
    return _v.integer(name, v, lo)


@dataclass
class InnerTrainConfig:
    """The ``train`` section of ``scripts/train_sac.py``: a stand-alone inner run's budget,
    evaluations, checkpoints and warm starts (all counts in inner frames)."""

    total_frames: int = 30_000
    """Inner frames of the run."""
    eval_every: int = 5000
    """Frames between deterministic evaluations; 0: only the final one."""
    eval_episodes: int = 20
    """Episodes of each evaluation."""
    log_every: int = 1000
    """Frames between ``train/`` and ``time/`` scalars (one ``learner.train`` call)."""
    checkpoint_every: int = 10_000
    """Frames between checkpoints (``ckpt.pt``, written atomically); 0: only at the end."""
    save_buffer: bool = False
    """Include the replay buffer in checkpoints (large)."""
    policy_every: int = 0
    """Frames between saved actor snapshots (``policies/``, for ``collect_offline.py``);
    0: none."""
    resume: str | None = None
    """A checkpoint to resume from; ``auto``: ``run_dir/ckpt.pt`` when it exists."""
    bc_path: str | None = None
    """Offline data (``collect_offline.py``) for a behaviour-cloning warm start of the actor."""
    bc_epochs: int = 10
    """Epochs of that warm start."""
    progress: bool = True
    """A tqdm progress bar."""

    def __post_init__(self) -> None:
        for name, low in (("total_frames", 1), ("eval_every", 0), ("eval_episodes", 1),
                          ("log_every", 1), ("checkpoint_every", 0), ("policy_every", 0),
                          ("bc_epochs", 1)):
            setattr(self, name, _int(f"train.{name}", getattr(self, name), low))


@dataclass
class SACRunConfig:
    """A stand-alone inner run (``scripts/train_sac.py``): where it writes, its env, its
    learner and its schedule."""

    run_dir: str = "runs/sac"
    """TensorBoard events, checkpoints, evaluations and the final evaluation."""
    overwrite: bool = False
    """true: a run_dir that holds another run is cleared first; false: it stops the run,
    exit 2 (continue it with ``train.resume=auto``, or give a new run_dir)."""
    env: InnerEnvConfig = field(default_factory=InnerEnvConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    train: InnerTrainConfig = field(default_factory=InnerTrainConfig)


#: The sections of configs/env/ that are the bi-level run's (train_sac.py leaves them).
BILEVEL_ONLY = ("upper",)


def load_sac_config(d: Any) -> SACRunConfig:
    """A validated :class:`SACRunConfig` of a (Hydra) mapping, built section by section as
    ``config.load_config`` builds a bi-level run's; raises ``ConfigError`` listing every
    bad or unknown field."""
    from omegaconf import DictConfig, OmegaConf

    if isinstance(d, DictConfig):
        d = OmegaConf.to_container(d, resolve=True)
    errors: list[str] = []
    parts = build_sections(d, {"env": InnerEnvConfig, "sac": SACConfig, "train": InnerTrainConfig},
                           errors, top=("run_dir", "overwrite"), ignore=BILEVEL_ONLY)
    run_dir = d.get("run_dir", SACRunConfig.run_dir)
    try:
        _v.path("run_dir", run_dir, what="a folder path", optional=False)
    except ValueError as err:
        errors.append(str(err))
    overwrite = d.get("overwrite", False)
    try:
        _v.boolean("overwrite", overwrite)
    except ValueError as err:
        errors.append(str(err))
    if errors:
        raise ConfigError(errors)
    return SACRunConfig(run_dir=run_dir, overwrite=overwrite, **parts)
