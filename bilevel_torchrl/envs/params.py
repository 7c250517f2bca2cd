"""One dimension of a configuration: :class:`Param`, a named, bounded MuJoCo field (a
body's mass, a geom's sliding friction, a gravity component, an actuator's gear, a body's
or a site's position component, or a joint's position held at reset), and the lookups of
names in a MuJoCo model that :class:`~.config_space.ConfigSpace` resolves them with."""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import gymnasium as gym
import mujoco

#: Parameter kinds and the MuJoCo field each one writes.
KINDS = {
    "body_mass": "model.body_mass[body] (body_inertia scaled with it)",
    "geom_friction": "model.geom_friction[geoms, 0] (sliding friction)",
    "gravity": "model.opt.gravity[index]",
    "actuator_gear": "model.actuator_gear[actuator, 0]",
    "body_pos": "model.body_pos[body, index]",
    "site_pos": "model.site_pos[site, index]",
    "joint_qpos": "data.qpos[joint] held at reset (velocity zeroed)",
}
_OBJ = {"body_mass": mujoco.mjtObj.mjOBJ_BODY, "body_pos": mujoco.mjtObj.mjOBJ_BODY,
        "geom_friction": mujoco.mjtObj.mjOBJ_GEOM, "actuator_gear": mujoco.mjtObj.mjOBJ_ACTUATOR,
        "site_pos": mujoco.mjtObj.mjOBJ_SITE, "joint_qpos": mujoco.mjtObj.mjOBJ_JOINT}
_WHAT = {"body_mass": "body", "body_pos": "body", "geom_friction": "geom",
         "actuator_gear": "actuator", "site_pos": "site", "joint_qpos": "joint"}
_INDEXED = ("gravity", "body_pos", "site_pos")



def _finite(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite real number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Param:
    """One configuration dimension.

    Args:
        kind: one of :data:`KINDS`.
        low, high: bounds (finite, ``low < high``), in the field's units; values are
            clipped to them. ``body_mass`` needs ``low > 0``, ``geom_friction`` ``low >= 0``.
        target: the body, geom, actuator, site or joint name (None for ``gravity``); an
            ``actuator_gear`` also takes the name of the joint its actuator drives (the
            gymnasium suite's actuators are unnamed). For
            ``geom_friction`` also ``"*"`` (every geom) or ``"group:<g>"`` (every geom of
            group g): all of them get the same value, and :meth:`ConfigSpace.read` returns
            their mean.
        index: the component (0, 1, 2 = x, y, z) for ``gravity``, ``body_pos``, ``site_pos``.
        name: the dimension's name; default ``kind[target][index]``.
        noise: std of the Gaussian realization noise (field units), 0 for none.
        limits: the realized (noisy) value is clipped to these; default ``(low, high)``.
            They must contain ``[low, high]``.

    ``joint_qpos`` (a hinge or slide joint) is a state, not a model field: the joint is
    placed at the value, with zero velocity, at every reset (this is how Reacher-v5's
    target, a body on two slide joints, is configured).
    """

    kind: str
    low: float
    high: float
    target: str | None = None
    index: int | None = None
    name: str | None = None
    noise: float = 0.0
    limits: tuple[float, float] | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"Param.kind: must be one of {tuple(KINDS)}, got {self.kind!r}")
        label = self.name or self._default_name()
        low = _finite(f"{label}.low", self.low)
        high = _finite(f"{label}.high", self.high)
        if not low < high:
            raise ValueError(f"{label}: bounds need low < high, got low={low}, high={high}")
        if self.kind == "body_mass" and low <= 0:
            raise ValueError(f"{label}.low: a mass must be > 0, got {low}")
        if self.kind == "geom_friction" and low < 0:
            raise ValueError(f"{label}.low: a friction must be >= 0, got {low}")
        if self.kind == "gravity":
            if self.target is not None:
                raise ValueError(f"{label}.target: gravity has no target, got {self.target!r}")
        elif not isinstance(self.target, str) or not self.target:
            raise ValueError(f"{label}.target: {self.kind} needs a {_WHAT[self.kind]} name, "
                             f"got {self.target!r}")
        if self.kind in _INDEXED:
            if isinstance(self.index, bool) or self.index not in (0, 1, 2):
                raise ValueError(f"{label}.index: {self.kind} needs a component 0, 1 or 2, "
                                 f"got {self.index!r}")
        elif self.index is not None:
            raise ValueError(f"{label}.index: {self.kind} takes no index, got {self.index!r}")
        noise = _finite(f"{label}.noise", self.noise)
        if noise < 0:
            raise ValueError(f"{label}.noise: must be >= 0, got {noise}")
        if self.limits is None:
            limits = (low, high)
        else:
            try:
                lo, hi = self.limits
            except (TypeError, ValueError):
                raise ValueError(f"{label}.limits: must be a pair (low, high), "
                                 f"got {self.limits!r}") from None
            limits = (_finite(f"{label}.limits[0]", lo), _finite(f"{label}.limits[1]", hi))
            if not (limits[0] <= low and high <= limits[1]):
                raise ValueError(f"{label}.limits: {limits} must contain the bounds "
                                 f"[{low}, {high}]")
        for field, val in (("low", low), ("high", high), ("name", label), ("noise", noise),
                           ("limits", limits)):
            object.__setattr__(self, field, val)

    def _default_name(self) -> str:
        s = self.kind if self.target is None else f"{self.kind}[{self.target}]"
        return s if self.index is None else f"{s}[{self.index}]"


def _names(model, obj, n: int) -> list[str]:
    return [mujoco.mj_id2name(model, obj, i) or f"<unnamed {i}>" for i in range(n)]


def _actuator_names(model) -> list[str]:
    """The actuators' names, or for an unnamed one the joint it drives."""
    out = []
    for i in range(model.nu):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
        if not name and model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT,
                                     int(model.actuator_trnid[i, 0]))
        out.append(name or f"<unnamed {i}>")
    return out


def _actuator_of_joint(model, p) -> int:
    """The one actuator that drives joint ``p.target`` (MuJoCo's suite leaves them unnamed)."""
    j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, p.target)
    if j < 0:
        return -1
    ids = [i for i in range(model.nu) if model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
           and model.actuator_trnid[i, 0] == j]
    if len(ids) > 1:
        raise ValueError(f"{p.name}: joint {p.target!r} is driven by {len(ids)} actuators "
                         f"{ids}; name the actuator")
    return ids[0] if ids else -1


def _model_data(target, need_data: bool, what: str):
    """(model, data) of an MjModel, an (MjModel, MjData) pair or a gymnasium MuJoCo env."""
    if isinstance(target, mujoco.MjModel):
        model, data = target, None
    elif isinstance(target, tuple) and len(target) == 2 and \
            isinstance(target[0], mujoco.MjModel):
        model, data = target
    elif isinstance(target, gym.Env) and hasattr(target.unwrapped, "model"):
        model, data = target.unwrapped.model, target.unwrapped.data
    else:
        raise ValueError(f"{what}: needs a mujoco.MjModel, an (MjModel, MjData) pair or a "
                         f"gymnasium MuJoCo env, got {type(target).__name__}")
    if need_data and not isinstance(data, mujoco.MjData):
        raise ValueError(f"{what}: the space has joint_qpos parameters, which live in "
                         f"MjData; pass an (MjModel, MjData) pair or the env")
    return model, data
