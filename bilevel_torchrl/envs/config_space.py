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

import mujoco
import numpy as np
import torch

from ..objective import change_cost
from .params import (
    _OBJ,
    _WHAT,
    KINDS,
    Param,
    _actuator_names,
    _actuator_of_joint,
    _finite,
    _model_data,
    _names,
)

__all__ = ["KINDS", "ConfigSpace", "Param"]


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
