"""A user's own code in a run: plugin modules, and the registries they add to.

A *plugin* is a Python module named by the top-level ``plugins: [module, ...]`` of a config
(or ``--plugin`` of the evaluation scripts). :func:`load` imports it before the config is
checked, in the driver and in every Ray actor. At import, a plugin may

- register gymnasium envs (gymnasium's own ``gymnasium.register``),
- add a configurator or a teacher with :func:`register_configurator`
  (``trainer.configurator: <name>``), or make a class reachable as
  ``trainer.configurator: "module:Class"``,
- add a lower level with :func:`register_lower_level` (``inner.kind: <name>``).

The protocols are in docs/extending.md.

Plugins never come from a file a run reads: a module is imported only when this process's
command line or Python call names it. A checkpoint's stored ``plugins`` and
``trainer.configurator`` are compared with those given (:func:`missing`), never imported
(docs/security.md).
"""

from __future__ import annotations

import importlib
import os
import re
import sys
from collections.abc import Callable, Iterable, Mapping

from ._structured import ConfigError

#: Configurators and teachers added by plugins: name -> factory(**kwargs) (docs/extending.md).
CONFIGURATORS: dict[str, Callable] = {}
#: Lower levels added by plugins: name -> build(cfg, index) -> the lanes of group ``index``.
LOWER_LEVELS: dict[str, Callable] = {}

_MODULE = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")
_SPEC = re.compile(r"([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*):([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)")
_NAME = re.compile(r"[A-Za-z_][\w\-]*")
_LOADED: dict[str, str | None] = {}  # module -> the folder it was found under (for Ray actors)


def is_spec(value) -> bool:
    """Whether ``value`` is a ``"module:Class"`` reference."""
    return isinstance(value, str) and _SPEC.fullmatch(value) is not None


def check_names(value, where: str = "plugins") -> tuple[str, ...]:
    """``value`` as a tuple of module names (a list of dotted names; checked, not imported)."""
    if value is None:
        return ()
    if isinstance(value, str) or not isinstance(value, Iterable):
        raise ValueError(f"{where}: must be a list of module names, got {value!r}")
    out = tuple(value)
    for i, m in enumerate(out):
        if not isinstance(m, str) or not _MODULE.fullmatch(m):
            raise ValueError(f"{where}[{i}]: must be a dotted module name (a.b.c), got {m!r}")
    return out


def requested(raw: Mapping) -> tuple[str, ...]:
    """The modules a config (a plain mapping) names: its ``plugins``, and the module of a
    ``trainer.configurator: "module:Class"``."""
    mods = list(check_names(raw.get("plugins")))
    kind = (raw.get("trainer") or {}).get("configurator") \
        if isinstance(raw.get("trainer"), Mapping) else None
    if is_spec(kind):
        m = kind.split(":", 1)[0]
        if m not in mods:
            mods.append(m)
    return tuple(mods)


def _root(module) -> str | None:
    """The sys.path folder ``module`` was imported from (None: a built-in or a namespace)."""
    f = getattr(module, "__file__", None)
    if not f:
        return None
    d = os.path.dirname(os.path.abspath(f))
    for _ in module.__name__.split(".")[1:] + (["x"] if f.endswith("__init__.py") else []):
        d = os.path.dirname(d)
    return d


def load(names: Iterable[str], where: str = "plugins", paths: Iterable[str] = ()) -> tuple[str, ...]:
    """Import each module of ``names`` (in order, once), from ``sys.path``, the working
    directory (as ``python -m`` does) and ``paths`` (the folders a driver found them in, for a
    Ray actor). Raises :class:`ConfigError` naming a module that cannot be imported."""
    names = check_names(list(names), where)
    extra = [os.path.abspath(p) for p in paths]
    for d in [*extra, os.getcwd()]:
        if d not in sys.path:
            sys.path.append(d)
    errors = []
    for i, name in enumerate(names):
        if name in _LOADED:
            continue
        try:
            mod = importlib.import_module(name)
        except Exception as err:  # the plugin's own error, reported as the config's
            errors.append(f"{where}[{i}]: cannot import {name!r} ({type(err).__name__}: "
                          f"{str(err).splitlines()[0] if str(err) else ''})")
            continue
        _LOADED[name] = _root(mod)
    if errors:
        raise ConfigError(errors)
    return names


def loaded() -> tuple[str, ...]:
    """The modules :func:`load` imported in this process."""
    return tuple(_LOADED)


def search_paths(names: Iterable[str]) -> tuple[str, ...]:
    """The folders ``names`` (loaded here) were imported from: what a Ray actor adds to its
    ``sys.path`` before it loads them."""
    return tuple(dict.fromkeys(p for n in names if (p := _LOADED.get(n))))


def missing(saved: Mapping, given: Iterable[str]) -> list[str]:
    """The modules a checkpoint's config ``saved`` names that ``given`` (this process's
    command line) does not: such a run cannot be rebuilt without them, and nothing named
    in a file is imported."""
    given = set(given)
    try:
        need = requested(saved)
    except ValueError:
        return []  # reported when the config is checked
    return [m for m in need if m not in given]


def missing_message(where: str, mods: list[str], flag: str = "plugins=") -> str:
    """The one line that stops a run needing plugins not named on the command line."""
    return (f"{where} names the plugin module(s) {mods}, which are never imported from a "
            f"file; name them on the command line ({flag}{','.join(mods)})")


def resolve(spec: str, where: str):
    """The attribute ``Class`` of ``"module:Class"``, from a module :func:`load` imported
    in this process (never one it did not)."""
    if not is_spec(spec):
        raise ConfigError([f"{where}: must be 'module:Class', got {spec!r}"])
    mod, attr = spec.split(":", 1)
    if mod not in _LOADED:
        raise ConfigError([f"{where}: {spec!r}: the module {mod!r} is not loaded, and a module "
                           f"is imported only when the command line names it (plugins=[{mod}] "
                           f"or --plugin {mod})"])
    obj = sys.modules[mod]
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError([f"{where}: {spec!r}: module {mod!r} has no {attr!r}"])
        obj = getattr(obj, part)
    return obj


def register_configurator(name: str, factory: Callable, teacher: bool = False) -> None:
    """Make ``trainer.configurator: <name>`` build ``factory(**kwargs)`` (the keyword
    arguments of docs/extending.md). ``teacher``: documentation only; a teacher is a
    configurator whose ``places`` is true."""
    _register(CONFIGURATORS, name, factory, "configurator")


def register_lower_level(name: str, build: Callable) -> None:
    """Make ``inner.kind: <name>`` build each lane group with ``build(cfg, index)``."""
    _register(LOWER_LEVELS, name, build, "lower level")


def _register(table: dict, name: str, obj: Callable, what: str) -> None:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"register a {what}: the name must be a word, got {name!r}")
    if not callable(obj):
        raise ValueError(f"register a {what} {name!r}: needs a callable, got {obj!r}")
    table[name] = obj
