"""Records of a run or an experiment as files: strict JSON and CSV tables, written atomically
(:func:`~.checkpoint.atomic_write`), each CSV row naming the environment it was measured on
(:mod:`.provenance`)."""

from __future__ import annotations

import math
import os

from . import provenance
from .checkpoint import atomic_write


def read_json(path: str):
    """The JSON at ``path``, or None when there is no such file."""
    import json

    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def json_safe(x):
    """``x`` with every NaN and infinity as None: the project's JSON is strict."""
    import math

    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    return x


def atomic_write_json(obj, path: str, indent: int | None = 1) -> str:
    """``obj`` as strict JSON at ``path`` (NaN and infinities as null), atomically."""
    import json

    return atomic_write(path, lambda f: json.dump(json_safe(obj), f, indent=indent,
                                                   allow_nan=False), binary=False)


def atomic_write_csv(rows: list[dict], path: str, fmt=None, record_environment: bool = True) -> str:
    """``rows`` as a CSV at ``path``, atomically; columns in first-seen order, each value
    through ``fmt`` when given. With ``record_environment`` each row without a ``measured_on`` gets
    the id of this process's environment, and ``environments.json`` beside the CSV describes
    every id its rows name (:mod:`bilevel_torchrl.provenance`)."""
    import csv

    if record_environment:
        folder = os.path.dirname(os.path.abspath(path))
        rows, envs = provenance.tag_rows(rows, folder)
        if envs is not None:
            atomic_write_json(envs, os.path.join(folder, provenance.ENVIRONMENTS))
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]

    def cell(v):  # strict: an undefined figure (NaN, inf) is an empty cell, as in JSON null
        v = fmt(v) if fmt else v
        return "" if isinstance(v, float) and not math.isfinite(v) else v

    def write(f):
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: cell(v) for k, v in r.items()})

    return atomic_write(path, write, binary=False)


def atomic_update_csv(rows: list[dict], path: str, replaced) -> str:
    """``rows`` written to the CSV at ``path`` (atomically) after the file's earlier rows
    for which ``replaced(row)`` is false: a rerun replaces its own part and keeps the rest."""
    import csv

    old = []
    if os.path.exists(path):
        with open(path, newline="") as f:
            old = provenance.read_back([r for r in csv.DictReader(f) if not replaced(r)])
    return atomic_write_csv(old + rows, path)
