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

import csv
import math
import os
import re
import statistics
from collections.abc import Callable
from dataclasses import dataclass

from .bench_tables import BENCH
from .robustness import robustness_table

DOCS = ("README.md", "docs")
BLOCK = re.compile(r"<!-- table (?P<name>[\w-]+):[^\n]*-->\n(?P<body>.*?)<!-- end table (?P=name) -->",
                   re.S)


@dataclass(frozen=True)
class Table:
    csvs: tuple[str, ...]      # relative to the project root
    command: str               # what writes the CSVs
    render: Callable[[list[list[dict]]], list[list[str]]]  # rows of cells, the header first


def read_csv(path: str) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _f(x, spec: str) -> str:
    """A number as ``spec``; an empty or NaN field as "-"."""
    if x in ("", None):
        return "-"
    x = float(x)
    return "-" if math.isnan(x) else format(x, spec)


def _median(xs) -> float:
    """The median of the numbers among ``xs`` (empty fields and NaN skipped; NaN when none)."""
    vals = [float(x) for x in xs if x not in ("", None)]
    vals = [x for x in vals if not math.isnan(x)]  # an undefined S (no gap) is left out
    return statistics.median(vals) if vals else math.nan


def _where(rows: list[dict], **eq) -> list[dict]:
    return [r for r in rows if all(r[k] == str(v) for k, v in eq.items())]


def _seeds(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=lambda r: int(r["seed"]))


# ------------------------------------------------------------------ the renderers
def cost_bands_table(data):
    (rows,) = data
    out = [["lambda_cost", "path of the grid oracle (the start first)", "moves",
            "shift distance (m)"]]
    for r in rows:
        hi = float(r["lambda_high"])
        span = f"{_f(r['lambda_low'], 'g')} to {_f(hi, 'g')}" if math.isfinite(hi) \
            else f"above {_f(r['lambda_low'], 'g')}"
        out.append([span, r["path"], r["moves"], _f(r["shift_distance"], ".3f")])
    return out


def configurators_table(data):
    (rows,) = data
    names = {"grid_oracle": "grid oracle (bi-level VI on the inner learner's J)", "ppo": "PPO",
             "fixed": "fixed configuration", "random": "random shifts"}
    last = max(int(r["iteration"]) for r in rows)
    out = [["configurator", f"upper return, iteration {last} (seeds 0, 1, 2)", "median"]]
    for m, label in names.items():
        rs = _seeds(_where(rows, method=m, iteration=last))
        vals = [float(r["episode_return"]) for r in rs]
        out.append([label, ", ".join(_f(v, ".2f") for v in vals), _f(_median(vals), ".2f")])
    return out


def paper_scores_table(data):
    (rows,) = data
    methods = ("ppo", "fixed", "random", "grid_oracle")
    out = [["seed", "PPO", "fixed", "random", "grid oracle"]]
    for r in _seeds(rows):
        out.append([r["seed"]] + [f"{_f(r[f'{m}_S'], '.2f')} / {_f(r[f'{m}_S_fresh'], '.2f')}"
                                  for m in methods])
    out.append(["median"] + [f"{_f(_median(r[f'{m}_S'] for r in rows), '.2f')} / "
                             f"{_f(_median(r[f'{m}_S_fresh'] for r in rows), '.2f')}"
                             for m in methods])
    return out


def _physics_rows(rows):
    out = [["objective", "method", "iteration", "final J per seed", "final physics (median)",
            "S median [per seed]", "S_fresh median (seeds where defined)"]]
    for obj in ("cooperative", "adversarial"):
        for m, label in (("grid_oracle", "grid oracle"), ("ppo", "PPO")):
            rs = _seeds(_where(rows, objective=obj, method=m))
            if not rs:
                continue
            S = [float(r["normalized_score"]) for r in rs]
            out.append([
                obj, label, ", ".join(sorted({r["iteration"] for r in rs})),
                ", ".join(_f(r["J_final"], ".1f") for r in rs),
                f"{_f(_median(r['config_final/torso_mass'] for r in rs), '.1f')} kg, "
                f"{_f(_median(r['config_final/friction'] for r in rs), '.2f')}",
                f"{_f(_median(S), '.2f')} [{', '.join(_f(s, '.2f') for s in S)}]",
                _f(_median(r["normalized_score_fresh"] for r in rs), ".2f")])
    return out


def hopper_physics_table(data):
    return _physics_rows(data[0])


def _sweep_table(variant):
    def render(data):
        summary, runs = data
        out = [["lambda_cost", "PPO S median [seeds 0, 1, 2]", "oracle S", "PPO shift (m)",
                "oracle shift (m)", "W*_fresh - W_fixed (oracle runs, median)",
                "W* bias (oracle runs)"]]
        lams = sorted({float(r["lambda_cost"]) for r in summary if r["variant"] == variant})
        for lam in lams:
            def s(method, col, lam=lam):
                (r,) = [r for r in summary if r["variant"] == variant and r["method"] == method
                        and float(r["lambda_cost"]) == lam]
                return r[col]
            ppo = _seeds([r for r in runs if r["variant"] == variant and r["method"] == "ppo"
                          and float(r["lambda_cost"]) == lam])
            orc = [r for r in runs if r["variant"] == variant and r["method"] == "grid_oracle"
                   and float(r["lambda_cost"]) == lam]
            gap = _median(float(r["oracle_W_star_fresh"]) - float(r["oracle_W_fixed"]) for r in orc)
            out.append([
                _f(lam, "g"),
                f"{_f(s('ppo', 'normalized_score_fresh_p50'), '.2f')} "
                f"[{', '.join(_f(r['normalized_score_fresh'], '.2f') for r in ppo)}]",
                _f(s("grid_oracle", "normalized_score_fresh_p50"), ".2f"),
                _f(s("ppo", "shift_distance_p50"), ".3f"),
                _f(s("grid_oracle", "shift_distance_p50"), ".3f"),
                _f(gap, ".1f"), _f(s("grid_oracle", "W_star_bias_p50"), ".2f")])
        return out
    return render


def hurl_sparse_table(data):
    (rows,) = data
    last = max(int(r["iteration"]) for r in rows)
    labels = {"sac": "SAC", "hurl": "HuRL (distance heuristic, lam0 0.5)"}
    out = [["method", "seeds", "iteration", "frames", "success rate p50 [p25, p75]",
            "return p50 [p25, p75]"]]
    for m, label in labels.items():
        (r,) = _where(rows, method=m, iteration=last)
        out.append([label, r["seeds"], r["iteration"], f"{int(r['frames']):,}".replace(",", " "),
                    f"{_f(r['success_rate_p50'], '.3f')} [{_f(r['success_rate_p25'], '.3f')}, "
                    f"{_f(r['success_rate_p75'], '.3f')}]",
                    f"{_f(r['return_p50'], '.1f')} [{_f(r['return_p25'], '.1f')}, "
                    f"{_f(r['return_p75'], '.1f')}]"])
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
                    f"{_f(r['return_p50'], '.1f')} [{_f(r['return_p25'], '.1f')}, "
                    f"{_f(r['return_p75'], '.1f')}]", _f(mean, ".1f")])
    return out


def _final_rows(rows, setting):
    return _seeds(_where(rows, setting=setting, kind="final"))


def main_job_table(data):
    """The default and the two before it, per seed and their medians."""
    (rows,) = data
    out = [["setting", "seed", "last reference", "its wall s", "S (training episode)",
            "S_fresh", "final evaluation S", "S_fresh", "process wall s"]]
    for setting in ("former", "continuous", "default"):
        rs = _final_rows(rows, setting)
        for r in rs:
            out.append([setting, r["seed"], r["iteration"], _f(r["wall_s"], ".0f"),
                        _f(r["normalized_score"], ".3f"), _f(r["normalized_score_fresh"], ".3f"),
                        _f(r["final_S"], ".3f"), _f(r["final_S_fresh"], ".3f"),
                        f"{_f(r['process_wall_s'], '.0f')} ({r['process_note']})"])
        if rs:
            out.append([f"**{setting}**", "**median**", "", _f(_median(r["wall_s"] for r in rs), ".0f")]
                       + [f"**{_f(_median(r[c] for r in rs), '.3f')}**" for c in
                          ("normalized_score", "normalized_score_fresh", "final_S", "final_S_fresh")]
                       + [_f(_median(r["process_wall_s"] for r in rs), ".0f")])
    return out


def main_job_levers_table(data):
    """Every setting measured, one row each: S per seed at the last reference and in the
    final evaluation."""
    (rows,) = data
    out = [["setting", "what differs", "seeds", "S at the last reference (iteration)",
            "final evaluation S", "process wall s"]]
    for setting in dict.fromkeys(r["setting"] for r in rows):
        rs = _final_rows(rows, setting)
        out.append([setting, rs[0]["description"], ", ".join(r["seed"] for r in rs),
                    f"{', '.join(_f(r['normalized_score'], '.2f') for r in rs)} "
                    f"({', '.join(sorted({r['iteration'] for r in rs}))})",
                    ", ".join(_f(r["final_S"], ".2f") for r in rs),
                    f"{', '.join(_f(r['process_wall_s'], '.0f') for r in rs)} "
                    f"({', '.join(sorted({r['process_note'] for r in rs}))})"])
    return out


def paper_levers_table(data):
    """PPO at the longer horizon with the main job's levers, per seed: S at the last reference
    and in the final evaluation, beside the former setting's PPO (docs/paper)."""
    new, old = data
    out = [["seed", "PPO, levers: S / S_fresh at the last reference (iteration)",
            "final evaluation S / S_fresh", "PPO, former setting: S / S_fresh (iteration)"]]
    olds = {r["seed"]: r for r in old}
    rows = _seeds(new)
    for r in rows:
        o = olds.get(r["seed"], {})
        out.append([r["seed"],
                    f"{_f(r['ppo_S'], '.2f')} / {_f(r['ppo_S_fresh'], '.2f')} ({r['ppo_iteration']})",
                    f"{_f(r.get('ppo_final_S'), '.2f')} / {_f(r.get('ppo_final_S_fresh'), '.2f')}",
                    f"{_f(o.get('ppo_S'), '.2f')} / {_f(o.get('ppo_S_fresh'), '.2f')} "
                    f"({o.get('ppo_iteration', '-')})"])
    med = lambda c, rs: _f(_median(r.get(c) for r in rs), ".2f")  # noqa: E731
    out.append(["median", f"{med('ppo_S', rows)} / {med('ppo_S_fresh', rows)}",
                f"{med('ppo_final_S', rows)} / {med('ppo_final_S_fresh', rows)}",
                f"{med('ppo_S', old)} / {med('ppo_S_fresh', old)}"])
    return out


def _sweep_columns(*headers: str):
    """The continual sweep's PPO per lambda_cost, one column per CSV (``headers``): S (final
    evaluation, against W*_fresh) median [per seed]; the rows are the first CSV's lambdas."""
    def render(data):
        out = [["lambda_cost"] + [f"{h}: S median [seeds]" for h in headers]]

        def cell(rows, lam):
            rs = _seeds([r for r in rows if r["variant"] == "continual" and r["method"] == "ppo"
                         and float(r["lambda_cost"]) == lam])
            if not rs:
                return "-"
            S = [r["normalized_score_fresh"] for r in rs]
            return f"{_f(_median(S), '.2f')} [{', '.join(_f(x, '.2f') for x in S)}]"

        for lam in sorted({float(r["lambda_cost"]) for r in data[0]}):
            out.append([_f(lam, "g")] + [cell(rows, lam) for rows in data])
        return out
    return render


sweep_levers_table = _sweep_columns("PPO, levers", "PPO, former setting")
sweep_long_table = _sweep_columns("PPO, levers, 80 iterations", "PPO, levers, 40 iterations",
                                  "PPO, former setting, 40 iterations")


SWEEP = "python scripts/sweep_cost.py --jobs 2"
TABLES: dict[str, Table] = {
    "cost_bands": Table(("docs/cost_bands.csv",), "python scripts/report.py --bands",
                        cost_bands_table),
    "main_job": Table(("docs/main_job.csv",), "python scripts/main_job_seeds.py",
                      main_job_table),
    "main_job_levers": Table(("docs/main_job.csv",), "python scripts/main_job_seeds.py "
                             "--settings SETTING ...", main_job_levers_table),
    "configurators_lambda05": Table(
        ("docs/comparison.csv",), "python scripts/compare.py --seeds 0 1 2 -- "
        "upper.lambda_cost=0.5 trainer.outer_iterations=10", configurators_table),
    "paper_scores": Table(
        ("docs/paper/comparison_scores.csv",), "python scripts/compare.py --config-name paper "
        "--seeds 0 1 2 --out docs/paper --runs runs/paper --executor ray", paper_scores_table),
    "hopper_physics": Table(("docs/hopper_physics/summary.csv",),
                            "python scripts/physics_experiment.py", hopper_physics_table),
    "hopper_physics_adapt": Table(
        ("docs/hopper_physics_adapt/summary.csv",),
        "python scripts/physics_experiment.py --runs runs/hopper_flagship_adapt --out "
        "docs/hopper_physics_adapt -- upper.phase_frames=200 trainer.outer_iterations=25 "
        "trainer.lanes=2 trainer.oracle_every=24 trainer.figure_every=24 "
        "trainer.reward_scale=1.0 trainer.reference_phase_frames=200", hopper_physics_table),
    "sweep_continual": Table(("docs/sweep_cost_summary.csv", "docs/sweep_cost.csv"), SWEEP,
                             _sweep_table("continual")),
    "sweep_stationary": Table(("docs/sweep_cost_summary.csv", "docs/sweep_cost.csv"), SWEEP,
                              _sweep_table("stationary")),
    "paper_levers": Table(
        ("docs/paper_levers/comparison_scores.csv", "docs/paper/comparison_scores.csv"),
        "python scripts/compare.py --config-name paper --methods ppo --seeds 0 1 2 --out "
        "docs/paper_levers --runs runs/paper_levers --executor ray -- trainer.lanes=8 "
        "trainer.warmup_frames=1250 sac.utd_ratio=0.25 ppo.init_log_std=-1.0 "
        "trainer.outer_iterations=46 trainer.final_evaluation=true", paper_levers_table),
    "sweep_levers": Table(
        ("docs/sweep_levers/sweep_cost.csv", "docs/sweep_cost.csv"),
        "python scripts/sweep_cost.py --jobs 2 --lambdas 50 100 --methods ppo --variants "
        "continual --runs runs/sweep_levers --out docs/sweep_levers -- trainer.lanes=8 "
        "sac.utd_ratio=0.25 ppo.init_log_std=-1.0", sweep_levers_table),
    "sweep_long": Table(
        ("docs/sweep_long/sweep_cost.csv", "docs/sweep_levers/sweep_cost.csv",
         "docs/sweep_cost.csv"),
        "python scripts/sweep_cost.py --jobs 2 --lambdas 0 10 25 50 100 --methods ppo --variants "
        "continual --runs runs/sweep_long --out docs/sweep_long --inner-init "
        "runs/sweep_levers/inner_init/ckpt.pt -- trainer.lanes=8 sac.utd_ratio=0.25 "
        "ppo.init_log_std=-1.0 trainer.outer_iterations=80", sweep_long_table),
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
TABLES.update({name: Table(*t) for name, t in BENCH.items()})  # the benchmarks' tables


def markdown(cells: list[list[str]]) -> str:
    """Rows of cells as a markdown table (the first row the header)."""
    lines = ["| " + " | ".join(cells[0]) + " |", "| " + " | ".join("---" for _ in cells[0]) + " |"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in cells[1:]]
    return "\n".join(lines) + "\n"


def render(name: str, root: str) -> str:
    """The whole block of table ``name``: its opening comment, the table, its end."""
    t = TABLES[name]
    data = [read_csv(os.path.join(root, p)) for p in t.csvs]
    head = (f"<!-- table {name}: rendered by `python scripts/report.py` from "
            f"{', '.join(t.csvs)} (written by `{t.command}`) -->\n")
    return head + markdown(t.render(data)) + f"<!-- end table {name} -->"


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
    """Re-render every marked table of the docs under ``root``. Returns ``{"changed": [...],
    "unknown": [...], "found": [...]}`` (table names; ``changed`` as ``file: name``); writes
    the changed files unless ``check``."""
    changed, unknown, found = [], [], []
    for path in doc_files(root):
        with open(path) as f:
            text = f.read()

        def sub(m, path=path):
            name = m.group("name")
            found.append(name)
            if name not in TABLES:
                unknown.append(f"{os.path.relpath(path, root)}: {name}")
                return m.group(0)
            new = render(name, root)
            if new != m.group(0):
                changed.append(f"{os.path.relpath(path, root)}: {name}")
            return new

        new_text = BLOCK.sub(sub, text)
        if new_text != text and not check:
            with open(path, "w") as f:
                f.write(new_text)
    return {"changed": changed, "unknown": unknown, "found": found}
