"""Cost sweep: PPO beside the grid oracle at several values of upper.lambda_cost.

Each (variant, lambda_cost, method, seed) is one nested-trainer run of the same config
(`--config-name`, Hydra overrides after `--`), followed by a final evaluation of the
trained configurator: J on the grid and the grid oracle's W* (re-evaluated on fresh
episodes too, W*_fresh) from the final inner learner, then one deterministic outer episode
per lane. The figure shows, against lambda_cost, the 25th, 50th and 75th percentiles over
seeds of the total shift distance of that episode, its final J, its discounted upper return
and its normalized score S = (R - W_fixed) / (W*_fresh - W_fixed).

Variants (both by default):
    continual    upper.inner_reset=none: the inner learner carries on from episode to
                 episode (a non-stationary upper MDP); the configurator also sees the
                 learner's frames (upper.features=[time,frames_trained])
    stationary   upper.inner_reset=per_episode: every outer episode starts from the same
                 learner, so J depends only on the configuration sequence (as in seed 000)

Both start from one inner SAC pretrained on random targets (`--inner-init auto`: trained
once with scripts/train_sac.py into <runs>/inner_init; `--inner-init none`: fresh learners).

Resumable: each run writes <runs>/<variant>/lambda<value>/<method>_seed<s>/result.json
atomically when it is done, and a rerun skips the runs that have one (a run cut short
resumes from its checkpoint); the figure and the CSVs are drawn from whatever results exist.

    python scripts/sweep_cost.py --jobs 2                       # configs/sweep.yaml
    python scripts/sweep_cost.py --plot-only                    # figure and CSVs only
    python scripts/sweep_cost.py --lambdas 0 1.45 2.3 --methods ppo grid_oracle \\
        --inner-init none --runs /tmp/sw --out /tmp/sw -- inner=analytic upper.phase_frames=0

Writes <out>/sweep_cost.csv (one row per run), <out>/sweep_cost_summary.csv (percentiles
over seeds) and <out>/sweep_cost.png.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import shutil
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, ROOT)

from bilevel_torchrl.checkpoint import atomic_write_csv, atomic_write_json  # noqa: E402
from bilevel_torchrl.config import compose, split_overrides  # noqa: E402
from bilevel_torchrl.experiments.inner_init import resolve_inner_init  # noqa: E402
from bilevel_torchrl.trainer.final import final_evaluation  # noqa: E402

METHODS = ("ppo", "grid_oracle")
LABELS = {"ppo": "PPO configurator", "grid_oracle": "grid oracle (bi-level VI)"}
VARIANTS = {
    "continual": ["upper.inner_reset=none", "upper.features=[time,frames_trained]"],
    "stationary": ["upper.inner_reset=per_episode", "upper.features=[time]"],
}
LAMBDAS = (0.0, 10.0, 25.0, 50.0, 100.0)
PANELS = (("shift_distance", "total shift distance (m)"), ("J_final", "final J"),
          ("upper_return", "upper return (discounted)"),
          ("normalized_score_fresh", "normalized score S (fresh W*)"))
RESULT = "result.json"


# --------------------------------------------------------------------------- runs
def task_folder(runs: str, variant: str, lam: float, method: str, seed: int) -> str:
    return os.path.join(runs, variant, f"lambda{lam:g}", f"{method}_seed{seed}")


def write_json(obj, path: str) -> None:
    """``obj`` as JSON at ``path``, atomically."""
    atomic_write_json(obj, path, indent=2)


def run_task(spec: dict) -> dict:
    """One run and its final evaluation; returns its result (read back if already done)."""
    from bilevel_torchrl.checkpoint import list_checkpoints
    from bilevel_torchrl.config import load_config
    from bilevel_torchrl.factory import make_trainer

    folder = spec["folder"]
    path = os.path.join(folder, RESULT)
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    import torch

    torch.set_num_threads(spec.get("threads", 1))
    overrides = list(spec["overrides"]) + VARIANTS[spec["variant"]] + [
        f"upper.lambda_cost={spec['lambda_cost']}", f"trainer.configurator={spec['method']}",
        f"trainer.seed={spec['seed']}", "trainer.progress=false", f"run_dir={folder}"]
    if spec.get("inner_init"):
        overrides.append(f"inner_init={spec['inner_init']}")
    cfg = load_config(compose(spec["config_name"], overrides, spec.get("config_dir") or
                              os.path.join(ROOT, "configs")))
    t0 = time.perf_counter()
    # a run cut short goes on from its checkpoint
    trainer = make_trainer(cfg, resume=folder if list_checkpoints(folder) else None)
    try:
        resumed = trainer.resumed_from
        history = trainer.run()
        if trainer.iteration < cfg.trainer.outer_iterations:
            raise RuntimeError(f"{folder}: stopped at outer iteration {trainer.iteration} of "
                               f"{cfg.trainer.outer_iterations}; rerun to resume it")
        result = final_evaluation(trainer)
    finally:
        trainer.close()
    last = history[-1] if history else {}
    result.update({
        "variant": spec["variant"], "method": spec["method"],
        "lambda_cost": float(spec["lambda_cost"]), "seed": int(spec["seed"]),
        "outer_iterations": trainer.iteration, "inner_frames": trainer.inner_frames,
        "train_episode_return": last.get("episode_return"),
        "wall_s": time.perf_counter() - t0, "resumed_from": resumed,
    })
    write_json(result, path)
    if not spec.get("keep_checkpoints"):  # the result is in; checkpoints are tens of MB
        for sub in ("checkpoints", "groups"):
            shutil.rmtree(os.path.join(folder, sub), ignore_errors=True)
    return result


# --------------------------------------------------------------------- figure, CSVs
def read_results(runs: str) -> list[dict]:
    out = []
    for path in sorted(glob.glob(os.path.join(runs, "*", "lambda*", "*", RESULT))):
        with open(path) as f:
            out.append(json.load(f))
    return out


def _finite(values) -> np.ndarray:
    a = np.array([np.nan if v is None else float(v) for v in values], dtype=float)
    return a[np.isfinite(a)]


def summarize(rows: list[dict]) -> list[dict]:
    """Percentiles (25, 50, 75) over seeds per (variant, method, lambda_cost) and metric."""
    out = []
    keys = sorted({(r["variant"], r["method"], r["lambda_cost"]) for r in rows})
    metrics = [k for k, _ in PANELS] + ["normalized_score", "oracle_W_star", "oracle_W_star_fresh",
                                         "W_star_bias", "oracle_plan_shift_distance",
                                         "J_grid_stderr", "J_grid_neighbour_diff", "J_stderr"]
    for variant, method, lam in keys:
        mine = [r for r in rows if (r["variant"], r["method"], r["lambda_cost"]) ==
                (variant, method, lam)]
        row = {"variant": variant, "method": method, "lambda_cost": lam, "seeds": len(mine)}
        for m in metrics:
            vals = _finite(r.get(m) for r in mine)
            q = np.percentile(vals, [25, 50, 75]) if len(vals) else [math.nan] * 3
            row.update({f"{m}_p25": q[0], f"{m}_p50": q[1], f"{m}_p75": q[2]})
        out.append(row)
    return out


def write_csv(rows: list[dict], path: str) -> None:
    atomic_write_csv(rows, path)


def plot(summary: list[dict], path: str, title: str) -> None:
    from bilevel_torchrl.plotting import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.8))
    colors = {"ppo": "tab:blue", "grid_oracle": "tab:orange"}
    styles = {"continual": "-", "stationary": "--"}
    for ax, (metric, label) in zip(axes, PANELS, strict=True):
        for variant in sorted({r["variant"] for r in summary}):
            for method in METHODS:
                mine = sorted((r for r in summary if r["variant"] == variant
                               and r["method"] == method), key=lambda r: r["lambda_cost"])
                if not mine:
                    continue
                x = [r["lambda_cost"] for r in mine]
                ax.plot(x, [r[f"{metric}_p50"] for r in mine], styles.get(variant, ":"),
                        marker="o", ms=3, color=colors[method],
                        label=f"{LABELS[method]}, {variant}")
                ax.fill_between(x, [r[f"{metric}_p25"] for r in mine],
                                [r[f"{metric}_p75"] for r in mine], color=colors[method],
                                alpha=0.15)
        ax.set_xlabel("lambda_cost")
        ax.set_title(label, fontsize=10)
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    save_figure(fig, path)


def report(rows: list[dict], out: str) -> None:
    os.makedirs(out, exist_ok=True)
    rows = sorted(rows, key=lambda r: (r["variant"], r["method"], r["lambda_cost"], r["seed"]))
    summary = summarize(rows)
    write_csv(rows, os.path.join(out, "sweep_cost.csv"))
    write_csv(summary, os.path.join(out, "sweep_cost_summary.csv"))
    plot(summary, os.path.join(out, "sweep_cost.png"),
         "Cost sweep: medians and 25-75th percentiles over seeds")
    for r in summary:
        print(f"{r['variant']:>10} {r['method']:>11} lambda_cost {r['lambda_cost']:>7g}: "
              f"S {r['normalized_score_fresh_p50']:.3f} (fresh W*), shift "
              f"{r['shift_distance_p50']:.3f}, final J {r['J_final_p50']:.3f}, W* bias "
              f"{r['W_star_bias_p50']:.3f} ({r['seeds']} seeds)")
    print(f"wrote {out}/sweep_cost.csv, sweep_cost_summary.csv and sweep_cost.png")


# ---------------------------------------------------------------------------- main
def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    argv, overrides = split_overrides(argv)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--config-name", default="sweep")
    ap.add_argument("--lambdas", type=float, nargs="+", default=list(LAMBDAS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--runs", default="runs/sweep_cost", help="folder of the runs and results")
    ap.add_argument("--out", default="docs", help="folder of the figure and the CSVs")
    ap.add_argument("--jobs", type=int, default=1,
                    help="runs at once (1: in this process; more: Ray tasks, 1 thread each)")
    ap.add_argument("--inner-init", default="auto",
                    help="auto (pretrain once into <runs>/inner_init), none, or a checkpoint")
    ap.add_argument("--pretrain-frames", type=int, default=20000)
    ap.add_argument("--keep-checkpoints", action="store_true",
                    help="keep each finished run's checkpoints (tens of MB per run)")
    ap.add_argument("--plot-only", action="store_true", help="only the figure and the CSVs")
    a = ap.parse_args(argv)
    if a.jobs < 1:
        ap.error(f"--jobs: must be >= 1, got {a.jobs}")
    if not a.plot_only:
        from bilevel_torchrl.config import ConfigError, load_config

        try:  # every bad field, before any run starts
            cfg = load_config(compose(a.config_name, overrides))
        except ConfigError as err:
            print(f"sweep_cost.py: {err}", file=sys.stderr)
            return 2
        try:
            inner_init = resolve_inner_init(a.inner_init, cfg, a.runs, a.pretrain_frames, ROOT)
        except subprocess.CalledProcessError as err:
            print(f"sweep_cost.py: pretraining the inner SAC failed (exit status "
                  f"{err.returncode})", file=sys.stderr)
            return 2
        specs = [{"folder": task_folder(a.runs, v, lam, m, s), "variant": v, "lambda_cost": lam,
                  "method": m, "seed": s, "config_name": a.config_name, "overrides": overrides,
                  "inner_init": inner_init and os.path.abspath(inner_init),
                  "keep_checkpoints": a.keep_checkpoints}
                 for v in a.variants for lam in a.lambdas for m in a.methods for s in a.seeds]
        todo = [s for s in specs if not os.path.exists(os.path.join(s["folder"], RESULT))]
        print(f"{len(specs)} runs, {len(specs) - len(todo)} done before, {len(todo)} to run "
              f"({a.jobs} at once)", flush=True)
        failed = 0
        if a.jobs == 1:
            done = (_run_logged(s) for s in todo)
            failed = sum(r is None for r in done)
        else:  # concurrent Ray tasks of one CPU each, on a private local Ray
            from bilevel_torchrl.experiments.inner_init import ray_map

            done = ray_map(_run_logged, [{"spec": s} for s in todo], num_cpus=a.jobs)
            failed = sum(r is None for r in done)
        if failed:
            print(f"{failed} run(s) did not finish; rerun the same command to resume them",
                  file=sys.stderr)
    rows = read_results(a.runs)
    if not rows:
        print(f"no finished runs under {a.runs}", file=sys.stderr)
        return 1
    report(rows, a.out)
    return 0


def _run_logged(spec: dict) -> dict | None:
    name = spec["folder"]
    t0 = time.perf_counter()
    try:
        r = run_task(spec)
    except Exception as err:  # one run's failure does not end the others
        print(f"{name}: failed: {type(err).__name__}: {err}", file=sys.stderr, flush=True)
        return None
    print(f"{name}: upper return {r['upper_return']:.3f}, shift {r['shift_distance']:.3f}, "
          f"S {r['normalized_score_fresh']:.3f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return r


if __name__ == "__main__":
    sys.exit(main())
