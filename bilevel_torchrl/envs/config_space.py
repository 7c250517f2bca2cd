"""Configuration spaces: named, bounded MuJoCo model parameters, and a wrapper that makes
any gymnasium MuJoCo env configurable through one.

A :class:`Param` is one dimension of a configuration: a MuJoCo field (a body's mass, a
geom's sliding friction, a gravity component, an actuator's gear, a body's or a site's
position component, or a joint's position held at reset) with bounds ``[low, high]``.
A :class:`ConfigSpace` is an ordered tuple of them: a d-dimensional configuration.

Conventions:

- Values are absolute, in the field's own units (kg, friction coefficient, m/s^2, gear,
  m, the joint's unit). The model's own values, the nominal configuration, are read with
  :meth:`ConfigSpace.nominal` (``ConfigurableMujocoEnv.nominal`` keeps them as the env was
  built). A relative configuration (say a mass factor) is ``nominal * factor``.
- Applying a configuration clips each value to its bounds, then optionally adds Gaussian
  realization noise (``Param.noise``, a std in the field's units, drawn from a generator
  the caller passes, so the env's own random streams do not move) and clips the noisy
  value to ``Param.limits`` (default: the bounds). What :meth:`ConfigSpace.read` returns
  is the realized value, read back from MuJoCo.
- Names are resolved against the model by name (``mujoco.mj_name2id``); a bad name, a bad
  shape or a non-finite value raises ValueError naming it, and nothing is written: every
  value and name is checked before the first write.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import gymnasium as gym
import mujoco
import numpy as np
import torch

from ..objective import change_cost
from .config import TARGET_JOINT_LIMIT

__all__ = [
    "KINDS",
    "SPACES",
    "make_space",
    "REACHER_RESET_NOISE",
    "ConfigSpace",
    "ConfigurableMujocoEnv",
    "Param",
    "halfcheetah_friction_space",
    "hopper_physics_space",
    "reacher_target_space",
]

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

#: Reacher-v5's reset noise (qpos uniform +-0.1, qvel uniform +-0.005): with it,
#: ConfigurableMujocoEnv draws a held reset exactly as ConfigurableReacher does.
REACHER_RESET_NOISE = (0.1, 0.005)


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


class ConfigSpace:
    """A d-dimensional configuration: an ordered tuple of :class:`Param`.

    ``dim``, ``names``, ``low``, ``high`` and ``noise`` (float64 tensors of shape
    ``(dim,)``) describe it; :meth:`apply` writes a configuration into a MuJoCo model (and
    data, for ``joint_qpos``), :meth:`read` reads the realized one back, :meth:`cost` is
    the cost of a change.
    """

    def __init__(self, params):
        params = tuple(params)
        if not params:
            raise ValueError("ConfigSpace.params: needs at least one Param")
        for i, p in enumerate(params):
            if not isinstance(p, Param):
                raise ValueError(f"ConfigSpace.params[{i}]: must be a Param, got {p!r}")
        names = [p.name for p in params]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"ConfigSpace.params: duplicate names {dup}")
        self.params = params
        self.names = tuple(names)
        self.dim = len(params)
        self.low = torch.tensor([p.low for p in params], dtype=torch.float64)
        self.high = torch.tensor([p.high for p in params], dtype=torch.float64)
        self.noise = torch.tensor([p.noise for p in params], dtype=torch.float64)
        self._lo = self.low.numpy().copy()
        self._hi = self.high.numpy().copy()
        self._lim = np.array([p.limits for p in params], dtype=np.float64).reshape(-1, 2)
        self._has_state = any(p.kind == "joint_qpos" for p in params)

    def __repr__(self) -> str:
        dims = ", ".join(f"{p.name} in [{p.low:g}, {p.high:g}]" for p in self.params)
        return f"ConfigSpace({dims})"

    @property
    def has_state(self) -> bool:
        """True when some parameter is a ``joint_qpos`` (held at reset)."""
        return self._has_state

    # ---------------------------------------------------------------- resolution
    def _resolve_one(self, model, p: Param):
        if p.kind == "gravity":
            return None
        obj = _OBJ[p.kind]
        if p.kind == "geom_friction" and p.target == "*":
            return np.arange(model.ngeom)
        if p.kind == "geom_friction" and p.target.startswith("group:"):
            g = p.target[len("group:"):]
            if not g.lstrip("-").isdigit():
                raise ValueError(f"{p.name}: geom group must be 'group:<int>', got {p.target!r}")
            ids = np.flatnonzero(model.geom_group == int(g))
            if ids.size == 0:
                raise ValueError(f"{p.name}: no geom in group {g}; the model's groups are "
                                 f"{sorted(set(model.geom_group.tolist()))}")
            return ids
        i = mujoco.mj_name2id(model, obj, p.target)
        if i < 0 and p.kind == "actuator_gear":
            i = _actuator_of_joint(model, p)
        if i < 0:
            if p.kind == "actuator_gear":
                raise ValueError(f"{p.name}: no actuator named {p.target!r}, nor one joint "
                                 f"driven by it, in the model; valid names: "
                                 f"{_actuator_names(model)}")
            n = {"body": model.nbody, "geom": model.ngeom, "actuator": model.nu,
                 "site": model.nsite, "joint": model.njnt}[_WHAT[p.kind]]
            extra = " (or '*', 'group:<g>')" if p.kind == "geom_friction" else ""
            raise ValueError(f"{p.name}: no {_WHAT[p.kind]} named {p.target!r} in the model; "
                             f"valid names{extra}: {_names(model, obj, n)}")
        if p.kind == "geom_friction":
            return np.array([i])
        if p.kind == "joint_qpos":
            jtype = int(model.jnt_type[i])
            if jtype not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ValueError(f"{p.name}: joint {p.target!r} is {mujoco.mjtJoint(jtype).name}; "
                                 f"joint_qpos needs a hinge or slide joint")
            return (int(model.jnt_qposadr[i]), int(model.jnt_dofadr[i]))
        return i

    def resolve(self, model) -> list:
        """The MuJoCo ids of every parameter; ValueError on a bad name or overlapping fields."""
        ids = [self._resolve_one(model, p) for p in self.params]
        seen: dict = {}
        for p, r in zip(self.params, ids, strict=True):
            if p.kind == "geom_friction":
                keys = [("geom_friction", int(g)) for g in r]
            elif p.kind == "joint_qpos":
                keys = [("qpos", r[0])]
            else:
                keys = [(p.kind, r, p.index)]
            for k in keys:
                if k in seen:
                    raise ValueError(f"{p.name}: writes the same MuJoCo field as {seen[k]}")
                seen[k] = p.name
        return ids

    # ------------------------------------------------------------------ values
    def check(self, values, name: str = "values") -> np.ndarray:
        """``values`` as a finite float64 array of shape ``(dim,)``, or ValueError naming it."""
        if isinstance(values, torch.Tensor):
            values = values.detach().cpu().numpy()
        try:
            arr = np.array(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: must be {self.dim} numbers {list(self.names)}, "
                             f"got {values!r}") from None
        if arr.shape != (self.dim,):
            raise ValueError(f"{name}: must have shape ({self.dim},), one value per parameter "
                             f"{list(self.names)}, got shape {arr.shape}: {values!r}")
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{name}[{i}] ({self.names[i]}): must be finite, got {arr[i]}")
        return arr

    def clip(self, values) -> np.ndarray:
        """``values`` checked and clipped to the bounds."""
        return np.clip(self.check(values), self._lo, self._hi)

    def realize(self, values, rng: np.random.Generator | None = None) -> tuple[np.ndarray,
                                                                                np.ndarray]:
        """``(ideal, realized)``: the values clipped to the bounds, then (with ``rng``)
        perturbed by the parameters' noise and clipped to their limits. Writes nothing."""
        ideal = self.clip(values)
        real = ideal.copy()
        if rng is not None and bool((self.noise > 0).any()):
            if not isinstance(rng, np.random.Generator):
                raise ValueError(f"rng: must be a numpy Generator or None, got {rng!r}")
            real = ideal + rng.normal(0.0, 1.0, size=self.dim) * self.noise.numpy()
            real = np.clip(real, self._lim[:, 0], self._lim[:, 1])
        return ideal, real

    # --------------------------------------------------------------- model I/O
    def apply(self, target, values, rng: np.random.Generator | None = None) -> np.ndarray:
        """Write ``values`` (clipped, with noise when ``rng`` is given) into ``target``.

        ``target`` is an MjModel, an (MjModel, MjData) pair or a gymnasium MuJoCo env.
        Model fields take effect at the next ``mj_step`` (MuJoCo's derived constants are
        recomputed when one changes); ``joint_qpos`` parameters set
        the joint's position and zero its velocity now (``mj_forward`` is then called).
        Returns the realized values. Everything is checked before anything is written.
        """
        model, data = _model_data(target, self._has_state, "ConfigSpace.apply")
        ids = self.resolve(model)
        _, real = self.realize(values, rng)
        self._write_model(model, ids, real)
        if self._has_state:
            self._write_state(data.qpos, data.qvel, ids, real)
            mujoco.mj_forward(model, data)
        return real

    def _write_model(self, model, ids, values) -> None:
        # Only the fields that change are written, and then MuJoCo's derived constants
        # (body_subtreemass, the invweights, actuator_acc0...) are recomputed with
        # mj_setConst on scratch data, so that the env's own data keeps its state.
        now = self._read_model(model, ids)
        changed = False
        for p, r, v, old_v in zip(self.params, ids, values, now, strict=True):
            if p.kind == "joint_qpos" or (v == old_v and (p.kind != "geom_friction" or
                                                           (model.geom_friction[r, 0] == v).all())):
                continue
            changed = True
            if p.kind == "body_mass":
                old = float(model.body_mass[r])
                if old > 0:  # a uniform density change: the inertia scales with the mass
                    model.body_inertia[r] *= v / old
                model.body_mass[r] = v
            elif p.kind == "geom_friction":
                model.geom_friction[r, 0] = v
            elif p.kind == "gravity":
                model.opt.gravity[p.index] = v
            elif p.kind == "actuator_gear":
                model.actuator_gear[r, 0] = v
            elif p.kind == "body_pos":
                model.body_pos[r, p.index] = v
            elif p.kind == "site_pos":
                model.site_pos[r, p.index] = v
        if changed:
            mujoco.mj_setConst(model, mujoco.MjData(model))

    def _write_state(self, qpos, qvel, ids, values) -> None:
        for p, r, v in zip(self.params, ids, values, strict=True):
            if p.kind == "joint_qpos":
                qpos[r[0]] = v
                qvel[r[1]] = 0.0

    def read(self, target) -> np.ndarray:
        """The configuration held by ``target`` (float64, shape ``(dim,)``), read from MuJoCo."""
        model, data = _model_data(target, self._has_state, "ConfigSpace.read")
        ids = self.resolve(model)
        out = self._read_model(model, ids)
        for k, (p, r) in enumerate(zip(self.params, ids, strict=True)):
            if p.kind == "joint_qpos":
                out[k] = data.qpos[r[0]]
        return out

    def _read_model(self, model, ids) -> np.ndarray:
        out = np.full(self.dim, np.nan)
        for k, (p, r) in enumerate(zip(self.params, ids, strict=True)):
            if p.kind == "body_mass":
                out[k] = model.body_mass[r]
            elif p.kind == "geom_friction":
                out[k] = model.geom_friction[r, 0].mean()
            elif p.kind == "gravity":
                out[k] = model.opt.gravity[p.index]
            elif p.kind == "actuator_gear":
                out[k] = model.actuator_gear[r, 0]
            elif p.kind == "body_pos":
                out[k] = model.body_pos[r, p.index]
            elif p.kind == "site_pos":
                out[k] = model.site_pos[r, p.index]
        return out

    def nominal(self, target) -> np.ndarray:
        """The model's own values (:meth:`read` of an unconfigured model)."""
        return self.read(target)

    # -------------------------------------------------------------------- cost
    def cost(self, delta: torch.Tensor, lambda_cost: float, weights=None) -> torch.Tensor:
        """``lambda_cost * ||weights * delta||_2`` over the last dimension (size ``dim``).

        ``weights`` (``dim`` finite numbers >= 0) put the dimensions' units on one scale;
        None is :func:`bilevel_torchrl.objective.change_cost`.
        """
        if not isinstance(delta, torch.Tensor):
            raise ValueError(f"delta: must be a torch.Tensor, got {type(delta).__name__}")
        if delta.ndim < 1 or delta.shape[-1] != self.dim:
            raise ValueError(f"delta: must have shape [..., {self.dim}] {list(self.names)}, "
                             f"got {list(delta.shape)}")
        lam = _finite("lambda_cost", lambda_cost)
        if lam < 0:
            raise ValueError(f"lambda_cost: must be >= 0, got {lam}")
        if weights is None:
            return change_cost(delta, lam)
        w = self.check(weights, "weights")
        if (w < 0).any():
            i = int(np.flatnonzero(w < 0)[0])
            raise ValueError(f"weights[{i}] ({self.names[i]}): must be >= 0, got {w[i]}")
        wt = torch.as_tensor(w, dtype=delta.dtype if delta.is_floating_point() else None,
                             device=delta.device)
        return change_cost(delta * wt, lam)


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


# ------------------------------------------------------------------- example spaces
def reacher_target_space(bounds: float = 0.25, noise: float = 0.0) -> ConfigSpace:
    """Reacher-v5's target ``(x, y)`` in ``[-bounds, bounds]^2``, as ConfigurableReacher.

    Two ``joint_qpos`` parameters on the target's slide joints ``target_x``, ``target_y``
    (their qpos is the target's position); a noisy target is clipped to the joints' range
    +-0.27 m. Use with ``ConfigurableMujocoEnv(gym.make("Reacher-v5"), space,
    reset_noise=REACHER_RESET_NOISE)`` for ConfigurableReacher's dynamics and draws.
    """
    b = _finite("bounds", bounds)
    if not 0 < b <= TARGET_JOINT_LIMIT:
        raise ValueError(f"bounds: must be in (0, {TARGET_JOINT_LIMIT}], got {bounds!r}")
    lim = (-TARGET_JOINT_LIMIT, TARGET_JOINT_LIMIT)
    return ConfigSpace([Param("joint_qpos", -b, b, target=j, name=j, noise=noise, limits=lim)
                        for j in ("target_x", "target_y")])


def hopper_physics_space() -> ConfigSpace:
    """Hopper-v5's torso mass and floor friction.

    - ``torso_mass`` in [1.5, 7.5] kg (nominal 3.665 kg: about 0.4x to 2x).
    - ``friction`` in [0.3, 2.0]: the sliding friction of every geom. MuJoCo gives a
      contact the larger friction of its two geoms, so the friction of the contacts with
      the floor is set by setting all geoms; the nominal geoms have 1.0 (floor), 0.9
      (torso, thigh, leg) and 2.0 (foot), so the foot's contacts have 2.0 nominally.
    """
    return ConfigSpace([Param("body_mass", 1.5, 7.5, target="torso", name="torso_mass"),
                        Param("geom_friction", 0.3, 2.0, target="*", name="friction")])


def halfcheetah_friction_space() -> ConfigSpace:
    """HalfCheetah-v5's ground friction: ``friction`` in [0.1, 1.2], the sliding friction
    of every geom (nominal 0.4 for all of them, floor included)."""
    return ConfigSpace([Param("geom_friction", 0.1, 1.2, target="*", name="friction")])


#: The named configuration spaces (``env.space`` in the configs) and the env each is for.
SPACES = {
    "hopper_physics": (hopper_physics_space, "Hopper-v5"),
    "halfcheetah_friction": (halfcheetah_friction_space, "HalfCheetah-v5"),
}


def make_space(name: str, env_id: str | None = None, where: str = "env.space") -> ConfigSpace:
    """The named space, its names resolved against ``env_id``'s model (default: the space's
    own env) now, so that a bad space stops a run before any work."""
    if not isinstance(name, str) or name not in SPACES:
        raise ValueError(f"{where}: must be one of {sorted(SPACES)} (or null), got {name!r}")
    build, own = SPACES[name]
    space = build()
    env = gym.make(env_id or own)
    try:
        space.resolve(env.unwrapped.model)
    except ValueError as err:
        raise ValueError(f"{where}: {name!r} does not fit env.id={env_id or own!r}: {err}") from None
    finally:
        env.close()
    return space
