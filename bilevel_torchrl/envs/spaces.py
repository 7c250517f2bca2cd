"""The named configuration spaces (``env.space`` in the configs): Reacher's target,
Hopper's torso mass and friction, HalfCheetah's friction; :func:`make_space` builds one
checked against its env's model."""

from __future__ import annotations

import gymnasium as gym

from .config import TARGET_JOINT_LIMIT
from .config_space import ConfigSpace
from .params import Param, _finite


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
