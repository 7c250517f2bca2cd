"""The typed env of an inner learner (``env`` section): the ConfigurableReacher, or a
gymnasium MuJoCo env, optionally made configurable by a named space."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .. import _validate as _v
from .._structured import load_section
from .gym_envs import check_env_id
from .spaces import make_space


def _err(name: str, value: Any, what: str) -> ValueError:
    return ValueError(f"{name}: {what}, got {value!r}")


@dataclass
class InnerEnvConfig:
    """The env of a stand-alone inner run (the ``env`` section of ``scripts/train_sac.py``).

    ``id: null`` is the ConfigurableReacher, whose target is a configuration (``configure``);
    any other id is a gymnasium env with flat Box spaces, built by
    ``bilevel_torchrl.envs.make_gym_env`` (e.g. ``Hopper-v5``). Both train with the same
    learner, checkpoints, TensorBoard tags and HuRL options.
    """

    id: str | None = None
    """None: the ConfigurableReacher; else a gymnasium id (``Hopper-v5``, ``HalfCheetah-v5``,
    ...), looked up in gymnasium's registry before any work (an unknown id stops the run with
    an error naming it)."""
    sparse: bool = False
    """ConfigurableReacher only: seed 001's sparse reward (0 within ``success_radius`` of the
    target, -1 elsewhere)."""
    success_radius: float = 0.01
    """ConfigurableReacher only: fingertip-target distance (m) counted as success in
    evaluations (and the sparse reward's radius)."""
    target: tuple[float, float] | None = None
    """ConfigurableReacher only: a fixed target ``[x, y]``; None: Reacher-v5's random target
    at every reset."""
    max_episode_steps: int | None = None
    """Time limit in inner frames (also the length of an evaluation rollout); None: the env's
    own (ConfigurableReacher 50, Hopper-v5 1000). Seed 001's sparse Reacher uses 500."""
    space: Any = None
    """A gymnasium MuJoCo env only: the configuration space that makes its physics
    configurable. A shipped name (``envs.SPACES``: "hopper_physics" = torso mass and friction
    of Hopper-v5, "halfcheetah_friction"), or the space as data: a list of parameters, one
    mapping each, with the keys ``field`` (body_mass, geom_friction, gravity, actuator_gear,
    body_pos, site_pos, joint_qpos), ``low``, ``high`` and, as the field needs them,
    ``target``, ``index``, ``name``, ``noise``, ``limits`` (``envs.Param``; docs/extending.md).
    Checked against ``id``'s model before any work. In a bi-level run the configurator sets
    it; null: not configurable."""
    config: tuple[float, ...] | None = None
    """With ``space``: the configuration the envs run at (one value per parameter, in the
    space's order and units); null: the model's own (nominal) values. Stand-alone runs only
    (in a bi-level run the configurator sets the configuration)."""

    #: What the other fields are checked against: judged first when a config has bad
    #: fields (``_structured.build``).
    CONTEXT_FIELDS = ("id", "space")

    def __post_init__(self) -> None:
        if self.id is not None:
            check_env_id(self.id, "env.id")
        if self.space is not None:
            if self.id is None:
                raise _err("env.space", self.space, "needs a gymnasium env.id (the "
                           "ConfigurableReacher's target is its own configuration)")
            space = make_space(self.space, self.id)
            if not isinstance(self.space, str):  # stored as plain data (checkpoints, resume)
                self.space = [dict(p) for p in self.space]
            if self.config is not None:
                if isinstance(self.config, str) or len(self.config) != space.dim:
                    raise _err("env.config", self.config, f"must be {space.dim} numbers "
                               f"{list(space.names)}")
                arr = space.check(self.config, "env.config")
                for i, p in enumerate(space.params):
                    if not p.low <= arr[i] <= p.high:
                        raise _err("env.config", self.config, f"{p.name} must lie in "
                                   f"[{p.low:g}, {p.high:g}]")
                self.config = tuple(float(x) for x in arr)
        elif self.config is not None:
            raise _err("env.config", self.config, "needs env.space")
        if not isinstance(self.sparse, bool):
            raise _err("env.sparse", self.sparse, "must be a bool")
        r = _v.real("env.success_radius", self.success_radius, low=0.0, low_open=True)
        if math.isinf(r):
            raise _err("env.success_radius", self.success_radius, "must be finite")
        if self.target is not None:
            try:
                x, y = (float(v) for v in self.target)
            except (TypeError, ValueError):
                raise _err("env.target", self.target, "must be null or a pair [x, y]") from None
            if not (math.isfinite(x) and math.isfinite(y)):
                raise _err("env.target", self.target, "must be finite")
            self.target = (x, y)
        if self.max_episode_steps is not None:
            self.max_episode_steps = _v.integer("env.max_episode_steps", self.max_episode_steps, 1)
        if self.id is not None:
            for name, default in (("sparse", False), ("target", None)):
                if getattr(self, name) != default:
                    raise _err(f"env.{name}", getattr(self, name),
                               f"applies to the ConfigurableReacher only (env.id=null), not "
                               f"to env.id={self.id!r}")

    @property
    def is_reacher(self) -> bool:
        """Whether this is the ConfigurableReacher (configurable target)."""
        return self.id is None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> InnerEnvConfig:
        """Build from a (possibly Hydra) mapping through its OmegaConf schema; raises
        ``ConfigError`` (a ValueError) listing every bad or unknown field."""
        return load_section(cls, "env", d)
