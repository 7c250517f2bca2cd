"""Typed config sections built by OmegaConf from the dataclasses that document them.

Each section's dataclass is its schema (``OmegaConf.structured``). A mapping (a Hydra config
or a plain dict) is merged into it: OmegaConf checks and converts the types (YAML lists
become the tuples the dataclasses hold, ``"4"`` an int where the field is an int, nested
sections their dataclasses), and ``OmegaConf.to_object`` builds the dataclass, whose
``__post_init__`` checks ranges, choices and fields against each other.

OmegaConf stops at its first error; a run should learn every bad field at once. So each
field is merged and built on its own first (the other fields at their defaults), and one
:class:`ConfigError` lists every failure, named by its dotted path, before any work starts.
"""

from __future__ import annotations

import functools
import types
import typing
from collections.abc import Mapping
from dataclasses import fields, is_dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException


class ConfigError(ValueError):
    """A config with bad fields; ``errors`` lists one message per field."""

    def __init__(self, errors: list[str], title: str = "invalid config"):
        self.errors = errors
        super().__init__(f"{title}:\n  - " + "\n  - ".join(errors))


@functools.cache
def schema(cls: type) -> DictConfig:
    """The OmegaConf schema of a config dataclass (merges copy it; it is never changed)."""
    return OmegaConf.structured(cls)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _dataclass_field(cls: type, name: str) -> type | None:
    """The dataclass of a nested section (``sac.hurl``), else None."""
    t = _hints(cls).get(name)
    return t if isinstance(t, type) and is_dataclass(t) else None


def _is_int(cls: type, name: str) -> bool:
    """An ``int`` or ``int | None`` field."""
    t = _hints(cls).get(name)
    if typing.get_origin(t) in (typing.Union, types.UnionType):
        return set(typing.get_args(t)) == {int, type(None)}
    return t is int


def _integral(cls: type, name: str, value: Any) -> Any:
    # Hydra reads ``1e5`` as a float; an int field takes an integral float as that int.
    if isinstance(value, float) and value.is_integer() and _is_int(cls, name):
        return int(value)
    return value


def make(cls: type, values: Mapping):
    """The dataclass ``cls`` of ``values`` merged into its schema (raises on the first error)."""
    return OmegaConf.to_object(OmegaConf.merge(schema(cls), dict(values)))


def _first_line(err: Exception) -> str:
    return str(err).splitlines()[0] if str(err) else type(err).__name__


def _in_section(section: str, msg: str) -> str:
    # A dataclass message that names its field ("env.target: ...") is not prefixed again.
    return msg if msg.startswith(f"{section}.") else f"{section}: {msg}"


def _strip(msg: str) -> str:
    # "PPOConfig.lr: must be > 0, got -1" -> "must be > 0, got -1" (the caller names the field)
    head, sep, tail = msg.partition(": ")
    return tail if sep and " " not in head else msg


def build(cls: type, section: str, d: Any, errors: list[str]):
    """The dataclass ``cls`` of the mapping ``d`` (section ``section`` of a config), or None
    with one message per bad field appended to ``errors``."""
    if d is None:
        d = {}
    if isinstance(d, DictConfig):
        d = OmegaConf.to_container(d, resolve=True)
    if isinstance(d, cls):
        return d
    if not isinstance(d, Mapping):
        errors.append(f"{section}: must be a mapping of fields, got {d!r}")
        return None
    known = [f.name for f in fields(cls)]
    for k in sorted(set(d) - set(known), key=str):
        errors.append(f"{section}.{k}: unknown field (known: {', '.join(sorted(known))})")
    before = len(errors)
    values, nested = {}, {}
    for k, val in d.items():
        if k not in known:
            continue
        sub = _dataclass_field(cls, k)
        if sub is not None and not isinstance(val, sub):
            nested[k] = build(sub, f"{section}.{k}", val, errors)
            continue
        val = _integral(cls, k, val)
        try:  # its type, alone
            OmegaConf.merge(schema(cls), {k: val})
        except OmegaConfBaseException as err:
            key = getattr(err, "full_key", None) or k
            errors.append(f"{section}.{key}: {_first_line(err)}")
            continue
        values[k] = val
    nested = {k: obj for k, obj in nested.items() if obj is not None}
    whole = None
    if len(errors) == before:
        try:
            return make(cls, {**values, **nested})
        except (ValueError, TypeError, OmegaConfBaseException) as err:
            whole = _first_line(err)
    # Which values: each field on its own (the others at their defaults); a field that fails
    # alone only for want of another's given value (``env.config`` needs ``env.space``, a
    # batch a multiple of ``num_envs``) is retried among the fields that passed.
    bad = []
    for k, val in values.items():
        try:
            make(cls, {k: val})
        except (ValueError, TypeError, OmegaConfBaseException):
            bad.append(k)
    good = {k: val for k, val in values.items() if k not in bad}
    try:
        make(cls, {**good, **nested})
    except (ValueError, TypeError, OmegaConfBaseException) as err:  # among the good ones
        errors.append(_in_section(section, _first_line(err)))
        return None
    for k in bad:
        try:
            make(cls, {**good, **nested, k: values[k]})
        except (ValueError, TypeError, OmegaConfBaseException) as err:
            errors.append(f"{section}.{k}: {_strip(_first_line(err))}")
    if len(errors) == before and whole is not None:  # fine one by one, not together
        errors.append(_in_section(section, whole))
    return None


def load_section(cls: type, section: str, d: Any):
    """:func:`build` of one section on its own; raises :class:`ConfigError`."""
    errors: list[str] = []
    obj = build(cls, section, d, errors)
    if errors:
        raise ConfigError(errors)
    return obj


def build_sections(d: Mapping, sections: Mapping[str, type], errors: list[str],
                   top: Mapping[str, type] | None = None,
                   ignore: tuple[str, ...] = ()) -> dict[str, Any]:
    """Every section of a whole config: ``{name: dataclass instance or None}``, with every
    bad field of every section, and every unknown top-level key, appended to ``errors``.
    ``top`` names the top-level keys that are not sections (checked by the caller);
    ``ignore`` the sections of another script that shares the same config files."""
    known = set(sections) | set(top or {}) | set(ignore)
    for k in sorted(set(d) - known, key=str):
        errors.append(f"{k}: unknown field (known: {', '.join(sorted(known - set(ignore)))})")
    return {name: build(cls, name, d.get(name), errors) for name, cls in sections.items()}
