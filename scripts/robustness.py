"""Evaluate runs' final learners on a held-out grid of their configuration space.

    python scripts/robustness.py runs/teachers/reacher/plr/seed0 runs/teachers/reacher/dr/seed0 \
        --out /tmp/rob
    python scripts/robustness.py RUN_DIR... --out DIR --points 10 --episodes 10 --executor ray

Each RUN_DIR's newest checkpoint is loaded (no training, nothing written there) and J is
measured at the centres of ``--points`` equal cells per dimension of the box (disjoint from
the run's training grid; ``bilevel_torchrl.experiments.robustness``), on ``--episodes``
deterministic episodes per point (a PAIRED run: its protagonist, or ``--learner antagonist``),
serially (or ``--executor ray``; never the checkpoint's
executor, Ray address or paths: ``bilevel_torchrl.api.read_run``). A run of a user's own
code needs its modules named again (``--plugin MODULE``): none is imported from a file. Writes to DIR:
robustness.csv (one row per run and grid point), robustness_runs.csv (per run: mean J,
worst J, CVaR 10%, success rate where the task has one), robustness_summary.csv (per method:
the median and 25-75 percentiles over its runs) and, for d = 2, robustness.png (each
method's median J over the grid).
"""

from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bilevel_torchrl._validate import MAX_EPISODES, MAX_GRID_AXIS  # noqa: E402
from bilevel_torchrl.api import read_run  # noqa: E402
from bilevel_torchrl.checkpoint import CheckpointError  # noqa: E402
from bilevel_torchrl.config import ConfigError  # noqa: E402
from bilevel_torchrl.console import count, path_arg  # noqa: E402
from bilevel_torchrl.envs.spaces import space_label  # noqa: E402
from bilevel_torchrl.experiments import robustness as rob  # noqa: E402
from bilevel_torchrl.experiments.robustness import LEARNERS  # noqa: E402
from bilevel_torchrl.factory import make_box, make_trainer  # noqa: E402
from bilevel_torchrl.records import atomic_write_csv  # noqa: E402


def evaluate_run(run_dir: str, n: int = 10, episodes: int = 10, executor: str = "serial",
                 label: str | None = None, plugin_modules: tuple[str, ...] = (),
                 ray_address: str | None = None, learner: str = "protagonist"
                 ) -> tuple[list[dict], dict]:
    """J (and the success rate, where reported) of ``run_dir``'s final learner on the
    held-out grid: ``(rows, info)``, one row per grid point. The run is read by the one
    reader (``api.read_run``): where it runs and every path are these arguments', never the
    checkpoint's. A PAIRED run has two learners: ``learner`` names the one judged (the
    protagonist, its student, by default); a run of one learner has only that one."""
    point, cfg = read_run(run_dir, plugin_modules, executor or "serial", ray_address)
    groups, learner = rob.learner_groups(cfg, learner)
    box = make_box(cfg)
    points = rob.heldout_grid(box, n)
    rob.check_disjoint(points, rob.training_grid(box, cfg.trainer.oracle_grid), box=box)
    tr = make_trainer(cfg, resume=point.path, write=False)
    try:
        out = tr.executor.evaluate_at_scores(points.float(), episodes, groups)
    finally:
        tr.close()
    method = rob.method_name(cfg) + ("_antagonist" if learner == "antagonist" else "")
    # keys in rob.INFO_COLUMNS' order: readers of robustness.csv take those columns as the run
    info = {"run": label or os.path.normpath(run_dir), "method": method, "learner": learner,
            "seed": cfg.trainer.seed,
            "env": space_label(cfg.env.space) if cfg.env.space else "reacher_target",
            "iteration": int(point.state.get("iteration", 0)),
            "inner_frames": int(point.state.get("inner_frames", 0)),
            # each lane group's learner trains on its share (PAIRED: the student's, and the
            # antagonist's as many again)
            "learner_frames": int(point.state.get("inner_frames", 0)) // cfg.inner.lane_groups}
    return rob.grid_rows(info, box.names, points, out), {**info, "names": list(box.names)}


def evaluate(runs: list[str], out: str, points: int = 10, episodes: int = 10,
             executor: str = "serial", methods: list[str] | None = None,
             title: str = "", labels: list[str] | None = None,
             plugin_modules: tuple[str, ...] = (), ray_address: str | None = None,
             learner: str = "protagonist") -> list[dict]:
    """Evaluate ``runs`` and write the files to ``out``; returns the per-method summary.
    ``labels``: each run's name in the CSVs (default: its path as given)."""
    rows, names = [], None
    for i, run in enumerate(runs):
        r, info = evaluate_run(run, points, episodes, executor, labels[i] if labels else None,
                               plugin_modules, ray_address, learner)
        if names is not None and info["names"] != names:
            raise ValueError(f"{run}: its configuration space {info['names']} is not the other "
                             f"runs' {names}; evaluate one space at a time")
        names = info["names"]
        rows += r
        m = rob.run_metrics(r)
        print(f"{run}: {info['method']} seed {info['seed']}: mean J {m['mean_J']:.3f}, worst "
              f"{m['worst_J']:.3f}, CVaR10 {m['cvar10_J']:.3f}"
              + (f", success {m['success_rate']:.2f}" if "success_rate" in m else ""))
    per_run, per_method = rob.summarize(rows, methods)
    os.makedirs(out, exist_ok=True)
    atomic_write_csv(rows, os.path.join(out, "robustness.csv"))
    atomic_write_csv(per_run, os.path.join(out, "robustness_runs.csv"))
    atomic_write_csv(per_method, os.path.join(out, "robustness_summary.csv"))
    if names is not None and len(names) == 2:
        rob.heatmap(rows, names, os.path.join(out, "robustness.png"), methods, title)
    return per_method


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=path_arg, nargs="+", help="run folders (or checkpoint files)")
    ap.add_argument("--out", type=path_arg, required=True, help="folder of the CSVs and the heatmap")
    ap.add_argument("--points", type=count(1, MAX_GRID_AXIS), default=10, help="grid points per dimension")
    ap.add_argument("--episodes", type=count(1, MAX_EPISODES), default=10, help="episodes per grid point")
    ap.add_argument("--executor", choices=("serial", "ray"), default="serial",
                    help="where the grid runs (default serial; never the checkpoint's)")
    ap.add_argument("--ray-address", default=None,
                    help='with --executor ray: null (a local Ray), "auto" or HOST:PORT')
    ap.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                    help="a module of the runs' own code to import (their plugins and their "
                         "configurator's module; never imported from a checkpoint)")
    ap.add_argument("--learner", choices=tuple(LEARNERS), default="protagonist",
                    help="a PAIRED run's learner to judge: its protagonist (the student, "
                         "default) or its antagonist; a run of one learner has only that one")
    a = ap.parse_args(argv)
    missing = [r for r in a.runs if not os.path.exists(r)]
    if missing:
        print(f"robustness.py: no such run folder: {', '.join(missing)}", file=sys.stderr)
        return 2
    try:
        summary = evaluate(a.runs, a.out, a.points, a.episodes, a.executor,
                           plugin_modules=tuple(a.plugin), ray_address=a.ray_address,
                           learner=a.learner)
    except (CheckpointError, ConfigError, ValueError, ConnectionError) as err:
        print(f"robustness.py: {err}", file=sys.stderr)
        return 2
    from bilevel_torchrl.experiments.intervals import ci_text

    for m in summary:
        if m["metric"] in ("mean_J", "worst_J", "cvar10_J"):
            print(f"{m['method']} ({m['n']} run(s)): {m['metric']} IQM {ci_text(m)}")
    print(f"wrote {a.out}/robustness.csv, robustness_runs.csv, robustness_summary.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
