"""Every summary CSV under docs/ is what the project's own summarizing code makes of the per-run
CSV beside it: recomputed here from the committed per-run CSV, written with the writer the
scripts use (``records.atomic_write_csv``) and compared with the committed file cell by cell.

    robustness_runs.csv, robustness_summary.csv  <- robustness.csv   (experiments.robustness.summarize,
                                                    in teachers_compare.py's method order)
    sweep_cost_summary.csv                        <- sweep_cost.csv   (scripts/sweep_cost.py: summarize)
    comparison_scores.csv                         <- comparison.csv   (scripts/compare.py: paired_scores)
    comparison_summary.csv                        <- comparison_scores.csv (scripts/compare.py:
                                                    summary_rows)
    main_job_summary.csv                          <- main_job.csv     (scripts/main_job_seeds.py:
                                                    summary_rows)
    hopper_physics*/summary.csv                   <- */comparison.csv (scripts/physics_experiment.py:
                                                    summarize)

The ``measured_on`` column is left out of every comparison (the id of the environment that wrote a CSV,
:mod:`bilevel_torchrl.provenance`; older CSVs have none). The columns of comparison_scores.csv
that come from a run's final_evaluation.json (``<method>_final_S``, ``<method>_final_S_fresh``)
are not recomputable from comparison.csv (the run folders are not committed) and are left out.
Each kind of summary also has a test that a change of one number in a copy of its per-run CSV
is caught. Only CSV arithmetic: no training, no evaluation.
"""

from __future__ import annotations

import csv
import glob
import importlib.util
import math
import os
import shutil
import sys

import pytest

from bilevel_torchrl.experiments import robustness as rob
from bilevel_torchrl.experiments.cells import read_csv as read
from bilevel_torchrl.experiments.cells import read_typed
from bilevel_torchrl.provenance import COLUMN
from bilevel_torchrl.records import atomic_write_csv

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = os.path.join(ROOT, "docs")
IGNORED = {COLUMN}  # provenance (bilevel_torchrl/provenance.py), absent from older CSVs


def _script(name: str):
    """scripts/<name>.py as a module, leaving this process's sys.path and its top-level
    modules as they were (teachers_compare.py puts scripts/ first on sys.path and imports
    scripts/robustness.py as ``robustness``)."""
    path, modules = list(sys.path), set(sys.modules)
    try:
        spec = importlib.util.spec_from_file_location(f"_summaries_{name}",
                                                      os.path.join(ROOT, "scripts", f"{name}.py"))
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        sys.path[:] = path
        scripts = os.path.join(ROOT, "scripts") + os.sep
        for m in set(sys.modules) - modules:
            if (getattr(sys.modules[m], "__file__", None) or "").startswith(scripts):
                del sys.modules[m]
    return mod


sweep_cost = _script("sweep_cost")
compare = _script("compare")
physics = _script("physics_experiment")
teachers = _script("teachers_compare")


def assert_caught(path, pick, col, delta, check, match) -> None:
    """One number of the per-run CSV at ``path`` (row ``pick(rows)``, column ``col``) moved by
    ``delta``: ``check()`` must then fail with ``match``."""
    rows = read(path)
    i = pick(rows)
    rows[i][col] = str(float(rows[i][col]) + delta)
    atomic_write_csv(rows, str(path), record_environment=False)
    with pytest.raises(AssertionError, match=match):
        check()


def header(path: str) -> list[str]:
    with open(path, newline="") as f:
        return next(csv.reader(f))


def value(text: str):
    """A CSV field as the scripts' rows hold it: None when empty, else a number where it is one."""
    if text == "":
        return None
    try:
        return float(text)
    except ValueError:
        return text


def same(a: str, b: str) -> bool:
    """Two CSV fields hold the same value: equal text, or equal floats (NaN equal to NaN)."""
    if a == b:
        return True
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    return x == y or (math.isnan(x) and math.isnan(y))


def assert_same_csv(rows: list[dict], committed: str, tmp_path, skip=lambda col: False) -> None:
    """``rows`` written as the scripts write them (``atomic_write_csv``, no provenance) are the
    committed CSV: the same columns in the same order (``measured_on`` and ``skip``'s aside), the same
    number of rows, every cell the same value."""
    assert rows, f"nothing recomputed for {committed}"
    out = os.path.join(str(tmp_path), "recomputed_" + os.path.basename(committed))
    atomic_write_csv(rows, out, record_environment=False)
    keep = lambda cols: [c for c in cols if c not in IGNORED and not skip(c)]  # noqa: E731
    name = os.path.relpath(committed, ROOT)
    assert keep(header(out)) == keep(header(committed)), f"{name}: columns differ"
    got, want = read(out), read(committed)
    assert len(got) == len(want), f"{name}: {len(got)} rows recomputed, {len(want)} committed"
    bad = [f"row {i + 2}, {c}: recomputed {g[c]!r}, committed {w[c]!r}"
           for i, (g, w) in enumerate(zip(got, want, strict=True)) for c in keep(list(w))
           if not same(g[c], w[c])]
    if bad:  # a plain AssertionError: its message is the list, not pytest's rewrite of it
        raise AssertionError(f"{name}: {len(bad)} cell(s) differ:\n" + "\n".join(bad[:20]))


def folders_with(name: str) -> list[str]:
    return sorted(os.path.dirname(p) for p in glob.glob(os.path.join(DOCS, "**", name),
                                                         recursive=True))


def ids(folders):
    return [os.path.relpath(f, DOCS) for f in folders]


# ------------------------------------------------------------------------------ robustness
ROBUSTNESS = folders_with("robustness_summary.csv")


def robustness_rows(path: str) -> list[dict]:
    """robustness.csv's rows as ``scripts/robustness.py`` had them before writing it: J, its
    standard error, the coordinates and the success rate as floats, the seed an int, empty
    fields absent."""
    return read_typed(path, text=("run", "method", "env"), ints=("seed",), drop_empty=True)


def check_robustness(folder: str, tmp_path) -> None:
    rows = robustness_rows(os.path.join(folder, "robustness.csv"))
    # teachers_compare.py evaluates its methods in its METHODS order
    methods = [m for m in teachers.METHODS if any(r["method"] == m for r in rows)]
    assert {r["method"] for r in rows} <= set(methods)
    per_run, per_method = rob.summarize(rows, methods)
    assert_same_csv(per_run, os.path.join(folder, "robustness_runs.csv"), tmp_path)
    assert_same_csv(per_method, os.path.join(folder, "robustness_summary.csv"), tmp_path)


@pytest.mark.parametrize("folder", ROBUSTNESS, ids=ids(ROBUSTNESS))
def test_robustness_runs_and_summary_are_the_grid_rows_summarized(folder, tmp_path):
    check_robustness(folder, tmp_path)


def test_a_changed_grid_point_is_caught(tmp_path):
    src = os.path.join(DOCS, "teachers", "hopper")
    folder = tmp_path / "hopper"
    folder.mkdir()
    for name in ("robustness.csv", "robustness_runs.csv", "robustness_summary.csv"):
        shutil.copy(os.path.join(src, name), folder / name)
    check_robustness(str(folder), tmp_path)  # the copy passes
    assert_caught(folder / "robustness.csv", lambda rows: 5, "J", 0.01,  # one run, one point
                  lambda: check_robustness(str(folder), tmp_path),
                  r"robustness_runs.csv: 1 cell\(s\) differ:\nrow 2, mean_J")


# ------------------------------------------------------------------------------ cost sweep
SWEEPS = folders_with("sweep_cost_summary.csv")


def check_sweep(folder: str, tmp_path) -> None:
    # result.json's fields as read back from sweep_cost.csv; report() sorts them before
    # summarize (which sorts its keys again)
    rows = sweep_cost.earlier(folder)
    rows.sort(key=lambda r: (r["variant"], r["method"], r["lambda_cost"], r["seed"]))
    assert_same_csv(sweep_cost.summarize(rows), os.path.join(folder, "sweep_cost_summary.csv"),
                    tmp_path)


@pytest.mark.parametrize("folder", SWEEPS, ids=ids(SWEEPS))
def test_sweep_summary_is_the_sweep_runs_intervals(folder, tmp_path):
    check_sweep(folder, tmp_path)


def test_a_changed_sweep_run_is_caught(tmp_path):
    for name in ("sweep_cost.csv", "sweep_cost_summary.csv"):
        shutil.copy(os.path.join(DOCS, "sweep_levers", name), tmp_path / name)
    check_sweep(str(tmp_path), tmp_path)
    assert_caught(tmp_path / "sweep_cost.csv", lambda rows: 0, "J_final", 0.01,
                  lambda: check_sweep(str(tmp_path), tmp_path),
                  r"sweep_cost_summary.csv: \d+ cell\(s\) differ:\nrow \d+, (iqm|median|mean)")


# ----------------------------------------------------------------------- comparison scores
COMPARISONS = folders_with("comparison.csv")


def histories(path: str) -> dict:
    """comparison.csv's rows as compare.py's histories: per (method, seed), the iterations in
    order, an empty field (no reference that iteration) as None."""
    hists: dict = {}
    for r in read(path):
        hists.setdefault((r["method"], int(r["seed"])), []).append(
            {k: value(v) for k, v in r.items()})
    return hists


def final_column(col: str) -> bool:
    """A column from the runs' final_evaluation.json, which no committed CSV holds."""
    return col.endswith(("_final_S", "_final_S_fresh"))


def check_scores(folder: str, tmp_path) -> None:
    scores = compare.paired_scores(histories(os.path.join(folder, "comparison.csv")))
    path = os.path.join(folder, "comparison_scores.csv")
    if not os.path.exists(path):  # compare.py writes none when no run has a reference
        assert scores == [], f"{os.path.relpath(path, ROOT)}: missing, but {len(scores)} rows"
        return
    extra = [c for c in header(path) if final_column(c)]
    assert all(c.split("_final_")[0] in compare.METHODS for c in extra)
    assert_same_csv(scores, path, tmp_path, skip=final_column)


@pytest.mark.parametrize("folder", COMPARISONS, ids=ids(COMPARISONS))
def test_comparison_scores_are_the_last_references_per_seed(folder, tmp_path):
    check_scores(folder, tmp_path)


def test_a_changed_reference_is_caught(tmp_path):
    for name in ("comparison.csv", "comparison_scores.csv"):
        shutil.copy(os.path.join(DOCS, "paper", name), tmp_path / name)
    check_scores(str(tmp_path), tmp_path)
    def last_reference(rows):
        (i,) = [i for i, r in enumerate(rows) if r["method"] == "random" and r["seed"] == "1"
                and r["iteration"] == "41"]
        return i

    assert_caught(tmp_path / "comparison.csv", last_reference, "normalized_score_fresh", 1e-9,
                  lambda: check_scores(str(tmp_path), tmp_path),
                  r"1 cell\(s\) differ:\nrow 3, random_S_fresh")


def typed(path: str) -> list[dict]:
    """A per-run CSV's rows with numbers as floats, empty fields as None."""
    return read_typed(path)


SCORED = folders_with("comparison_summary.csv")


def check_comparison_summary(folder: str, tmp_path) -> None:
    scores = typed(os.path.join(folder, "comparison_scores.csv"))
    assert_same_csv(compare.summary_rows(scores), os.path.join(folder, "comparison_summary.csv"),
                    tmp_path)


@pytest.mark.parametrize("folder", SCORED, ids=ids(SCORED))
def test_comparison_summary_is_the_scores_intervals(folder, tmp_path):
    check_comparison_summary(folder, tmp_path)


MAIN_JOB = folders_with("main_job_summary.csv")
main_job = _script("main_job_seeds")


def check_main_job(folder: str, tmp_path) -> None:
    rows = typed(os.path.join(folder, "main_job.csv"))
    assert_same_csv(main_job.summary_rows(rows), os.path.join(folder, "main_job_summary.csv"),
                    tmp_path)


@pytest.mark.parametrize("folder", MAIN_JOB, ids=ids(MAIN_JOB))
def test_main_job_summary_is_the_seeds_intervals(folder, tmp_path):
    check_main_job(folder, tmp_path)


def test_a_changed_main_job_seed_is_caught(tmp_path):
    (folder,) = [f for f in MAIN_JOB if f.endswith("main_job_seeds")]
    for name in ("main_job.csv", "main_job_summary.csv"):
        shutil.copy(os.path.join(folder, name), tmp_path / name)
    check_main_job(str(tmp_path), tmp_path)

    def a_final(rows):
        return next(i for i, r in enumerate(rows) if r["kind"] == "final"
                    and r["setting"] == "default" and r["seed"] == "3")

    assert_caught(tmp_path / "main_job.csv", a_final, "final_S", 0.05,
                  lambda: check_main_job(str(tmp_path), tmp_path),
                  r"main_job_summary.csv: \d+ cell\(s\) differ:\nrow 2, (iqm|median|mean)")


# ------------------------------------------------------------------------- physics summary
PHYSICS = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(DOCS, "*", "summary.csv"))
                 if all(os.path.exists(os.path.join(os.path.dirname(p), o, "comparison.csv"))
                        for o in physics.OBJECTIVES))


def test_every_physics_summary_is_found():
    assert ids(PHYSICS) == ["hopper_physics", "hopper_physics_adapt"]


def check_physics(folder: str, tmp_path) -> None:
    assert_same_csv(physics.summarize(folder, physics.OBJECTIVES),
                    os.path.join(folder, "summary.csv"), tmp_path)


@pytest.mark.parametrize("folder", PHYSICS, ids=ids(PHYSICS))
def test_physics_summary_is_each_runs_last_reference(folder, tmp_path):
    check_physics(folder, tmp_path)


def test_a_changed_physics_run_is_caught(tmp_path):
    out = tmp_path / "hopper_physics"
    for obj in physics.OBJECTIVES:
        (out / obj).mkdir(parents=True)
        shutil.copy(os.path.join(DOCS, "hopper_physics", obj, "comparison.csv"),
                    out / obj / "comparison.csv")
    shutil.copy(os.path.join(DOCS, "hopper_physics", "summary.csv"), out / "summary.csv")
    check_physics(str(out), tmp_path)
    assert_caught(out / "adversarial" / "comparison.csv",
                  lambda rows: max(i for i, r in enumerate(rows)
                                   if r["method"] == "ppo" and r["seed"] == "2"),
                  "J_final", 0.01, lambda: check_physics(str(out), tmp_path),
                  r"1 cell\(s\) differ:\nrow \d+, J_final")


# -------------------------------------------------------------------------------- coverage
SUMMARIES = {"robustness_runs.csv", "robustness_summary.csv", "sweep_cost_summary.csv",
             "comparison_scores.csv"}


def test_every_summary_csv_under_docs_is_checked():
    """A new summary under docs/ (a file of one of these names, or a physics summary.csv)
    is one of the folders the tests above run on."""
    checked = {os.path.join(f, n) for f in ROBUSTNESS
               for n in ("robustness_runs.csv", "robustness_summary.csv")}
    checked |= {os.path.join(f, "sweep_cost_summary.csv") for f in SWEEPS}
    checked |= {os.path.join(f, "comparison_scores.csv") for f in COMPARISONS}
    checked |= {os.path.join(f, "summary.csv") for f in PHYSICS}
    found = {p for p in glob.glob(os.path.join(DOCS, "**", "*.csv"), recursive=True)
             if os.path.basename(p) in SUMMARIES | {"summary.csv"}}
    assert found <= checked, sorted(os.path.relpath(p, DOCS) for p in found - checked)
    # every robustness summary has its per-run CSV beside it
    assert {f for f in folders_with("robustness_runs.csv")} == set(ROBUSTNESS)


def test_the_standin_summary_is_its_seeds_intervals(tmp_path):
    from bilevel_torchrl.experiments.intervals import summarize_rows

    rows = typed(os.path.join(DOCS, "main_job_standin.csv"))
    assert_same_csv(summarize_rows(rows, ["final_S"], method="sigma"),
                    os.path.join(DOCS, "main_job_standin_summary.csv"), tmp_path)
