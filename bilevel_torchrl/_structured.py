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
import itertools
import types
import typing
from collections.abc import Mapping
from dataclasses import fields, is_dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

MAX_COUNT = 10**9  # = _validate.MAX_COUNT (a sibling module: not imported here)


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


def _scalar_types(cls: type, name: str) -> set:
    """The scalar types a field takes (``int | None`` -> {int}); empty for containers."""
    t = _hints(cls).get(name)
    args = typing.get_args(t) if typing.get_origin(t) in (typing.Union, types.UnionType) else (t,)
    return {a for a in args if a in (int, float, bool, str)}


def _coerce(cls: type, name: str, value: Any) -> Any:
    """What OmegaConf would not convert as the dataclass means it, or would convert too
    freely: Hydra reads ``1e5`` as a float (an int field takes it as that int) and ``-3`` as
    an int (a ``float | str`` field takes it as -3.0); a bool field takes only true or
    false, a string field only a string (OmegaConf would make 1 or "yes" a bool, 0 "0")."""
    kinds = _scalar_types(cls, name)
    if isinstance(value, float) and value.is_integer() and kinds == {int}:
        if abs(value) > MAX_COUNT:  # 1e308 is not a count: named as given
            raise ValueError(f"must be <= {MAX_COUNT}, got {value!r}")
        return int(value)
    if isinstance(value, int) and not isinstance(value, bool) and float in kinds \
            and int not in kinds:
        return float(value)
    if value is not None and kinds == {bool} and not isinstance(value, bool):
        raise ValueError(f"must be true or false, got {value!r}")
    if value is not None and kinds == {str} and not isinstance(value, str):
        raise ValueError(f"must be a string, got {value!r}")
    return value


def make(cls: type, values: Mapping):
    """The dataclass ``cls`` of ``values`` merged into its schema (raises on the first error)."""
    return OmegaConf.to_object(OmegaConf.merge(schema(cls), dict(values)))


def _first_line(err: Exception) -> str:
    return str(err).splitlines()[0] if str(err) else type(err).__name__


def _in_section(section: str, msg: str) -> str:
    # A dataclass message that names its field ("env.target: ...") is not prefixed again.
    return msg if msg.startswith(f"{section}.") else f"{section}: {msg}"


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
        try:  # its type, alone
            val = _coerce(cls, k, val)
            OmegaConf.merge(schema(cls), {k: val})
        except OmegaConfBaseException as err:  # (its ValidationError is a ValueError too)
            key = getattr(err, "full_key", None) or k
            errors.append(f"{section}.{key}: {_first_line(err)}")
            continue
        except ValueError as err:
            errors.append(f"{section}.{k}: {err}")
            continue
        values[k] = val
    nested = {k: obj for k, obj in nested.items() if obj is not None}
    whole = None
    if len(errors) == before:
        try:
            return make(cls, {**values, **nested})
        except (ValueError, TypeError, OmegaConfBaseException) as err:
            whole = _first_line(err)
    _diagnose(cls, section, values, nested, errors, whole)
    return None


def _diagnose(cls, section: str, values: dict, nested: dict, errors: list[str],
              whole: str | None) -> None:
    """Which of a section's values are bad. A set of good ones grows from the defaults: a
    field joins it when the dataclass accepts it beside the fields already there, alone or
    with one other pending field (``upper.low`` and ``upper.high`` come as a pair), the
    dataclass's ``CONTEXT_FIELDS`` first (the box that ``max_shift`` and ``start_config``
    are checked against, the env that ``env.config`` is). What cannot join is reported,
    each with the error it gives beside the good fields."""
    good: dict = {}

    def error(extra: dict) -> str | None:
        try:
            make(cls, {**good, **nested, **extra})
        except (ValueError, TypeError, OmegaConfBaseException) as err:
            return _first_line(err)
        return None

    base = error({})
    if base is not None:  # the defaults with the nested sections: nothing to grow from
        errors.append(_in_section(section, base))
        return
    pending = dict(values)

    def grow(keys) -> None:
        grew = True
        while grew:
            grew = False
            for k in [k for k in keys if k in pending]:
                if error({k: pending[k]}) is None:
                    good[k] = pending.pop(k)
                    grew = True
            if not grew:
                for a, b in itertools.combinations([k for k in keys if k in pending], 2):
                    if a in pending and b in pending and \
                            error({a: pending[a], b: pending[b]}) is None:
                        good[a], good[b] = pending.pop(a), pending.pop(b)
                        grew = True

    # The fields others are checked against first, so that a value that only fits the
    # defaults (weights for the default 2-D box) cannot crowd out the box it belongs to.
    grow(getattr(cls, "CONTEXT_FIELDS", ()))
    grow(list(values))
    before = len(errors)
    ctx = {k: pending.pop(k) for k in getattr(cls, "CONTEXT_FIELDS", ()) if k in pending}
    if len(ctx) > 1:  # bad together (high below low): one error, from the dataclass
        errors.append(_named(section, next(iter(ctx)), error(ctx) or "rejected together"))
    else:
        pending.update(ctx)
    for k, val in pending.items():
        errors.append(_named(section, k, error({k: val}) or "rejected with the others"))
    if len(errors) == before and whole is not None:  # fine one by one, not together
        errors.append(_in_section(section, whole))


def _named(section: str, field: str, msg: str) -> str:
    """``section.field: msg``, or the field the dataclass's message names
    ("frames_per_batch: must be a multiple of num_envs=20, got 50" is frames_per_batch's)."""
    head, sep, tail = msg.partition(": ")
    if sep and " " not in head and "/" not in head:
        return f"{section}.{head.rsplit('.', 1)[-1]}: {tail}"
    return f"{section}.{field}: {msg}"


def load_section(cls: type, section: str, d: Any):
    """:func:`build` of one section on its own; raises :class:`ConfigError`."""
    errors: list[str] = []
    obj = build(cls, section, d, errors)
    if errors:
        raise ConfigError(errors)
    return obj


def build_sections(d: Mapping, sections: Mapping[str, type], errors: list[str],
                   top: tuple[str, ...] = (),
                   ignore: tuple[str, ...] = ()) -> dict[str, Any]:
    """Every section of a whole config: ``{name: dataclass instance or None}``, with every
    bad field of every section, and every unknown top-level key, appended to ``errors``.
    ``top`` names the top-level keys that are not sections (checked by the caller);
    ``ignore`` the sections of another script that shares the same config files."""
    known = set(sections) | set(top) | set(ignore)
    for k in sorted(set(d) - known, key=str):
        errors.append(f"{k}: unknown field (known: {', '.join(sorted(known - set(ignore)))})")
    return {name: build(cls, name, d.get(name), errors) for name, cls in sections.items()}


def field_names(cls: type, prefix: str = "") -> list[str]:
    """Every field of a config dataclass as a dotted name, nested sections walked."""
    out = []
    for f in fields(cls):
        sub = _dataclass_field(cls, f.name)
        out += field_names(sub, f"{prefix}{f.name}.") if sub else [f"{prefix}{f.name}"]
    return out


def unknown_keys(overrides: list[str], known: list[str], also: tuple[str, ...] = ()) -> list[str]:
    """A message for each command-line override whose key is no config field, naming the
    nearest valid one (Hydra's own error names neither). ``+key=...`` (an added key),
    ``hydra.*`` and config groups (``also``) are left to Hydra; so are flags."""
    import difflib

    names = set(known) | set(also)
    sections = {n.rsplit(".", 1)[0] for n in known if "." in n}
    out = []
    for o in overrides:
        if o.startswith(("-", "+", "~")) or "=" not in o:
            continue
        key = o.split("=", 1)[0]
        if key in names or key in sections or key.startswith("hydra."):
            continue
        near = difflib.get_close_matches(key, sorted(names), n=1, cutoff=0.6)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        out.append(f"{key}: not a config field{hint}; docs/config.md lists them")
    return out


def override_errors(overrides: list[str], cls: type) -> list[str]:
    """A message, naming the field, for each command-line override that Hydra would refuse
    with a traceback-like error of its own (exit 1): a value its grammar cannot read, and a
    mapping given to a field that is not one (or a list to a mapping), which it cannot
    merge. The scripts print them and exit 2 before Hydra starts."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    types = _field_types(cls)
    mapping = {n for n, t in types.items() if "dict" in t or "Mapping" in t}
    parser = OverridesParser.create()
    out = []
    for o in overrides:
        if o.startswith("-") or "=" not in o:
            continue
        key = o.split("=", 1)[0].lstrip("+~")
        try:
            (ov,) = parser.parse_overrides([o])
            value = ov.value()
        except HydraException as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            out.append(f"{key}: cannot read the override {o!r}: {first}")
            continue
        if key not in types:
            continue
        if isinstance(value, dict) and key not in mapping:
            out.append(f"{key}: must not be a mapping, got {o.split('=', 1)[1]}")
        elif isinstance(value, list) and key in mapping:
            out.append(f"{key}: must be a mapping, got {o.split('=', 1)[1]}")
    return out


def _field_types(cls: type, prefix: str = "") -> dict[str, str]:
    """Every field's dotted name and its annotation, as written."""
    out = {}
    for f in fields(cls):
        sub = _dataclass_field(cls, f.name)
        if sub:
            out.update(_field_types(sub, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = str(f.type)
    return out
