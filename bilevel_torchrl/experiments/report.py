"""Results tables of docs/, rendered from their CSVs.

A table in a markdown file sits between two comments that name it::

    <!-- table NAME: rendered by `python scripts/report.py` from docs/x.csv (written by `CMD`) -->
    | ... |
    <!-- end table NAME -->

:data:`TABLES` holds, for each NAME, the CSVs it reads, the command that writes them and
the function that renders it. :func:`update_docs` re-renders every marked table of the docs
(the opening comment included) and writes the files that changed, or with ``check`` only
lists the tables that differ (``tests/test_report.py`` fails on any).
"""

from __future__ import annotations

import math
import os
import re
import statistics
from collections.abc import Callable
from dataclasses import dataclass

from .bench_tables import BENCH
from .cells import by_seed, fmt, iqm_cell, num, poi_cell, read_csv, where
from .doc_tables import ROOT_TABLES, VALUES, render_value
from .intervals import iqm_text
from .robustness import robustness_table
from .sweep_tables import SWEEPS

DOCS = ("README.md", "docs")
BLOCK = re.compile(r"<!-- table (?P<name>[\w-]+):[^\n]*-->\n(?P<body>.*?)<!-- end table (?P=name) -->",
                   re.S)
VALUE = re.compile(r"<!-- value (?P<name>[\w.-]+) -->(?P<body>.*?)<!-- end value -->", re.S)


@dataclass(frozen=True)
class Table:
    csvs: tuple[str, ...]      # relative to the project root
    command: str               # what writes the CSVs
    render: Callable[[list[list[dict]]], list[list[str]]]  # rows of cells, the header first


# ------------------------------------------------------------------ the renderers
def cost_bands_table(data):
    (rows,) = data
    out = [["lambda_cost", "path of the grid oracle (the start first)", "moves",
            "shift distance (m)"]]
    for r in rows:
        hi = float(r["lambda_high"]) if r["lambda_high"] else math.inf  # empty: no upper edge
        span = f"{fmt(r['lambda_low'], 'g')} to {fmt(hi, 'g')}" if math.isfinite(hi) \
            else f"above {fmt(r['lambda_low'], 'g')}"
        out.append([span, r["path"], r["moves"], fmt(r["shift_distance"], ".3f")])
    return out


CONFIGURATORS = {"grid_oracle": "grid oracle (bi-level VI on the inner learner's J)",
                 "ppo": "PPO", "fixed": "fixed configuration", "random": "random shifts"}


def scores_table(data, baseline: str = "fixed"):
    """compare.py's comparison_scores.csv per method: S and S_fresh on the last reference and,
    where the runs had one, of the final evaluation, each IQM [95% CI] (n), and the
    probability that the method's S beats ``baseline``'s."""
    (rows,) = data
    methods = [m for m in CONFIGURATORS if f"{m}_S" in rows[0] or f"{m}_final_S" in rows[0]]
    final = any(r.get(f"{m}_final_S") not in ("", None) for r in rows for m in methods)
    key = "final_S" if final else "S"
    out = [["method", "S, last reference", "S_fresh, last reference"]
           + (["S, final evaluation", "S_fresh, final evaluation"] if final else [])
           + [f"P(S{', final evaluation' if final else ''} > {baseline})"]]
    col = lambda m, c: [r.get(f"{m}_{c}") for r in rows]  # noqa: E731
    for m in methods:
        cells = [iqm_cell(col(m, "S")), iqm_cell(col(m, "S_fresh"))]
        if final:
            cells += [iqm_cell(col(m, "final_S")), iqm_cell(col(m, "final_S_fresh"))]
        cells.append("-" if m == baseline else poi_cell(col(m, key), col(baseline, key)))
        out.append([CONFIGURATORS[m].split(" (")[0], *cells])
    return out


def paper_scores_table(data):
    return scores_table(data)


def _physics_rows(rows):
    out = [["objective", "method", "iteration", "final J", "final torso mass (kg)",
            "final friction", "S", "S_fresh (seeds where defined)"]]
    for obj in ("cooperative", "adversarial"):
        for m, label in (("grid_oracle", "grid oracle"), ("ppo", "PPO")):
            rs = by_seed(where(rows, objective=obj, method=m))
            if not rs:
                continue
            col = lambda c, rs=rs: [r[c] for r in rs]  # noqa: E731
            out.append([obj, label, ", ".join(sorted({r["iteration"] for r in rs})),
                        iqm_cell(col("J_final"), 1), iqm_cell(col("config_final/torso_mass"), 1),
                        iqm_cell(col("config_final/friction")), iqm_cell(col("normalized_score")),
                        iqm_cell(col("normalized_score_fresh"))])
    return out


def hopper_physics_table(data):
    return _physics_rows(data[0])


def hurl_sparse_table(data):
    (rows,) = data
    last = max(int(r["iteration"]) for r in rows)
    labels = {"sac": "SAC", "hurl": "HuRL (distance heuristic, lam0 0.5)"}
    out = [["method", "seeds", "iteration", "frames", "success rate p50 [p25, p75]",
            "return p50 [p25, p75]"]]
    for m, label in labels.items():
        (r,) = where(rows, method=m, iteration=last)
        out.append([label, r["seeds"], r["iteration"], f"{int(r['frames']):,}".replace(",", " "),
                    f"{fmt(r['success_rate_p50'], '.3f')} [{fmt(r['success_rate_p25'], '.3f')}, "
                    f"{fmt(r['success_rate_p75'], '.3f')}]",
                    f"{fmt(r['return_p50'], '.1f')} [{fmt(r['return_p25'], '.1f')}, "
                    f"{fmt(r['return_p75'], '.1f')}]"])
    return out


def hurl_dense_table(data):
    (rows,) = data
    last = max(int(r["iteration"]) for r in rows)
    labels = {"bc": "BC (the warm start alone)", "sac": "SAC", "sac_bc": "SAC w/ BC",
              "hurl_zero": "HuRL-zero (BC, h = 0)", "hurl_mc": "HuRL-MC (BC, the MC heuristic)"}
    out = [["method", "seeds", "iteration", "frames", "return p50 [p25, p75]",
            f"mean of the per-iteration medians, iterations 1-{last}"]]
    for m, label in labels.items():
        rs = [r for r in rows if r["method"] == m]
        if not rs:
            continue
        (r,) = [x for x in rs if int(x["iteration"]) == last]
        mean = statistics.fmean(float(x["return_p50"]) for x in rs if int(x["iteration"]) >= 1)
        out.append([label, r["seeds"], "-" if m == "bc" else r["iteration"],
                    f"{int(r['frames']):,}".replace(",", " "),
                    f"{fmt(r['return_p50'], '.1f')} [{fmt(r['return_p25'], '.1f')}, "
                    f"{fmt(r['return_p75'], '.1f')}]", fmt(mean, ".1f")])
    return out


def _final_rows(rows, setting):
    return by_seed(where(rows, setting=setting, kind="final"))


def main_job_seeds_table(data):
    """configs/default.yaml over ten or more seeds: per seed, then IQM [95% CI] (rliable)."""
    (rows,) = data
    rs = _final_rows(rows, "default")
    out = [["seed", "S, last training episode", "final evaluation S", "final evaluation S, paired",
            "process wall s", "environment"]]
    for r in rs:
        out.append([r["seed"], fmt(r["normalized_score"], ".3f"), fmt(r["final_S"], ".3f"),
                    fmt(r.get("final_S_paired", ""), ".3f"),
                    fmt(r["process_wall_s"], ".0f")
                    + (f" ({r['process_note']})" if r.get("process_note") else ""),
                    f"`{r['measured_on']}`"])

    def interval(col):
        vals = [r.get(col, "") for r in rs]
        return "-" if "" in vals else f"**{iqm_text(float(x) for x in vals)}**"

    out.append([f"IQM [95% CI], n = {len(rs)}", interval("normalized_score"), interval("final_S"),
                interval("final_S_paired"), "", ""])
    return out


def standin_table(data):
    """The main job's PPO on the exact stand-in, per noise level: the final evaluation's S,
    IQM [95% CI] (n), its worst seed, and the seeds whose path is as long as the oracle's."""
    (rows,) = data
    out = [["noise sigma on J", "final evaluation S", "worst seed",
            "seeds with the oracle's shift distance"]]
    for sigma in sorted({r["sigma"] for r in rows}, key=float):
        rs = where(rows, sigma=sigma)
        same = sum(abs(float(r["shift_distance"]) - float(r["oracle_plan_shift_distance"]))
                   < 1e-6 for r in rs)
        out.append([fmt(sigma, "g"), iqm_cell(r["final_S"] for r in rs),
                    fmt(min((x for x in (num(r["final_S"]) for r in rs) if not math.isnan(x)),
                            default=math.nan), ".3f"), f"{same} of {len(rs)}"])
    return out


def paper_levers_table(data):
    """PPO at the longer horizon with the main job's levers beside the former setting's PPO
    (docs/paper): S and S_fresh at the last reference, the final evaluation's S, each IQM
    [95% CI] (n), and the probability that the levers' S beats the former's."""
    new, old = data
    col = lambda rows, c: [r.get(c) for r in rows]  # noqa: E731
    out = [["PPO", "S, last reference", "S_fresh, last reference", "S, final evaluation",
            "P(S > the former setting's)"]]
    out.append(["the main job's levers", iqm_cell(col(new, "ppo_S")),
                iqm_cell(col(new, "ppo_S_fresh")), iqm_cell(col(new, "ppo_final_S")),
                poi_cell(col(new, "ppo_S"), col(old, "ppo_S"))])
    out.append(["the former setting", iqm_cell(col(old, "ppo_S")),
                iqm_cell(col(old, "ppo_S_fresh")), "-", "-"])
    return out


TABLES: dict[str, Table] = {
    "cost_bands": Table(("docs/cost_bands.csv",), "python scripts/report.py --bands",
                        cost_bands_table),
    "main_job_seeds": Table(("docs/main_job_seeds/main_job.csv",),
                            "python scripts/main_job_seeds.py --settings default --seeds 0 1 2 3 4 "
                            "5 6 7 8 9 --jobs 2 --runs runs/main_job_seeds --out docs/main_job_seeds",
                            main_job_seeds_table),
    "main_job_standin": Table(("docs/main_job_standin.csv",),
                              "python scripts/main_job_standin.py", standin_table),
    "configurators": Table(
        ("docs/compare/comparison_scores.csv",), "python scripts/compare.py --seeds 0 1 2 3 4 5 "
        "6 7 8 9 --jobs 2 --runs runs/compare --out docs/compare -- "
        "trainer.final_evaluation=true", scores_table),
    "paper_scores": Table(
        ("docs/paper/comparison_scores.csv",), "python scripts/compare.py --config-name paper "
        "--seeds 0 1 2 --out docs/paper --runs runs/paper --jobs 2", paper_scores_table),
    "hopper_physics": Table(("docs/hopper_physics/summary.csv",),
                            "python scripts/physics_experiment.py", hopper_physics_table),
    "hopper_physics_adapt": Table(
        ("docs/hopper_physics_adapt/summary.csv",),
        "python scripts/physics_experiment.py --runs runs/hopper_flagship_adapt --out "
        "docs/hopper_physics_adapt -- upper.phase_frames=200 trainer.outer_iterations=25 "
        "trainer.lanes=2 trainer.oracle_every=24 trainer.figure_every=24 "
        "trainer.reward_scale=1.0 trainer.reference_phase_frames=200", hopper_physics_table),
    "paper_levers": Table(
        ("docs/paper_levers/comparison_scores.csv", "docs/paper/comparison_scores.csv"),
        "python scripts/compare.py --config-name paper --methods ppo --seeds 0 1 2 --out "
        "docs/paper_levers --runs runs/paper_levers --jobs 2 -- trainer.lanes=8 "
        "trainer.warmup_frames=1250 sac.utd_ratio=0.25 ppo.init_log_std=-1.0 "
        "trainer.outer_iterations=46 trainer.final_evaluation=true", paper_levers_table),
    "hurl_sparse": Table(("docs/hurl_sparse.csv",), "python scripts/hurl_sparse_experiment.py "
                         "--seeds 10 --iterations 50 --out docs/hurl_sparse", hurl_sparse_table),
    "hurl_dense_hopper": Table(("docs/hurl_dense_hopper.csv",),
                               "python scripts/hurl_dense_pipeline.py --seeds 5 --iterations 20 "
                               "--out docs/hurl_dense_hopper", hurl_dense_table),
    "teachers_reacher": Table(("docs/teachers/reacher/robustness_summary.csv",),
                              "python scripts/teachers_compare.py --env reacher --jobs 2",
                              robustness_table),
    "teachers_reacher_ties_by_order": Table(
        ("docs/teachers_ties_by_order/reacher/robustness_summary.csv",),
        "python scripts/teachers_compare.py --env reacher --collect-only --methods plr robust_plr "
        "accel --runs runs/teachers_ties_by_order --out docs/teachers_ties_by_order (runs of "
        "commit 91050c7, ties by buffer order)", robustness_table),
    "teachers_hopper": Table(("docs/teachers/hopper/robustness_summary.csv",),
                             "python scripts/teachers_compare.py --env hopper --jobs 2",
                             robustness_table),
}
# the benchmarks' and the cost sweep's tables
TABLES.update({name: Table(*t) for name, t in {**BENCH, **SWEEPS}.items()})


def markdown(cells: list[list[str]]) -> str:
    """Rows of cells as a markdown table (the first row the header)."""
    lines = ["| " + " | ".join(cells[0]) + " |", "| " + " | ".join("---" for _ in cells[0]) + " |"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in cells[1:]]
    return "\n".join(lines) + "\n"


def render(name: str, root: str) -> str:
    """The whole block of table ``name``: its opening comment, the table, its end."""
    if name in ROOT_TABLES:
        source, command, fn = ROOT_TABLES[name]
        cells = fn(root)
    else:
        t = TABLES[name]
        source, command = ", ".join(t.csvs), t.command
        cells = t.render([read_csv(os.path.join(root, p)) for p in t.csvs])
    written = f" (written by `{command}`)" if command else ""
    head = f"<!-- table {name}: rendered by `python scripts/report.py` from {source}{written} -->\n"
    return head + markdown(cells) + f"<!-- end table {name} -->"


def table_names() -> list[str]:
    """Every table the report renders."""
    return sorted([*TABLES, *ROOT_TABLES])


def doc_files(root: str) -> list[str]:
    out = []
    for d in DOCS:
        p = os.path.join(root, d)
        if os.path.isfile(p):
            out.append(p)
        elif os.path.isdir(p):
            out += sorted(os.path.join(p, f) for f in os.listdir(p) if f.endswith(".md"))
    return out


def update_docs(root: str, check: bool = False) -> dict[str, list[str]]:
    """Re-render every marked table and inline value of the docs under ``root``. Returns
    ``{"changed": [...], "unknown": [...], "found": [...], "values": [...]}`` (table and value
    names; ``changed`` as ``file: name``); writes the changed files unless ``check``."""
    changed, unknown, found, values = [], [], [], []
    for path in doc_files(root):
        with open(path) as f:
            text = f.read()
        rel = os.path.relpath(path, root)

        def sub(m, rel=rel):
            name = m.group("name")
            found.append(name)
            if name not in TABLES and name not in ROOT_TABLES:
                unknown.append(f"{rel}: {name}")
                return m.group(0)
            new = render(name, root)
            if new != m.group(0):
                changed.append(f"{rel}: {name}")
            return new

        def sub_value(m, rel=rel):
            name = m.group("name")
            values.append(name)
            if name not in VALUES:
                unknown.append(f"{rel}: value {name}")
                return m.group(0)
            new = f"<!-- value {name} -->{render_value(name, root)}<!-- end value -->"
            if new != m.group(0):
                changed.append(f"{rel}: value {name}")
            return new

        new_text = VALUE.sub(sub_value, BLOCK.sub(sub, text))
        if new_text != text and not check:
            with open(path, "w") as f:
                f.write(new_text)
    return {"changed": changed, "unknown": unknown, "found": found, "values": values}
