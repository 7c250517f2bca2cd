"""Every results table of docs/ is rendered from its CSV: re-rendering changes nothing."""

import csv
import os
import shutil

import pytest

from bilevel_torchrl.experiments.doc_tables import VALUES
from bilevel_torchrl.experiments.prose import GENERATED, measurements
from bilevel_torchrl.experiments.report import doc_files, table_names, update_docs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_every_marked_table_and_inline_value_re_renders_identically():
    out = update_docs(ROOT, check=True)  # the docs' every bootstrap: one test renders them
    assert out["unknown"] == []
    assert out["changed"] == [], "run `python scripts/report.py`: " + ", ".join(out["changed"])
    # every table the report knows sits in the docs exactly once, every value at least once
    assert sorted(out["found"]) == table_names()
    assert sorted(set(out["values"])) == sorted(VALUES)


def test_a_changed_cell_or_csv_is_caught(tmp_path):
    for d in ("docs",):
        shutil.copytree(os.path.join(ROOT, d), tmp_path / d)
    shutil.copy(os.path.join(ROOT, "README.md"), tmp_path / "README.md")
    md = tmp_path / "docs" / "bilevel.md"
    text = md.read_text()
    # a hand edit of one number in a rendered table
    assert "| 25 | 0.93 [" in text
    md.write_text(text.replace("| 25 | 0.93 [", "| 25 | 0.95 [", 1))
    assert update_docs(str(tmp_path), check=True)["changed"] == ["docs/bilevel.md: sweep_continual"]
    # writing re-renders it, after which nothing differs
    update_docs(str(tmp_path))
    assert md.read_text() == text
    # a CSV that changes under a table
    csv = tmp_path / "docs" / "cost_bands.csv"
    csv.write_text(csv.read_text().replace("14.1,36.8,", "14.1,36.9,"))
    assert update_docs(str(tmp_path), check=True)["changed"] == ["docs/bilevel.md: cost_bands"]
    assert len(doc_files(str(tmp_path))) > 5


def test_no_measured_number_in_the_prose():
    """A measurement in README.md or docs/ is rendered from its data (a table, an inline value)
    or is not there: no decimal, time, percentage or ratio in prose outside the allow-list."""
    hits = {}
    for path in doc_files(ROOT):
        rel = os.path.relpath(path, ROOT)
        if rel in GENERATED:
            continue
        with open(path) as f:
            found = measurements(f.read())
        if found:
            hits[rel] = found
    assert hits == {}


def test_a_hand_written_measurement_is_caught():
    text = ("The main job took 156-174 s and reached S 0.913 (1.4x faster, 12% better).\n"
            "Its rendered IQM is <!-- value main_job.final_S -->0.879 [0.83, 0.96]<!-- end value -->,"
            " run with `upper.lambda_cost=0.5`, on the box [-0.25, 0.25], Prop. 4.2, torch 2.13.0.\n"
            "```\nS 0.930\n```\n"
            "<!-- table t: x -->\n| 0.930 |\n<!-- end table t -->\n"
            "| a hand table | 8.26 |\n")
    assert measurements(text) == [(1, "174s"), (1, "0.913"), (1, "1.4x"), (1, "12%"), (9, "8.26")]


def test_a_csv_that_changes_under_an_inline_value_is_caught(tmp_path):
    # the README and the CSVs of its values: nothing else to render
    for src in {os.path.dirname(v.csv) for v in VALUES.values()}:
        shutil.copytree(os.path.join(ROOT, src), tmp_path / src)
    shutil.copy(os.path.join(ROOT, "README.md"), tmp_path / "README.md")
    assert update_docs(str(tmp_path), check=True)["changed"] == []
    path = tmp_path / VALUES["main_job.wall"].csv
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    finals = [r for r in rows if r["kind"] == "final" and r["setting"] == "default"]
    max(finals, key=lambda r: float(r["process_wall_s"]))["process_wall_s"] = "999.0"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    changed = update_docs(str(tmp_path), check=True)["changed"]
    assert "README.md: value main_job.wall" in changed


def test_the_docs_stay_short():
    """docs/ is for the user: at most 1 600 lines in all (history lives in table `levers`)."""
    lines = 0
    for path in doc_files(ROOT):
        if os.path.dirname(path).endswith("docs"):
            with open(path) as f:
                lines += sum(1 for _ in f)
    assert lines <= 1600, lines


def test_the_iqm_interval_is_rliables_and_reproducible():
    import numpy as np

    from bilevel_torchrl.experiments.intervals import iqm_ci

    xs = [0.83, 0.86, 0.86, 0.82, 0.73, 0.95, 0.84, 0.94, 1.04, 1.05]
    # the IQM by hand: the mean of the middle half (10 runs: drop the 2 lowest and 2 highest)
    middle = sorted(xs)[2:8]
    state = np.random.get_state()
    m, lo, hi = iqm_ci(xs, reps=200)
    assert m == pytest.approx(sum(middle) / 6, rel=1e-12) and lo < m < hi
    assert np.random.get_state()[1].tolist() == state[1].tolist()  # the caller's RNG untouched
    from bilevel_torchrl.experiments import intervals
    intervals._aggregate_cis.cache_clear()
    assert iqm_ci(xs, reps=200) == (m, lo, hi)  # the same draws every time
    # every bootstrap IQM lies between the extremes of the middle halves a resample can have
    assert min(xs) <= lo and hi <= max(xs)
