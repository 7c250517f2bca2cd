"""Every results table of docs/ is rendered from its CSV: re-rendering changes nothing."""

import os
import shutil

from bilevel_torchrl.experiments.report import TABLES, doc_files, update_docs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_every_marked_table_re_renders_identically():
    out = update_docs(ROOT, check=True)
    assert out["unknown"] == []
    assert out["changed"] == [], "run `python scripts/report.py`: " + ", ".join(out["changed"])
    # every table the report knows sits in the docs exactly once
    assert sorted(out["found"]) == sorted(TABLES)


def test_a_changed_cell_or_csv_is_caught(tmp_path):
    for d in ("docs",):
        shutil.copytree(os.path.join(ROOT, d), tmp_path / d)
    shutil.copy(os.path.join(ROOT, "README.md"), tmp_path / "README.md")
    md = tmp_path / "docs" / "bilevel.md"
    text = md.read_text()
    # a hand edit of one number in a rendered table
    assert "| 25 | 0.94 [" in text
    md.write_text(text.replace("| 25 | 0.94 [", "| 25 | 0.95 [", 1))
    assert update_docs(str(tmp_path), check=True)["changed"] == ["docs/bilevel.md: sweep_continual"]
    # writing re-renders it, after which nothing differs
    update_docs(str(tmp_path))
    assert md.read_text() == text
    # a CSV that changes under a table
    csv = tmp_path / "docs" / "cost_bands.csv"
    csv.write_text(csv.read_text().replace("14.1,36.8,", "14.1,36.9,"))
    assert update_docs(str(tmp_path), check=True)["changed"] == ["docs/bilevel.md: cost_bands"]
    assert len(doc_files(str(tmp_path))) > 5
