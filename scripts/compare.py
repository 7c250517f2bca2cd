"""Compare configurators on configurable Reacher: PPO, fixed, random shifts, the grid oracle.

Each (method, seed) is one run of the nested trainer with the same config
(`--config-name`, Hydra overrides after `--`), placed by the experiment runner
(``bilevel_torchrl.experiments.runner``); the figure shows the 25th, 50th and 75th
percentiles over seeds of the upper return per outer episode.

    python scripts/compare.py                                     # configs/compare.yaml, seeds 0-9
    python scripts/compare.py --config-name smoke --seeds 0 1 --out /tmp/cmp
    python scripts/compare.py --methods ppo fixed -- upper.lambda_cost=0.2
    python scripts/compare.py --jobs 2                            # two runs at a time
    python scripts/compare.py --ray-address HOST:PORT             # the grid as Ray tasks

Writes <out>/comparison.csv (one row per method, seed and outer iteration, with the run's
final evaluation S and config digest),
<out>/comparison_scores.csv (per seed, each method's normalized score on the last grid
reference and of its final evaluation, paired by seed; also printed),
<out>/comparison_summary.csv (per score and method: n, IQM, median and mean [95% CI] over
seeds, and the probability of improvement over ``--baseline`` [95% CI], from rliable),
<out>/comparison_profile.png (the performance profile of the final evaluation's S) and
<out>/comparison.png ("Performance comparison of configurable Reacher").

Each run keeps its own folder <runs>/<method>_seed<seed> (checkpoints, summary.json,
history.json). A rerun skips the finished runs and resumes the ones that stopped part-way,
so a long grid can be stopped and continued; a run that <out>/comparison.csv records under its
config digest is read from the CSV, folder or not, so the grid goes on from a clone. Under
Ray (``--ray``, ``--ray-address``) each run is a task of ``--cpus-per-run`` CPUs whose lane
groups run in the task's process (``executor=serial``, the same numbers), since the grid itself
is what fills the CPUs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from bilevel_torchrl import provenance
from bilevel_torchrl.config import compose, split_overrides
from bilevel_torchrl.console import count, path_arg
from bilevel_torchrl.experiments import runner
from bilevel_torchrl.experiments.cells import earlier_rows
from bilevel_torchrl.experiments.intervals import ci_text, performance_profile, summarize
from bilevel_torchrl.experiments.runner import Run
from bilevel_torchrl.experiments.tasks import read_history, read_summary
from bilevel_torchrl.provenance import COLUMN
from bilevel_torchrl.records import atomic_write_csv
from bilevel_torchrl.trainer import CONFIGURATORS
from bilevel_torchrl.trainer.config import TEACHER_KINDS

METHODS = CONFIGURATORS  # the trainer's configurators, in their order
LABELS = {"ppo": "PPO configurator", "fixed": "fixed configuration", "random": "random shifts",
          "grid_oracle": "grid oracle (bi-level VI)"}


def grid(config_name: str, methods, seeds, runs: str, overrides: list[str],
         config_dir: str | None = None) -> list[Run]:
    """The runs: every method x seed, in <runs>/<method>_seed<seed>."""
    return [Run(os.path.join(runs, f"{m}_seed{s}"), "bilevel",
                {"config_name": config_name, "config_dir": config_dir,
                 "overrides": [*overrides, f"trainer.configurator={m}", f"trainer.seed={s}"]},
                {"method": m, "seed": s})
            for m in methods for s in seeds]


def paired_scores(hists: dict, finals: dict | None = None) -> list[dict]:
    """Per seed, each method's normalized score S on the last iteration that has a grid
    reference (and, in ``finals``, its final evaluation's): one row per seed, so that
    methods are compared on the same seed (paired)."""
    out = []
    finals = finals or {}
    for s in sorted({seed for _, seed in hists}):
        row = {"seed": s}
        for m in METHODS:
            hist = [h for h in hists.get((m, s), []) if h.get("normalized_score") is not None]
            if hist:
                row[f"{m}_iteration"] = hist[-1]["iteration"]
                row[f"{m}_S"] = hist[-1]["normalized_score"]
                row[f"{m}_S_fresh"] = hist[-1].get("normalized_score_fresh")
            fe = finals.get((m, s))
            if fe:
                row[f"{m}_final_S"] = fe.get("normalized_score")
                row[f"{m}_final_S_fresh"] = fe.get("normalized_score_fresh")
        if len(row) > 1:
            out.append(row)
    return out


def print_scores(scores: list[dict]) -> None:
    """The paired table: S (against W*) and S_fresh (against W* on fresh episodes) per seed."""
    methods = [m for m in METHODS if any(f"{m}_S" in r for r in scores)]
    fmt = lambda v: "      -" if v is None else f"{v:7.3f}"  # noqa: E731
    print("normalized score S = (R - W_fixed) / (W* - W_fixed) on the last reference, per seed "
          "(S / S with the fresh W*)")
    print("seed " + "".join(f"{m:>18}" for m in methods))
    for r in scores:
        print(f"{r['seed']:>4} " + "".join(f"  {fmt(r.get(f'{m}_S'))}/{fmt(r.get(f'{m}_S_fresh'))}"
                                            for m in methods))


def plot(rows: list[dict], path: str, title: str) -> None:
    from bilevel_torchrl.plotting import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for m in METHODS:
        mine = [r for r in rows if r["method"] == m]
        if not mine:
            continue
        its = sorted({r["iteration"] for r in mine})
        vals = np.array([[r["episode_return"] for r in mine if r["iteration"] == i] for i in its])
        q25, q50, q75 = np.percentile(vals, [25, 50, 75], axis=1)
        ax.plot(its, q50, label=LABELS[m])
        ax.fill_between(its, q25, q75, alpha=0.25)
    ax.set_xlabel("outer iteration (one outer episode per lane)")
    ax.set_ylabel("upper return per outer episode")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path)


def history_rows(hists: dict, digests: dict | None = None, finals: dict | None = None) -> list[dict]:
    """One row per method, seed and outer iteration of the runs' histories, each with its
    run's final evaluation's S (``finals``) and config digest (``digests``, both by (method,
    seed)) when given: a run's row holds all that its scores need."""
    rows = []
    digests, finals = digests or {}, finals or {}
    for (m, s), hist in sorted(hists.items(), key=lambda kv: (METHODS.index(kv[0][0]), kv[0][1])):
        for h in hist:
            rows.append({"method": m, "seed": s, "iteration": h["iteration"],
                         "outer_steps": h["outer_steps"], "inner_frames": h["inner_frames"],
                         "episode_return": h["episode_return"], "J_mean": h["J_mean"],
                         "J_final": h.get("J_final"),
                         "cost_mean": h["cost_mean"],
                         # empty on iterations without a reference (trainer.oracle_every)
                         "oracle_W_star": h.get("oracle_W_star"),
                         "oracle_W_star_fresh": h.get("oracle_W_star_fresh"),
                         "oracle_W_fixed": h.get("oracle_W_fixed"),
                         "normalized_score": h.get("normalized_score"),
                         "normalized_score_fresh": h.get("normalized_score_fresh"),
                         "J_grid_stderr": h.get("J_grid_stderr"),
                         "J_grid_neighbour_diff": h.get("J_grid_neighbour_diff"),
                         # the grid search's J range (the adversary's worst case is the min)
                         "J_grid_min": h.get("J_grid_min"), "J_grid_max": h.get("J_grid_max"),
                         # the mean final configuration over lanes, per parameter
                         **{k: val for k, val in h.items()
                            if k.startswith("config_final/") or k in ("target_x_final",
                                                                       "target_y_final")},
                         **({"final_S": finals[m, s].get("normalized_score"),
                             "final_S_fresh": finals[m, s].get("normalized_score_fresh")}
                            if finals.get((m, s)) else {}),
                         **({"config_digest": digests[m, s]} if (m, s) in digests else {}),
                         # a row read back from comparison.csv keeps where it was measured
                         **({COLUMN: h[COLUMN]} if h.get(COLUMN) else {})})
    return rows


#: A run's coordinates in comparison.csv.
KEYS = ("method", "seed")


def recorded_runs(out: str) -> tuple[dict, dict]:
    """The histories and final evaluations by (method, seed) that <out>/comparison.csv
    records (runs with a digest only, each row carrying it): what a run recorded there gives
    without its folder."""
    rows = earlier_rows(os.path.join(out, "comparison.csv"), ("method",),
                        ("seed", "iteration", "outer_steps", "inner_frames"))
    hists, finals = {}, {}
    for r in rows:
        if r.get("config_digest"):
            key = (r["method"], r["seed"])
            hists.setdefault(key, []).append(r)
            if r.get("final_S") is not None or r.get("final_S_fresh") is not None:
                finals[key] = {"normalized_score": r.get("final_S"),
                               "normalized_score_fresh": r.get("final_S_fresh")}
    return hists, finals


def summary_rows(scores: list[dict], baseline: str = "fixed") -> list[dict]:
    """Per score (S on the last reference, S of the final evaluation, each against W* and the
    fresh W*) and method: n, IQM, median and mean [95% CI] over seeds and the probability of
    improvement over ``baseline`` (:func:`~bilevel_torchrl.experiments.intervals.summarize`)."""
    out = []
    for metric in SCORES:
        per = {m: [r[f"{m}_{metric}"] for r in scores if r.get(f"{m}_{metric}") is not None]
               for m in METHODS if any(f"{m}_{metric}" in r for r in scores)}
        if per:
            base = baseline if baseline in per else None
            out += [{"metric": metric, **row} for row in summarize(per, baseline=base)]
    return out


SCORES = ("final_S", "final_S_fresh", "S", "S_fresh")  # the columns of comparison_scores.csv


def write_summary(scores: list[dict], out: str, baseline: str, methods) -> None:
    """comparison_summary.csv (a summary of the scores: no environment of its own), printed,
    and the performance profile of the final evaluation's S (else the last reference's)."""
    summary = summary_rows(scores, baseline)
    atomic_write_csv(summary, os.path.join(out, "comparison_summary.csv"),
                     record_environment=False)
    for r in summary:
        poi = "" if r["poi"] == "" else f", P(> {baseline}) {ci_text(r, 2, 'poi')}"
        print(f"{r['metric']:>14} {r['method']:>12}: IQM {ci_text(r)} (n = {r['n']}){poi}")
    for key, what in (("final_S", "S of the final evaluation"), ("S", "S at the last reference")):
        per = {m: [r[f"{m}_{key}"] for r in scores if r.get(f"{m}_{key}") is not None]
               for m in methods}
        if performance_profile(per, os.path.join(out, "comparison_profile.png"), what,
                               "Configurators over seeds"):
            return


def main(argv=None, prepare=None) -> int:
    """The CLI; ``prepare()`` (a caller's warm start, say) is called once before the first
    run to run starts, and not at all when none is to run."""
    argv = sys.argv[1:] if argv is None else argv
    argv, overrides = split_overrides(argv)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--config-name", default="compare")
    ap.add_argument("--config-dir", type=path_arg, default=None,
                    help="folder of the config (default: configs/)")
    ap.add_argument("--seeds", type=count(), nargs="+", default=list(range(10)))
    ap.add_argument("--methods", nargs="+", choices=METHODS,
                    default=[m for m in METHODS if m not in TEACHER_KINDS],
                    help="default: every configurator but the teachers (scripts/teachers_compare.py)")
    ap.add_argument("--baseline", default="fixed", choices=METHODS,
                    help="the method each other is compared with (probability of improvement)")
    ap.add_argument("--out", type=path_arg, default="docs",
                    help="folder of comparison.csv and comparison.png")
    ap.add_argument("--runs", type=path_arg, default="runs/compare",
                    help="folder of the runs' events/checkpoints")
    ap.add_argument("--from-csv", action="store_true",
                    help="comparison_summary.csv and the profile from <out>/comparison_scores.csv "
                         "(no runs)")
    runner.add_arguments(ap)
    a = ap.parse_args(argv)
    placement = runner.placement_from(a, ap)
    if a.from_csv:
        from bilevel_torchrl.experiments.cells import read_typed

        scores = read_typed(os.path.join(a.out, "comparison_scores.csv"), ints=("seed",))
        write_summary(scores, a.out, a.baseline, [m for m in METHODS if f"{m}_S" in scores[0]
                                                  or f"{m}_final_S" in scores[0]])
        return 0
    from bilevel_torchrl.config import ConfigError, load_config

    try:  # every bad field, before any run starts
        raw = compose(a.config_name, overrides, *([a.config_dir] if a.config_dir else []))
        load_config(raw)
    except ConfigError as err:
        print(f"compare.py: {err}", file=sys.stderr)
        return 2
    os.makedirs(a.out, exist_ok=True)
    runs = grid(a.config_name, a.methods, a.seeds, os.path.abspath(a.runs), overrides,
                a.config_dir and os.path.abspath(a.config_dir))
    t0 = time.perf_counter()

    def report(run, rec):
        f = rec["result"]["final"]
        print(f"{run.labels['method']:>12} seed {run.labels['seed']}: final upper return "
              f"{f.get('episode_return', float('nan')):.3f} ({time.perf_counter() - t0:.0f} s "
              f"since the start)", flush=True)

    # a run comparison.csv records under its config digest (measured here or on another
    # machine) is not run again: its rows come from the CSV, folder or not
    seen_hists, seen_finals = recorded_runs(a.out)
    recorded = runner.recorded_in([r for h in seen_hists.values() for r in h], KEYS)
    try:
        records = runner.run_grid(runs, placement, on_result=report, recorded=recorded,
                                  prepare=prepare)
    except runner.GridError as err:
        print(f"compare.py: {err}", file=sys.stderr)
        return err.status
    hists, finals, digests = {}, {}, {}
    for r in runs:  # the CSVs hold this grid's runs, no others
        key = (r.labels["method"], r.labels["seed"])
        if r.folder in records:  # run now, or found done in its folder
            hists[key] = read_history(r.folder)
            finals[key] = read_summary(r.folder)["final_evaluation"]
            if records[r.folder].get("digest"):
                digests[key] = records[r.folder]["digest"]
        else:
            hists[key], digests[key] = seen_hists[key], seen_hists[key][0]["config_digest"]
            if key in seen_finals:
                finals[key] = seen_finals[key]
    rows = history_rows(hists, digests, finals)
    print(f"grid of {len(runs)} runs: {time.perf_counter() - t0:.0f} s ({placement.kind})")
    csv_path = atomic_write_csv(rows, os.path.join(a.out, "comparison.csv"))
    scores = paired_scores(hists, finals)
    here = provenance.current()[0]
    for row in scores:  # a seed's score row names where its runs were measured
        where = {(h[0].get(COLUMN) if h else None) or here
                 for (m, seed), h in hists.items() if seed == row["seed"]}
        row[COLUMN] = " + ".join(sorted(where))
    if scores:
        atomic_write_csv(scores, os.path.join(a.out, "comparison_scores.csv"))
        print_scores(scores)
        write_summary(scores, a.out, a.baseline, a.methods)
    else:  # no reference: no scores, and none left from another grid in this folder
        for name in ("comparison_scores.csv", "comparison_summary.csv"):
            if os.path.exists(os.path.join(a.out, name)):
                os.remove(os.path.join(a.out, name))
    png = os.path.join(a.out, "comparison.png")
    env_id = (raw.get("env") or {}).get("id") or "Reacher"
    plot(rows, png, f"Performance comparison of configurable {env_id}")
    print(f"wrote {csv_path} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
