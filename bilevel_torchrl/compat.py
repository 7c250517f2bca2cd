"""Older configs in today's layout, and what a resumed run may change.

- :func:`migrate`: renamed keys (:data:`RENAMED_UPPER`, read with a deprecation message) and
  the former layout (``inner: KIND``, ``inner_sharing``, ``envs_per_lane``).
- :func:`check_resume`: a checkpoint's config against a requested one, by the rules of
  :data:`RESUME_FIXED` and :data:`RESUME_ALLOWED`.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

from ._structured import ConfigError
from .envs.spaces import as_data, build_space
from .trainer import TrainerConfig

SHARING = ("shared", "per_lane")  # the former ``inner_sharing`` key, mapped to lane groups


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


def migrate(d: dict, warn: bool = False) -> dict:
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
    "trainer.lanes", "trainer.configurator", "trainer.configurator_args",
    "trainer.eval_episodes", "trainer.reward_scale",
    "trainer.oracle_grid", "trainer.oracle_shifts", "trainer.oracle_every", "trainer.seed",
    "trainer.reference_episodes",  # the grid reference's J (the grid oracle acts on it)
    "trainer.warmup_frames",   # the learner every outer iteration started from
    "trainer.reference_phase_frames",  # the grid reference's J
)
RESUME_ALLOWED = (
    "run_dir", "resume", "inner_init", "device", "overwrite",
    "plugins",                 # given again on the command line (a checkpoint's are never
                               # imported); one it names and the command line lacks stops it
    "executor", "ray",         # where the groups run: a checkpoint resumes under either
    "trainer.outer_iterations", "trainer.keep_checkpoints", "trainer.progress",
    "trainer.tensorboard", "trainer.figure_every", "trainer.max_group_restarts",
    "trainer.final_evaluation",
    "reacher.num_envs", "reacher.device", "sac.num_envs", "sac.device", "sac.seed",  # set by
    "sac.num_threads",                                                   # the factory
    "sac.hurl.mc_path",  # where the offline data lie (a moved copy of the same file)
)


def _canonical_space(d: dict) -> dict:
    """``env.space`` as data whether named or inline, so that a run of a named space resumes
    under the same space written inline (configs/env/*.yaml) and the other way round."""
    env = d.get("env")
    if isinstance(env, Mapping) and env.get("space") is not None:
        try:
            data = as_data(build_space(env["space"]))
        except ValueError:
            return d  # compared as written
        d["env"] = {**env, "space": data}
    return d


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


def check_resume(saved: Mapping, requested,
                 source: str = "the checkpoint") -> list[str]:
    """Raise :class:`ConfigError` listing, with both values, every field that a resumed run
    cannot change and that differs between the checkpoint's config (``saved``) and the
    requested one; returns the changed fields that are allowed. Fields that only one side
    has (written by another version of the code) are not compared."""
    if hasattr(requested, "to_dict"):  # a BilevelConfig
        requested = requested.to_dict()
    # A checkpoint of the older layout (inner: KIND, inner_sharing) is compared in today's.
    saved = dict(saved)
    if isinstance(saved.get("ppo"), Mapping) and "action" not in saved["ppo"]:
        saved["ppo"] = {**saved["ppo"], "action": "continuous"}  # made before the grid head
    old, new = (_leaves(_canonical_space(migrate(dict(d)))) for d in (saved, requested))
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
