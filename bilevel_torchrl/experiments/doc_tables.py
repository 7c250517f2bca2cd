"""The docs' tables that read more than one fixed CSV, and the inline values of the prose.

- ``environments``: every environment that measured a CSV under docs/ (its
  ``environments.json``), and the CSVs written before environments were recorded;
- ``levers``: the settings tried on the way, one row each, its measured effect computed from
  the CSV it names (``docs/levers_*.csv``);
- ``resume_fields``: what a resume may change, from ``config.RESUME_FIXED`` / ``RESUME_ALLOWED``;
- ``tensorboard_tags``: every tag a run writes, from ``dashboard.TAGS``;
- :data:`VALUES`: numbers stated in prose, each rendered from its CSV between
  ``<!-- value NAME -->`` and ``<!-- end value -->`` (:func:`.report.update_docs`).
"""

from __future__ import annotations

import glob
import os
from collections.abc import Callable
from dataclasses import dataclass

from ..provenance import COLUMN, PACKAGES, UNRECORDED, read_environments
from .cells import iqm_cell, num, poi_cell, read_csv, where
from .intervals import iqm_text


# ------------------------------------------------------------------ environments
def _csvs(root: str) -> list[str]:
    return sorted(glob.glob(os.path.join(root, "docs", "**", "*.csv"), recursive=True))


def environments_table(root: str) -> list[list[str]]:
    """One row per environment named by a CSV under docs/, with the CSVs that name it; one
    row for the CSVs with no ``measured_on`` column (written before environments were recorded)."""
    cols = ["python", *PACKAGES, "cpu", "cores", "cpu_capability", "cuda", "MKL_CBWR",
            "ATEN_CPU_CAPABILITY"]
    uses: dict[str, list[str]] = {}
    described: dict[str, dict] = {}
    unrecorded = []
    for path in _csvs(root):
        if path.startswith(os.path.join(root, "docs", "levers_")):
            continue  # the levers' list, not a measurement
        if path.endswith("_summary.csv"):
            continue  # a summary of the per-run CSV beside it, whose environment it has
        rel = os.path.relpath(path, os.path.join(root, "docs"))
        rows = read_csv(path)
        # a row derived from runs measured in several environments names each, " + " between
        ids = sorted({"" if i == UNRECORDED else i
                      for r in rows for i in (r.get(COLUMN) or "").split(" + ")})
        if ids == [""] or not rows:
            unrecorded.append(rel)
            continue
        known = read_environments(os.path.dirname(path))
        for i in ids:
            uses.setdefault(i or f"(a row without {COLUMN})", []).append(rel)
            if i in known:
                described[i] = known[i]
    out = [["environment", *cols, "CSVs (under docs/)"]]
    for i in sorted(uses):
        env = described.get(i, {})
        out.append([f"`{i}`", *(str(env.get(c, "-")) for c in cols), ", ".join(uses[i])])
    if unrecorded:
        out.append(["not recorded", *("-" for _ in cols), ", ".join(unrecorded)])
    return out


# ------------------------------------------------------------------ levers
def _select(rows: list[dict], spec: str) -> list[dict]:
    """The rows matching ``col=value;col=value`` (empty: all)."""
    eq = dict(kv.split("=", 1) for kv in spec.split(";") if kv.strip())
    return [r for r in rows if all(r.get(k) == v for k, v in eq.items())]


def lever_effect(root: str, lever: dict) -> tuple[str, str, str]:
    """The lever's metric as ``IQM [95% CI] (n)``, its baseline's (``-`` when none), and the
    probability that the lever's runs beat the baseline's."""
    def values(path, spec):
        rs = _select(read_csv(os.path.join(root, path)), spec)
        if not rs:
            raise ValueError(f"levers: {lever['setting']!r}: no row of {path} matches {spec!r}")
        return [r.get(lever["metric"]) for r in rs]

    mine = values(lever["source"], lever["where"])
    base = lever.get("baseline") or ""
    if not base:
        return iqm_cell(mine), "-", "-"
    path, spec = base.split("|", 1) if "|" in base else (lever["source"], base)
    theirs = values(path, spec)
    return iqm_cell(mine), iqm_cell(theirs), poi_cell(mine, theirs)


def levers_table(root: str) -> list[list[str]]:
    out = [["setting", "what it changed", "metric", "IQM [95% CI] (n)",
            "baseline IQM [95% CI] (n)", "P(> baseline)", "data"]]
    for path in sorted(glob.glob(os.path.join(root, "docs", "levers_*.csv"))):
        for lever in read_csv(path):
            mine, base, poi = lever_effect(root, lever)
            out.append([lever["setting"], lever["change"], f"`{lever['metric']}`", mine, base,
                        poi, lever["source"].removeprefix("docs/")])
    return out


# ------------------------------------------------------------------ resume fields
def resume_fields_table(root: str) -> list[list[str]]:
    from ..config import RESUME_ALLOWED, RESUME_FIXED

    return [["a resume may change", "a resume keeps (the checkpoint's value; another stops it)"],
            [", ".join(f"`{e}`" for e in RESUME_ALLOWED), ", ".join(f"`{e}`" for e in RESUME_FIXED)]]


# ------------------------------------------------------------------ TensorBoard tags
def tensorboard_tags_table(root: str) -> list[list[str]]:
    from ..dashboard import TAGS

    runs = dict.fromkeys(run for run, _, _ in TAGS)
    return [["run", "tags (what each is)"],
            *[[run, "; ".join(f"`{t}` ({what})" for r, t, what in TAGS if r == run)]
              for run in runs]]


ROOT_TABLES: dict[str, tuple[str, str, Callable[[str], list[list[str]]]]] = {
    # name: (what it reads, the command that writes it, renderer)
    "environments": ("docs/**/environments.json", "every script that writes a CSV",
                     environments_table),
    "levers": ("docs/levers_*.csv", "the scripts each lever names", levers_table),
    "resume_fields": ("bilevel_torchrl/compat.py (RESUME_FIXED, RESUME_ALLOWED)", "",
                      resume_fields_table),
    "tensorboard_tags": ("bilevel_torchrl/dashboard.py (TAGS)", "", tensorboard_tags_table),
}


# ------------------------------------------------------------------ inline values
@dataclass(frozen=True)
class Value:
    csv: str                       # relative to the project root
    render: Callable[[list[dict]], str]


def _finals(rows):
    return where(rows, setting="default", kind="final")


def _interval(col):
    def render(rows):
        xs = [num(r[col]) for r in _finals(rows)]
        return f"{iqm_text(xs)} (n = {len(xs)})"
    return render


def _worst(col):
    return lambda rows: f"{min(num(r[col]) for r in _finals(rows)):.3f}"


def _wall(rows):
    ws = [num(r["process_wall_s"]) for r in _finals(rows)]
    return f"{min(ws):.0f}-{max(ws):.0f} s"


MAIN = "docs/main_job_seeds/main_job.csv"
HELDOUT = "docs/main_job_heldout/main_job.csv"
VALUES: dict[str, Value] = {
    "main_job.final_S": Value(MAIN, _interval("final_S")),
    "main_job.final_S.worst": Value(MAIN, _worst("final_S")),
    "main_job.S": Value(MAIN, _interval("normalized_score")),
    "main_job.S.worst": Value(MAIN, _worst("normalized_score")),
    "main_job.final_S_paired": Value(MAIN, _interval("final_S_paired")),
    "main_job.final_S_paired.worst": Value(MAIN, _worst("final_S_paired")),
    "main_job.wall": Value(MAIN, _wall),
    # seeds 10-19: no part in choosing the default's settings, which seeds 0-9 measured
    "main_job_heldout.final_S_paired": Value(HELDOUT, _interval("final_S_paired")),
    "main_job_heldout.final_S_paired.worst": Value(HELDOUT, _worst("final_S_paired")),
    "main_job_heldout.final_S": Value(HELDOUT, _interval("final_S")),
    "main_job_heldout.wall": Value(HELDOUT, _wall),
}


def render_value(name: str, root: str) -> str:
    v = VALUES[name]
    return v.render(read_csv(os.path.join(root, v.csv)))
