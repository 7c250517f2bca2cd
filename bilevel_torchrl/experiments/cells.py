"""The cells of the rendered results tables (:mod:`.report`, :mod:`.sweep_tables`,
:mod:`.bench_tables`): numbers as text, medians that skip missing fields, row filters."""

from __future__ import annotations

import csv
import math
import os
import statistics

from ..provenance import COLUMN, read_back


def read_csv(path: str) -> list[dict]:
    """A CSV's rows as dicts of text."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def read_typed(path: str, text=(), ints=(), drop_empty: bool = False) -> list[dict]:
    """A per-run CSV's rows as the scripts had them before writing it: numbers as floats, the
    columns ``text`` as text and ``ints`` as ints, other text as text, an empty field None
    (left out with ``drop_empty``)."""
    out = []
    for r in read_csv(path):
        row = {}
        for k, v in r.items():
            if v == "":
                if not drop_empty:
                    row[k] = None
            elif k in text:
                row[k] = v
            elif k in ints:
                row[k] = int(v)
            else:
                try:
                    row[k] = float(v)
                except ValueError:
                    row[k] = v
        out.append(row)
    return out


def earlier_rows(path: str, text=(), ints=()) -> list[dict]:
    """An experiment's per-run CSV as :func:`read_typed` gives it (``text`` columns empty as
    ""), or no rows when there is none yet."""
    if not os.path.exists(path):
        return []
    rows = read_typed(path, text=(*text, COLUMN, "config_digest"), ints=ints)
    for r in rows:
        r.update({k: r.get(k) or "" for k in text if k in r})
    return read_back(rows)


def kept_rows(earlier: list[dict], collected: list[dict], labels) -> list[dict]:
    """The rows of ``earlier`` (an experiment's CSV as written before) whose run, named by
    its ``labels`` columns, has no row in ``collected`` (the runs whose folders are here): a
    rerun replaces its own runs' rows and keeps the others, measured elsewhere or before
    their folders went."""
    key = lambda r: tuple(str(r[k]) for k in labels)  # noqa: E731
    here = {key(r) for r in collected}
    return [r for r in earlier if key(r) not in here]


def num(x) -> float:
    """A CSV field as a float; an empty field as NaN."""
    return math.nan if x in ("", None) else float(x)


def fmt(x, spec: str) -> str:
    """A number as ``spec``; an empty or NaN field as "-"."""
    x = num(x)
    return "-" if math.isnan(x) else format(x, spec)


def median_of(xs) -> float:
    """The median of the numbers among ``xs`` (empty fields and NaN skipped; NaN when none)."""
    vals = [x for x in (num(x) for x in xs) if not math.isnan(x)]  # an undefined S is left out
    return statistics.median(vals) if vals else math.nan


def where(rows: list[dict], **eq) -> list[dict]:
    """The rows whose fields equal ``eq`` (compared as text)."""
    return [r for r in rows if all(r[k] == str(v) for k, v in eq.items())]


def by_seed(rows: list[dict]) -> list[dict]:
    """The rows in seed order."""
    return sorted(rows, key=lambda r: int(r["seed"]))


def iqm_cell(xs, digits: int = 2) -> str:
    """The IQM of the numbers among ``xs`` with its 95% bootstrap CI and their count,
    ``IQM [low, high] (n)`` (:func:`.intervals.summarize`); one number alone, "-" for none."""
    from .intervals import ci_text, summarize

    (row,) = summarize({"x": list(xs)})
    return "-" if row["n"] == 0 else f"{ci_text(row, digits)} ({row['n']})"


def poi_cell(xs, ys, digits: int = 2) -> str:
    """P(X > Y) of the runs ``xs`` over the runs ``ys`` with its 95% CI
    (:func:`.intervals.summarize`), "-" where either side has fewer than two runs."""
    from .intervals import ci_text, summarize

    row = summarize({"x": list(xs), "y": list(ys)}, baseline="y")[0]
    return ci_text(row, digits, "poi")
