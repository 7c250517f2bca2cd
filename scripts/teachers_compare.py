"""The teachers' comparison: fixed, DR, PLR, robust PLR, ACCEL and the adversarial PPO
configurator, at equal inner frames over seeds, judged on a held-out grid.

    python scripts/teachers_compare.py --env reacher              # seeds 0 1 2, one run at a time
    python scripts/teachers_compare.py --env hopper --jobs 2      # two runs at a time
    python scripts/teachers_compare.py --env reacher --collect-only

Each run is `scripts/train_bilevel.py` with configs/teachers.yaml (Reacher's targets) or
configs/teachers_hopper.yaml (Hopper's mass and friction) and the method's overrides, in
<runs>/<env>/<method>/seed<s>: a finished run (its summary.json) is skipped, a cut one
resumed. Then every finished run is evaluated by scripts/robustness.py on the held-out grid
(``--points`` per dimension), written to <out>/<env>/ (robustness*.csv, robustness.png,
robustness_bars.png); docs/teachers.md renders its tables from robustness_summary.csv
(``python scripts/report.py``). Runs that have not finished are left out, so the figures
hold whatever seeds have finished.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "scripts"))

from robustness import evaluate  # noqa: E402

from bilevel_torchrl.checkpoint import list_checkpoints  # noqa: E402
from bilevel_torchrl.experiments import robustness as rob  # noqa: E402
from bilevel_torchrl.experiments.jobs import finished, launch, run_in_turn  # noqa: E402

ENVS = {"reacher": "teachers", "hopper": "teachers_hopper"}
#: Each method's overrides of the env's config (the same inner frames for all).
METHODS = {
    "fixed": ["trainer.configurator=fixed"],
    "domain_randomization": ["trainer.configurator=domain_randomization"],
    "plr": ["trainer.configurator=plr"],
    "robust_plr": ["trainer.configurator=robust_plr"],
    "accel": ["trainer.configurator=accel"],
    "ppo_adversarial": ["trainer.configurator=ppo", "upper.objective=adversarial"],
    # the buffer teachers at a softer rank temperature (beta = 1; the default 0.1 puts almost
    # all of P_S on the best-scored entry): not in the default list, --methods names them
    "plr_beta1": ["trainer.configurator=plr", "teacher.temperature=1.0"],
    "robust_plr_beta1": ["trainer.configurator=robust_plr", "teacher.temperature=1.0"],
    "accel_beta1": ["trainer.configurator=accel", "teacher.temperature=1.0"],
}
DEFAULT_METHODS = ["fixed", "domain_randomization", "plr", "robust_plr", "accel",
                   "ppo_adversarial"]


def start(env: str, method: str, seed: int, runs: str) -> subprocess.Popen | None:
    folder = os.path.join(runs, env, method, f"seed{seed}")
    if finished(folder):
        return None
    args = [sys.executable, os.path.join(ROOT, "scripts", "train_bilevel.py"),
            "--config-name", ENVS[env], f"run_dir={folder}", f"trainer.seed={seed}",
            *METHODS[method]]
    if list_checkpoints(folder):
        args.append(f"resume={folder}")
    return launch(args, folder, ROOT)


def finish(p: subprocess.Popen) -> None:
    rc = p.wait()
    p.log.close()
    if rc != 0:
        raise SystemExit(f"teachers_compare.py: {p.folder} exited {rc} (see its stdout.log)")
    with open(os.path.join(p.folder, "process_wall.json"), "w") as f:
        json.dump({"process_wall_s": time.perf_counter() - p.t0}, f)
    print(f"{p.folder}: done in {time.perf_counter() - p.t0:.0f} s", flush=True)


def bars(summary: list[dict], path: str, title: str) -> None:
    """Mean, CVaR 10% and worst J per method: medians over seeds, 25-75 percentiles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [("mean_J", "mean J"), ("cvar10_J", "CVaR 10%"), ("worst_J", "worst J")]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    names = [rob.LABELS.get(m["method"], m["method"]) for m in summary]
    for ax, (k, label) in zip(axes, keys, strict=True):
        med = [m[k] for m in summary]
        err = [[m[k] - m[f"{k}_p25"] for m in summary], [m[f"{k}_p75"] - m[k] for m in summary]]
        ax.bar(range(len(names)), med, yerr=err, capsize=3, color="tab:blue", alpha=0.8)
        ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=8)
        ax.set_title(label, fontsize=10)
    axes[0].set_ylabel("J on the held-out grid")
    fig.suptitle(title, fontsize=10, y=1.04)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def redraw(out: str, title: str) -> None:
    """robustness.png and robustness_bars.png from the CSVs in ``out``."""
    import csv

    def read(name):
        with open(os.path.join(out, name), newline="") as f:
            return list(csv.DictReader(f))

    summary = [{k: (v if k in ("method", "env", "seed_list") else float(v)) for k, v in r.items()
                if v != ""} for r in read("robustness_summary.csv")]
    rows = read("robustness.csv")
    cols = list(rows[0])
    names = cols[cols.index("inner_frames") + 1:cols.index("J")]
    for r in rows:
        r.update({k: float(r[k]) for k in [*names, "J"]})
    methods = [m["method"] for m in summary]
    if len(names) == 2:
        rob.heatmap(rows, names, os.path.join(out, "robustness.png"), methods, title)
    bars(summary, os.path.join(out, "robustness_bars.png"), title)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", choices=list(ENVS), default="reacher")
    p.add_argument("--methods", nargs="+", default=DEFAULT_METHODS, choices=list(METHODS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--runs", default=os.path.join(ROOT, "runs", "teachers"))
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "teachers"))
    p.add_argument("--jobs", type=int, default=1, help="runs at a time")
    p.add_argument("--points", type=int, default=10, help="held-out grid points per dimension")
    p.add_argument("--episodes", type=int, default=10, help="episodes per grid point")
    p.add_argument("--collect-only", action="store_true")
    p.add_argument("--figures-only", action="store_true",
                   help="redraw the figures from <out>/<env>'s CSVs (no training, no evaluation)")
    a = p.parse_args(argv)
    out = os.path.join(a.out, a.env)
    title = f"{a.env}: J of each method's final learner on a held-out {a.points}-per-dimension grid"
    if a.figures_only:
        redraw(out, title)
        return 0
    if not a.collect_only:
        # seed-major: every method's seed 0 first, so that a stop leaves whole seeds
        run_in_turn([(a.env, m, s, a.runs) for s in a.seeds for m in a.methods], start, finish,
                    a.jobs)
    # every method that has finished runs, the ones run now or before
    shown = [m for m in METHODS if m in a.methods or any(
        finished(os.path.join(a.runs, a.env, m, f"seed{s}")) for s in a.seeds)]
    done = [os.path.join(a.runs, a.env, m, f"seed{s}") for m in shown for s in a.seeds
            if finished(os.path.join(a.runs, a.env, m, f"seed{s}"))]
    if not done:
        print("teachers_compare.py: no finished runs to evaluate", file=sys.stderr)
        return 1
    summary = evaluate(done, out, a.points, a.episodes, methods=shown, title=title,
                       labels=[os.path.relpath(d, a.runs) for d in done])
    bars(summary, os.path.join(out, "robustness_bars.png"), title)
    for m in summary:
        print(f"{m['method']} ({m['seeds']} seeds): median mean J {m['mean_J']:.2f}, CVaR10 "
              f"{m['cvar10_J']:.2f}, worst {m['worst_J']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
