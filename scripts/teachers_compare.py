"""The teachers' comparison: fixed, DR, PLR, robust PLR, ACCEL, the adversarial PPO
configurator and PAIRED, at equal inner frames per student over seeds, judged on a held-out grid.

    python scripts/teachers_compare.py --env reacher              # seeds 0-9, one run at a time
    python scripts/teachers_compare.py --env hopper --jobs 2      # two runs at a time
    python scripts/teachers_compare.py --env reacher --ray-address HOST:PORT   # on a cluster
    python scripts/teachers_compare.py --env reacher --collect-only
    python scripts/teachers_compare.py --env reacher -- trainer.outer_iterations=8  # overrides

Each run is ``bilevel_torchrl.api.train`` (what `scripts/train_bilevel.py` runs) with
configs/teachers.yaml (Reacher's targets) or configs/teachers_hopper.yaml (Hopper's mass and
friction) and the method's overrides, in <runs>/<env>/<method>/seed<s>, placed by the
experiment runner (``bilevel_torchrl.experiments.runner``): a finished run is skipped, a cut
one resumed. As each run finishes, its final learner is judged as scripts/robustness.py judges
it, on the held-out grid (``--points`` per dimension), and its rows go into
<out>/<env>/robustness.csv at once, with its config digest: a run that the CSV holds under the
same digest is not run again, whether or not its folder is here (the CSV travels with the
project; run folders need not), and a rerun keeps the rows of the others. Then
robustness_runs.csv, robustness_summary.csv and the figures (robustness.png,
robustness_bars.png, robustness_profile.png) are drawn from the CSV; docs/teachers.md renders
its tables from robustness_summary.csv (``python scripts/report.py``). Runs that have not
finished are left out, so the figures hold whatever seeds have finished.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "scripts"))

from robustness import evaluate_run  # noqa: E402

from bilevel_torchrl._validate import MAX_EPISODES, MAX_GRID_AXIS  # noqa: E402
from bilevel_torchrl.config import split_overrides  # noqa: E402
from bilevel_torchrl.console import count, path_arg  # noqa: E402
from bilevel_torchrl.experiments import robustness as rob  # noqa: E402
from bilevel_torchrl.experiments import runner  # noqa: E402
from bilevel_torchrl.experiments.cells import earlier_rows, read_csv  # noqa: E402
from bilevel_torchrl.experiments.intervals import performance_profile  # noqa: E402
from bilevel_torchrl.experiments.runner import Run  # noqa: E402
from bilevel_torchrl.records import atomic_update_csv  # noqa: E402

ENVS = {"reacher": "teachers", "hopper": "teachers_hopper"}
#: Each method's overrides of the env's config (the same inner frames for all).
METHODS = {
    "fixed": ["trainer.configurator=fixed"],
    "domain_randomization": ["trainer.configurator=domain_randomization"],
    "plr": ["trainer.configurator=plr"],
    "robust_plr": ["trainer.configurator=robust_plr"],
    "accel": ["trainer.configurator=accel"],
    "ppo_adversarial": ["trainer.configurator=ppo", "upper.objective=adversarial"],
    # a protagonist of the config's lanes and an antagonist of as many: equal frames per
    # student, the antagonist's reported beside them (robustness_runs.csv, learner_frames)
    "paired": ["trainer.configurator=paired"],
    # the buffer teachers at a softer rank temperature (beta = 1; the default 0.1 puts almost
    # all of P_S on the best-scored entry): not in the default list, --methods names them
    "plr_beta1": ["trainer.configurator=plr", "teacher.temperature=1.0"],
    "robust_plr_beta1": ["trainer.configurator=robust_plr", "teacher.temperature=1.0"],
    "accel_beta1": ["trainer.configurator=accel", "teacher.temperature=1.0"],
}
#: robustness.csv's text columns, and the ones that name a run within an env's folder.
TEXT = ("run", "method", "env", "learner")
INTS = ("seed", "iteration", "inner_frames", "learner_frames")
KEYS = ("method", "seed")
DEFAULT_METHODS = ["fixed", "domain_randomization", "plr", "robust_plr", "accel",
                   "ppo_adversarial", "paired"]


def grid(env: str, methods, seeds, runs: str, overrides=()) -> list[Run]:
    """The runs: every seed x method (seed-major: a stop leaves whole seeds), in
    <runs>/<env>/<method>/seed<s>, each with ``overrides`` after the method's."""
    return [Run(os.path.join(runs, env, m, f"seed{s}"), "bilevel",
                {"config_name": ENVS[env],
                 "overrides": [*METHODS[m], *overrides, f"trainer.seed={s}"]},
                {"env": env, "method": m, "seed": s})
            for s in seeds for m in methods]


def bars(summary: list[dict], path: str, title: str) -> None:
    """Mean, CVaR 10% and worst J per method: IQM over seeds, its 95% bootstrap CI."""
    from bilevel_torchrl.plotting import pyplot

    plt = pyplot()
    keys = [("mean_J", "mean J"), ("cvar10_J", "CVaR 10%"), ("worst_J", "worst J")]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    num = lambda v: float("nan") if v in ("", None) else float(v)  # noqa: E731
    for ax, (k, label) in zip(axes, keys, strict=True):
        rows = [r for r in summary if r["metric"] == k]
        names = [rob.LABELS.get(r["method"], r["method"]) for r in rows]
        mid = [num(r["iqm"]) for r in rows]
        err = [[m - num(r["iqm_low"]) for m, r in zip(mid, rows, strict=True)],
               [num(r["iqm_high"]) - m for m, r in zip(mid, rows, strict=True)]]
        ax.bar(range(len(names)), mid, yerr=err, capsize=3, color="tab:blue", alpha=0.8)
        ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=8)
        ax.set_title(label, fontsize=10)
    axes[0].set_ylabel("J on the held-out grid (IQM, 95% CI)")
    fig.suptitle(title, fontsize=10, y=1.04)
    fig.savefig(path + ".tmp.png", dpi=110, bbox_inches="tight")
    os.replace(path + ".tmp.png", path)
    plt.close(fig)


def profile(per_run: list[dict], path: str, title: str) -> None:
    """The performance profile of each method's mean J on the grid over its runs."""
    scores: dict[str, list] = {}
    for r in per_run:
        scores.setdefault(rob.LABELS.get(r["method"], r["method"]), []).append(float(r["mean_J"]))
    performance_profile(scores, path, "mean J on the held-out grid", title)


def resummarize(out: str) -> None:
    """robustness_runs.csv and robustness_summary.csv again from robustness.csv (no
    evaluation; summaries of its rows, with no environment of their own), methods in
    :data:`METHODS` order."""
    from bilevel_torchrl.experiments.cells import read_typed
    from bilevel_torchrl.records import atomic_write_csv

    rows = read_typed(os.path.join(out, "robustness.csv"), text=("run", "method", "env"),
                      ints=("seed",), drop_empty=True)
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    per_run, per_method = rob.summarize(rows, methods)
    atomic_write_csv(per_run, os.path.join(out, "robustness_runs.csv"), record_environment=False)
    atomic_write_csv(per_method, os.path.join(out, "robustness_summary.csv"),
                     record_environment=False)


def redraw(out: str, title: str) -> None:
    """robustness.png, robustness_bars.png and robustness_profile.png from the CSVs in
    ``out``."""
    from bilevel_torchrl.experiments.cells import read_csv

    summary = read_csv(os.path.join(out, "robustness_summary.csv"))
    rows = read_csv(os.path.join(out, "robustness.csv"))
    names = rob.config_names(list(rows[0]))
    for r in rows:
        r.update({k: float(r[k]) for k in [*names, "J"]})
    methods = list(dict.fromkeys(r["method"] for r in summary))
    if len(names) == 2:
        rob.heatmap(rows, names, os.path.join(out, "robustness.png"), methods, title)
    bars(summary, os.path.join(out, "robustness_bars.png"), title)
    profile(read_csv(os.path.join(out, "robustness_runs.csv")),
            os.path.join(out, "robustness_profile.png"), title)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", choices=list(ENVS), default="reacher")
    p.add_argument("--methods", nargs="+", default=DEFAULT_METHODS, choices=list(METHODS))
    p.add_argument("--seeds", nargs="+", type=count(), default=list(range(10)))
    p.add_argument("--runs", type=path_arg, default=os.path.join(ROOT, "runs", "teachers"))
    p.add_argument("--out", type=path_arg, default=os.path.join(ROOT, "docs", "teachers"))
    p.add_argument("--points", type=count(1, MAX_GRID_AXIS), default=10,
                   help="held-out grid points per dimension")
    p.add_argument("--episodes", type=count(1, MAX_EPISODES), default=10, help="episodes per grid point")
    p.add_argument("--collect-only", action="store_true")
    p.add_argument("--figures-only", action="store_true",
                   help="the summaries and the figures again from <out>/<env>/robustness.csv "
                        "(no training, no evaluation)")
    runner.add_arguments(p)
    argv, overrides = split_overrides(sys.argv[1:] if argv is None else list(argv))
    a = p.parse_args(argv)
    placement = runner.placement_from(a, p)
    out = os.path.join(a.out, a.env)
    title = f"{a.env}: J of each method's final learner on a held-out {a.points}-per-dimension grid"
    if a.figures_only:
        resummarize(out)
        redraw(out, title)
        return 0
    csv_path = os.path.join(out, "robustness.csv")
    runs = grid(a.env, a.methods, a.seeds, a.runs, overrides)
    # read once: each run is judged at most once below (on_result is called once per run)
    recorded = runner.recorded_in(earlier_rows(csv_path, TEXT, INTS), KEYS)

    def judge(run, rec):
        """A finished run on the held-out grid, its rows into robustness.csv at once (a grid
        cut later keeps them), unless the CSV has them under the run's config digest."""
        if rec is None or recorded.holds(dataclasses.replace(run, digest=rec.get("digest"))):
            return
        label = os.path.relpath(run.folder, a.runs)
        rows, _ = evaluate_run(run.folder, a.points, a.episodes, label=label)
        for r in rows:
            r["config_digest"] = rec.get("digest")
        os.makedirs(out, exist_ok=True)
        atomic_update_csv(rows, csv_path, lambda r: r["run"] == label)
        m = rob.run_metrics(rows)
        print(f"{run.folder}: done ({rec['wall_s']:.0f} s), mean J on the grid "
              f"{m['mean_J']:.3f}, worst {m['worst_J']:.3f}", flush=True)

    if a.collect_only:  # the finished runs not judged yet
        for run in runs:
            judge(run, runner.read_result(run.folder))
    else:
        try:
            runner.run_grid(runs, placement, on_result=judge, recorded=recorded)
        except runner.GridError as err:  # the finished runs are judged already
            print(f"teachers_compare.py: {err}", file=sys.stderr)
            if isinstance(err, runner.GridConfigError):  # nothing ran: nothing to report
                return err.status
    if not os.path.exists(csv_path):
        print("teachers_compare.py: no finished runs to evaluate", file=sys.stderr)
        return 1
    resummarize(out)
    redraw(out, title)
    summary = read_csv(os.path.join(out, "robustness_summary.csv"))
    from bilevel_torchrl.experiments.intervals import ci_text

    for m in summary:
        if m["metric"] in ("mean_J", "cvar10_J", "worst_J"):
            poi = "" if m["poi"] == "" else f", P(> DR) {ci_text(m, 2, 'poi')}"
            print(f"{m['method']:>22} {m['metric']:>9}: IQM {ci_text(m, 2)} (n = {m['n']}){poi}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
