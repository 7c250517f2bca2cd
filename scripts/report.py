"""Render the results tables of docs/ from their CSVs (``experiments.report``).

    python scripts/report.py            # rewrite every marked table that differs
    python scripts/report.py --check    # exit 1 naming each table that differs
    python scripts/report.py --bands    # recompute docs/cost_bands.csv first (exact stand-in)

A table is marked in its markdown file by ``<!-- table NAME: ... -->`` and
``<!-- end table NAME -->``; the opening comment names the CSV and the command that wrote it.
A number in prose is marked ``<!-- value NAME -->...<!-- end value -->`` (the values of
``experiments.doc_tables.VALUES``). Any other measured number in the docs' prose fails
``tests/test_report.py`` (``experiments.prose``).
"""

from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bilevel_torchrl.experiments.report import update_docs  # noqa: E402


def write_bands(root: str) -> str:
    """docs/cost_bands.csv: the grid oracle's bands of lambda_cost on configs/default.yaml."""
    from bilevel_torchrl.config import compose, load_config
    from bilevel_torchrl.experiments.cost_bands import (
        BAND_COLUMNS,
        band_table,
        cost_bands,
        exact_landscape,
    )
    from bilevel_torchrl.records import atomic_write_csv

    cfg = load_config(compose("default", [], os.path.join(root, "configs")))
    points, J = exact_landscape(cfg)
    rows = band_table(cfg, cost_bands(cfg, points, J), points)
    path = os.path.join(root, "docs", "cost_bands.csv")
    atomic_write_csv([{k: r[k] for k in BAND_COLUMNS} for r in rows], path)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 on a difference")
    p.add_argument("--bands", action="store_true", help="recompute docs/cost_bands.csv first")
    a = p.parse_args(argv)
    if a.bands:
        print(f"wrote {write_bands(ROOT)}")
    out = update_docs(ROOT, check=a.check)
    for u in out["unknown"]:
        print(f"report.py: unknown table {u}", file=sys.stderr)
    for c in out["changed"]:
        print(f"{'differs' if a.check else 'rendered'}: {c}")
    print(f"{len(out['found'])} table(s) found, {len(out['changed'])} "
          f"{'differ' if a.check else 'rewritten'}")
    return 1 if out["unknown"] or (a.check and out["changed"]) else 0


if __name__ == "__main__":
    sys.exit(main())
