"""The second flagship: configurable physics (Hopper-v5's torso mass and floor friction) under
both objectives, PPO beside the grid oracle.

    python scripts/physics_experiment.py                      # configs/hopper_flagship.yaml
    python scripts/physics_experiment.py --plot-only          # the summary of what finished
    python scripts/physics_experiment.py --seeds 0 --objectives adversarial -- trainer.outer_iterations=5

1. The inner SAC is pretrained once (``--inner-init auto``: scripts/train_sac.py at the start
   physics ``upper.start_config``, into <runs>/inner_init) and every run starts from it.
2. For each objective, scripts/compare.py runs the methods x seeds of the config with
   ``upper.objective`` set (resumable: a rerun skips finished runs and resumes cut ones)
   and writes <out>/<objective>/comparison.csv, comparison_scores.csv and comparison.png.
3. The summary, <out>/summary.csv (one row per objective, method and seed) and
   <out>/summary.png: on each run's last iteration with a grid reference, its final J and
   final physics beside the grid search over the same space (J's minimum and maximum on the
   grid, from the same agent), the oracle's W* (and W* on fresh episodes) and the normalized
   score S. Under the adversarial objective the grid's minimum is the worst case a grid
   search finds; the configurator's final J is the worst case it found.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys

import numpy as np

SCRIPTS = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(SCRIPTS)
if ROOT not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, ROOT)

from bilevel_torchrl.config import compose, load_config, split_overrides  # noqa: E402
from bilevel_torchrl.console import count, path_arg  # noqa: E402
from bilevel_torchrl.experiments import runner  # noqa: E402
from bilevel_torchrl.experiments.inner_init import (  # noqa: E402
    inner_init_path,
    resolve_inner_init,
)
from bilevel_torchrl.provenance import COLUMN  # noqa: E402
from bilevel_torchrl.records import atomic_write_csv  # noqa: E402
from bilevel_torchrl.trainer import CONFIGURATORS  # noqa: E402

OBJECTIVES = ("cooperative", "adversarial")


def _float(x):
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def summarize(out: str, objectives) -> list[dict]:
    """One row per (objective, method, seed): the last iteration with a grid reference."""
    rows = []
    for obj in objectives:
        path = os.path.join(out, obj, "comparison.csv")
        if not os.path.exists(path):
            continue
        with open(path) as f:
            hist = list(csv.DictReader(f))
        for key in sorted({(r["method"], r["seed"]) for r in hist}):
            mine = [r for r in hist if (r["method"], r["seed"]) == key]
            ref = [r for r in mine if not math.isnan(_float(r.get("oracle_W_star")))]
            last, at = mine[-1], (ref[-1] if ref else mine[-1])
            row = {"objective": obj, "method": key[0], "seed": int(key[1]),
                   "iteration": int(last["iteration"]), "J_final": _float(last["J_final"]),
                   "episode_return": _float(last["episode_return"]),
                   "reference_iteration": int(at["iteration"]),
                   "J_grid_min": _float(at.get("J_grid_min")), "J_grid_max": _float(at.get("J_grid_max")),
                   "oracle_W_star": _float(at.get("oracle_W_star")),
                   "oracle_W_star_fresh": _float(at.get("oracle_W_star_fresh")),
                   "oracle_W_fixed": _float(at.get("oracle_W_fixed")),
                   "normalized_score": _float(at.get("normalized_score")),
                   "normalized_score_fresh": _float(at.get("normalized_score_fresh"))}
            row.update({k: _float(v) for k, v in last.items() if k.startswith("config_final/")})
            if last.get(COLUMN):  # where the run was measured, which may not be here
                row[COLUMN] = last[COLUMN]
            rows.append(row)
    return rows


def plot(rows: list[dict], path: str) -> None:
    """Final J per method (median and range over seeds) beside the grid's min and max of J."""
    from bilevel_torchrl.plotting import pyplot, save_figure

    plt = pyplot()
    objs = [o for o in OBJECTIVES if any(r["objective"] == o for r in rows)]
    fig, axes = plt.subplots(1, len(objs), figsize=(5 * len(objs), 4), squeeze=False)
    for ax, obj in zip(axes[0], objs, strict=True):
        mine = [r for r in rows if r["objective"] == obj]
        methods = sorted({r["method"] for r in mine})
        for i, m in enumerate(methods):
            js = np.array([r["J_final"] for r in mine if r["method"] == m])
            ax.plot([i] * len(js), js, "o", alpha=0.6)
            ax.plot([i - 0.2, i + 0.2], [np.median(js)] * 2, "k-", lw=2)
        lo = np.nanmedian([r["J_grid_min"] for r in mine])
        hi = np.nanmedian([r["J_grid_max"] for r in mine])
        ax.axhline(lo, color="tab:red", ls="--", label="grid search: min J")
        ax.axhline(hi, color="tab:green", ls="--", label="grid search: max J")
        ax.set_xticks(range(len(methods)), methods)
        ax.set_ylabel("final J (agent's return)")
        ax.set_title(f"{obj}")
        ax.legend(fontsize=8)
    fig.suptitle("Configurable Hopper physics: final J per seed")
    fig.tight_layout()
    save_figure(fig, path)


def report(rows: list[dict]) -> None:
    for obj in OBJECTIVES:
        mine = [r for r in rows if r["objective"] == obj]
        if not mine:
            continue
        print(f"{obj}:")
        for m in sorted({r["method"] for r in mine}):
            rs = [r for r in mine if r["method"] == m]

            def med(k, rs=rs):
                vals = [r[k] for r in rs if not math.isnan(r[k])]
                return float(np.median(vals)) if vals else math.nan

            phys = ", ".join(f"{k.split('/')[1]} {med(k):.2f}" for k in rs[0]
                             if k.startswith("config_final/"))
            print(f"  {m:>12}: final J {med('J_final'):.1f} (median of {len(rs)} seeds; {phys}); "
                  f"S {med('normalized_score'):.2f}, S_fresh {med('normalized_score_fresh'):.2f}; "
                  f"grid J in [{med('J_grid_min'):.1f}, {med('J_grid_max'):.1f}]")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    argv, overrides = split_overrides(argv)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--config-name", default="hopper_flagship")
    ap.add_argument("--seeds", type=count(), nargs="+", default=[0, 1, 2])
    ap.add_argument("--objectives", nargs="+", default=list(OBJECTIVES), choices=OBJECTIVES)
    ap.add_argument("--methods", nargs="+", default=["ppo", "grid_oracle"], choices=CONFIGURATORS)
    ap.add_argument("--runs", type=path_arg, default="runs/hopper_flagship")
    ap.add_argument("--out", type=path_arg, default="docs/hopper_physics")
    ap.add_argument("--inner-init", default="auto",
                    help="auto (pretrain once into <runs>/inner_init), none, or a checkpoint")
    ap.add_argument("--pretrain-frames", type=count(1), default=30000)
    ap.add_argument("--plot-only", action="store_true")
    runner.add_arguments(ap)
    a = ap.parse_args(argv)
    runner.placement_from(a, ap)  # a bad value stops here, before any work
    if not a.plot_only:
        cfg = load_config(compose(a.config_name, overrides))  # every bad field, before any work
        # the warm start's path for the runs' configs; trained only once a run needs it
        inner_init = inner_init_path(a.inner_init, cfg, a.runs)

        def pretrain():
            resolve_inner_init(a.inner_init, cfg, a.runs, a.pretrain_frames, ROOT,
                               config=cfg.upper.start_config)

        if SCRIPTS not in sys.path:
            sys.path.insert(0, SCRIPTS)
        import compare  # scripts/compare.py, beside this file

        for obj in a.objectives:
            extra = [f"upper.objective={obj}"] + ([f"inner_init={os.path.abspath(inner_init)}"]
                                                  if inner_init else [])
            compare.main(["--config-name", a.config_name, "--seeds", *map(str, a.seeds),
                          "--methods", *a.methods, "--out", os.path.join(a.out, obj),
                          "--runs", os.path.join(a.runs, obj), *runner.arguments_of(a),
                          "--", *overrides, *extra], prepare=pretrain)
    rows = summarize(a.out, a.objectives)
    if not rows:
        print("no finished runs yet")
        return 0
    os.makedirs(a.out, exist_ok=True)
    atomic_write_csv(rows, os.path.join(a.out, "summary.csv"))
    plot(rows, os.path.join(a.out, "summary.png"))
    report(rows)
    print(f"wrote {os.path.join(a.out, 'summary.csv')} and summary.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
