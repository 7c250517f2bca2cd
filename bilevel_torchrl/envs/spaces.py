"""Configuration spaces of the configs (``env.space``): a shipped name (Reacher's target,
Hopper's torso mass and friction, HalfCheetah's friction), or a space as data, a list of
parameters (:func:`build_space`); :func:`make_space` builds one checked against its env's
model."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import gymnasium as gym

from .config import TARGET_JOINT_LIMIT
from .config_space import ConfigSpace
from .params import KINDS, Param, _finite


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


#: The keys of one parameter of an inline space (``env.space: [{field: ..., ...}, ...]``):
#: ``field`` is :class:`Param`'s ``kind``, the others its fields of the same name.
PARAM_KEYS = ("field", "low", "high", "target", "index", "name", "noise", "limits")


def build_space(spec, where: str = "env.space") -> ConfigSpace:
    """The space of ``spec``: a name of :data:`SPACES`, or a list of parameters, one mapping
    each (:data:`PARAM_KEYS`; ``field``, ``low`` and ``high`` required), e.g.
    ``[{field: body_mass, target: pole, low: 2.0, high: 10.0}]``. Not yet checked against a
    model (:func:`make_space` is)."""
    if isinstance(spec, str):
        if spec not in SPACES:
            raise ValueError(f"{where}: must be one of {sorted(SPACES)} or a list of "
                             f"parameters ({{field, low, high, ...}}), got {spec!r}")
        return SPACES[spec][0]()
    if isinstance(spec, Mapping) or not isinstance(spec, Sequence) or not spec:
        raise ValueError(f"{where}: must be a space's name or a non-empty list of parameters "
                         f"({{field, low, high, ...}}), got {spec!r}")
    params = []
    for i, item in enumerate(spec):
        at = f"{where}[{i}]"
        if not isinstance(item, Mapping):
            raise ValueError(f"{at}: must be a mapping with keys {list(PARAM_KEYS)}, got {item!r}")
        unknown = sorted(set(item) - set(PARAM_KEYS))
        if unknown:
            raise ValueError(f"{at}: unknown key(s) {unknown}; the keys are {list(PARAM_KEYS)}")
        lacking = [k for k in ("field", "low", "high") if item.get(k) is None]
        if lacking:
            raise ValueError(f"{at}: needs {lacking} (field is one of {list(KINDS)})")
        kw = {k: item[k] for k in PARAM_KEYS[1:] if item.get(k) is not None}
        if "limits" in kw:
            kw["limits"] = tuple(kw["limits"]) if isinstance(kw["limits"], Sequence) \
                and not isinstance(kw["limits"], str) else kw["limits"]
        try:
            params.append(Param(item["field"], **kw))
        except (TypeError, ValueError) as err:
            raise ValueError(f"{at}: {err}") from None
    try:
        return ConfigSpace(params)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def space_label(spec) -> str:
    """A space's name for tables and records: its own name, the name of the shipped space it
    equals (``configs/env/*.yaml`` write theirs inline), else its parameters' names."""
    if isinstance(spec, str):
        return spec
    data = as_data(build_space(spec))
    for name, (build, _) in SPACES.items():
        if as_data(build()) == data:
            return name
    return "+".join(p["name"] for p in data)


def as_data(space: ConfigSpace) -> list[dict]:
    """``space`` as the inline list of :func:`build_space` (what ``configs/env/*.yaml`` hold)."""
    out = []
    for p in space.params:
        d = {"field": p.kind, "low": p.low, "high": p.high, "target": p.target, "index": p.index,
             "name": p.name, "noise": p.noise,
             "limits": None if p.limits == (p.low, p.high) else list(p.limits)}
        out.append({k: x for k, x in d.items() if x is not None})
    return out


def make_space(spec, env_id: str | None = None, where: str = "env.space") -> ConfigSpace:
    """The space of ``spec`` (:func:`build_space`), its names resolved against ``env_id``'s
    model (default: a named space's own env) now, so that a bad space stops a run before any
    work with one line naming the parameter."""
    space = build_space(spec, where)
    own = SPACES[spec][1] if isinstance(spec, str) else None
    if (env_id or own) is None:
        raise ValueError(f"{where}: an inline space needs env.id (the gymnasium env it "
                         f"configures)")
    env = gym.make(env_id or own)
    try:
        if not hasattr(env.unwrapped, "model"):
            raise ValueError(f"{where}: env.id={env_id!r} is not a MuJoCo env (no model to "
                             f"configure)")
        if not isinstance(spec, str):  # the parameter at fault by its place in the list
            for i, p in enumerate(space.params):
                try:
                    ConfigSpace([p]).resolve(env.unwrapped.model)
                except ValueError as err:
                    raise ValueError(f"{where}[{i}]: does not fit env.id={env_id!r}: "
                                     f"{err}") from None
        space.resolve(env.unwrapped.model)
    except ValueError as err:
        if str(err).startswith(where):
            raise
        raise ValueError(f"{where}: {spec!r} does not fit env.id={env_id or own!r}: "
                         f"{err}") from None
    finally:
        env.close()
    return space
