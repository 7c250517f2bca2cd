"""Seed 001's sparse-Reacher experiment: SAC against HuRL (distance heuristic), many seeds.

    python scripts/hurl_sparse_experiment.py                      # 10 seeds, the yaml's budget
    python scripts/hurl_sparse_experiment.py --seeds 10 --iterations 50 --jobs 2
    python scripts/hurl_sparse_experiment.py --plot-only          # figure from what finished

Every run uses ``configs/hurl_sparse_reacher.yaml`` (Table 2; ``--override`` adds Hydra
overrides); SAC is the same config with ``sac.hurl.enabled=false``. Runs are concurrent
Ray tasks of one CPU each. Each writes ``RUN_DIR/<method>/seed<k>/curve.json`` after every
iteration and a checkpoint every few, so a rerun skips finished runs, resumes killed
ones, and extends finished ones when ``--iterations`` grows. Then the 25th/50th/75th
percentiles over seeds of the evaluation return and success rate per iteration go to
``OUT.csv`` and ``OUT.png`` (``--out``, default ``docs/hurl_sparse``), each run's last
iteration to ``OUT_runs.csv`` with their IQM, median and mean [95% CI] and P(HuRL > SAC)
(rliable) in ``OUT_summary.csv``, and a summary of the last iteration to
``RUN_DIR/summary.json`` and stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from bilevel_torchrl.config import compose
from bilevel_torchrl.console import count, path_arg
from bilevel_torchrl.experiments import runner
from bilevel_torchrl.experiments.curves import (
    final_summary,
    gather_curves,
    percentile_rows,
    plot_percentiles,
    write_final_intervals,
    write_rows_csv,
    write_summary,
)
from bilevel_torchrl.experiments.runner import Run

METHODS = ("sac", "hurl")
LABELS = {"sac": "SAC", "hurl": "HuRL (distance heuristic, lam0 0.5)"}


def jobs_for(cfg: dict, run_dir: str, seeds: list[int], iterations: int,
             methods=METHODS) -> list[dict]:
    """One ``run_curve`` job per method and seed."""
    out = []
    # Seed-major: the methods of a seed run side by side, so that a grid stopped part-way
    # has paired seeds of every method (a later run finishes the rest).
    for seed in seeds:
        for method in methods:
            sac = json.loads(json.dumps(cfg["sac"]))
            sac["seed"] = seed
            sac["hurl"]["num_iters"] = iterations
            if method == "sac":
                sac["hurl"]["enabled"] = False
            out.append({"run_dir": os.path.join(run_dir, method, f"seed{seed}"), "sac": sac,
                        "env": cfg["env"], "iterations": iterations,
                        "eval_episodes": int(cfg["train"]["eval_episodes"]),
                        "meta": {"method": method, "seed": seed}})
    return out


def report(run_dir: str, out: str, iterations: int | None, elapsed: float | None) -> dict:
    curves = gather_curves(run_dir, METHODS)
    rows = percentile_rows(curves)
    if not rows:
        raise SystemExit(f"hurl_sparse_experiment.py: no finished iteration under {run_dir}")
    write_rows_csv(rows, out + ".csv")
    seeds = {m: len(cs) for m, cs in curves.items()}
    frames = max(r["frames"] for r in rows)
    plot_percentiles(rows, out + ".png", labels=LABELS, title=(
        f"Sparse Reacher (seed 001, Table 2): 25/50/75th percentiles over seeds "
        f"({frames} frames at the last iteration)"))
    write_final_intervals(curves, out, baseline="sac")
    final = final_summary(rows)
    return write_summary(run_dir, out, curves, final, elapsed, iterations=iterations,
                         seeds=seeds)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run-dir", type=path_arg, default="runs/hurl_sparse")
    ap.add_argument("--out", type=path_arg, default="docs/hurl_sparse", help="prefix of the CSV and PNG")
    ap.add_argument("--seeds", type=count(1), default=10, help="seeds 0 .. N-1")
    ap.add_argument("--iterations", type=count(1), default=None,
                    help="iterations per run (default: train.total_frames / frames_per_batch)")
    ap.add_argument("--config-name", default="hurl_sparse_reacher")
    ap.add_argument("--override", nargs="*", default=[], help="Hydra overrides of the config")
    ap.add_argument("--plot-only", action="store_true")
    runner.add_arguments(ap)
    a = ap.parse_args(argv)
    placement = runner.placement_from(a, ap)
    for name in ("seeds",):
        if getattr(a, name) < 1:
            ap.error(f"--{name.replace('_', '-')}: must be >= 1, got {getattr(a, name)}")
    cfg = compose(a.config_name, a.override)
    fpb = int(cfg["sac"]["frames_per_batch"])
    iterations = a.iterations if a.iterations is not None else \
        int(cfg["train"]["total_frames"]) // fpb
    if iterations < 1:
        ap.error(f"--iterations: must be >= 1, got {iterations}")
    if a.plot_only:
        report(a.run_dir, a.out, iterations, None)
        return
    jobs = jobs_for(cfg, a.run_dir, list(range(a.seeds)), iterations)
    # Every config is checked here, before any task starts.
    from bilevel_torchrl.envs import InnerEnvConfig
    from bilevel_torchrl.inner import SACConfig

    for j in jobs:
        SACConfig.from_dict(j["sac"])
    InnerEnvConfig.from_dict(cfg["env"])
    print(f"{len(jobs)} runs ({len(METHODS)} methods x {a.seeds} seeds) of {iterations} "
          f"iterations x {fpb} frames", flush=True)
    t0 = time.perf_counter()

    def done(run, rec):
        curve = rec["result"]
        r = curve["records"][-1]
        print(f"[{time.perf_counter() - t0:7.0f} s] {run.labels['method']} seed "
              f"{run.labels['seed']}: iteration {r['iteration']}, return {r['return']:.1f}, "
              f"success {r.get('success_rate', float('nan')):.2f} ({curve['wall_s']:.0f} s)",
              flush=True)

    try:
        runner.run_grid([Run(j["run_dir"], "curve", j, j["meta"]) for j in jobs], placement,
                        on_result=done)
    except runner.GridError as err:
        print(f"hurl_sparse_experiment.py: {err}", file=sys.stderr)
        return err.status
    report(a.run_dir, a.out, iterations, time.perf_counter() - t0)


if __name__ == "__main__":
    sys.exit(main())
