"""The main job over seeds: S against wall time, the default beside the two before it.

    python scripts/main_job_seeds.py                    # seeds 0 1 2 of the three, one at a time
    python scripts/main_job_seeds.py --settings default --seeds 0
    python scripts/main_job_seeds.py --collect-only     # CSV and figure from the finished runs

Each run is `scripts/train_bilevel.py` (the command `make train` runs) with
configs/default.yaml and the setting's overrides, in <runs>/<setting>/seed<s>; runs go one
at a time (``--jobs 2``: two at a time, which halves the cores each one has), so that the
wall time is the job's own. A finished run (its summary.json) is skipped, a cut one resumed.
Writes <out>/main_job.csv (per run: every reference's S against the run's wall time, and one
``final`` row with the last reference, the final evaluation and the process's wall time) and
<out>/main_job.png; docs/benchmarks.md renders its table from the CSV
(``python scripts/report.py``).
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

from bilevel_torchrl.checkpoint import atomic_write_csv, list_checkpoints, load_checkpoint  # noqa: E402
from bilevel_torchrl.experiments.jobs import finished, launch, run_in_turn  # noqa: E402

#: The settings: "default" is configs/default.yaml as it is, "former" the default before it;
#: the others are the levers measured on the way (docs/benchmarks.md), each as overrides of
#: configs/default.yaml.
C = ["ppo.action=continuous"]  # every setting measured before the grid action was the default
FORMER = ["trainer.lanes=4", "upper.phase_frames=250", "sac.utd_ratio=0.5",
          "trainer.warmup_frames=0", "trainer.outer_iterations=30", "trainer.oracle_every=3",
          "ppo.init_log_std=-0.5", *C]
SETTINGS = {
    "default": ("configs/default.yaml", []),
    "former": ("4 lanes, N = 250, utd 0.5, no warm-up, 30 iterations, PPO log std -0.5", FORMER),
    "continuous": ("the default with PPO's TanhNormal head (the default before the grid "
                   "action)", C),
    "lanes4_n100": ("the former with N = 100, 50 iterations, PPO log std -1.0",
                    FORMER[:1] + ["sac.utd_ratio=0.5", "trainer.warmup_frames=0",
                                  "trainer.outer_iterations=50", "trainer.oracle_every=7", *C]),
    "lanes4_warmup": ("4 lanes, utd 0.5, warm-up 2500 frames per lane, 46 iterations",
                      ["trainer.lanes=4", "sac.utd_ratio=0.5", "trainer.warmup_frames=2500",
                       "trainer.outer_iterations=46", *C]),
    "lanes8_utd05": ("continuous with utd 0.5, 25 iterations (references every 4)",
                     ["sac.utd_ratio=0.5", "trainer.outer_iterations=25",
                      "trainer.oracle_every=4", *C]),
    "logstd15": ("continuous with PPO's initial log std -1.5", ["ppo.init_log_std=-1.5", *C]),
    "anneal25": ("continuous with PPO's log std capped from -1.0 down to -2.5 over 30 updates",
                 ["ppo.final_log_std=-2.5", "ppo.anneal_updates=30", *C]),
    "statestd": ("continuous with PPO's log std a head of its MLP (per outer step)",
                 ["ppo.state_std=true", *C]),
    "grid_stay05": ("the default with the grid head starting at staying put with probability 0.5",
                    ["ppo.grid_stay_prob=0.5"]),
}
TIMES = "process_wall.json"


def run(setting: str, seed: int, runs: str, jobs: int = 1) -> subprocess.Popen | None:
    folder = os.path.join(runs, setting, f"seed{seed}")
    if finished(folder):
        return None
    args = [sys.executable, os.path.join(ROOT, "scripts", "train_bilevel.py"),
            f"run_dir={folder}", f"trainer.seed={seed}", "trainer.progress=false",
            *SETTINGS[setting][1]]
    if list_checkpoints(folder):
        args.append(f"resume={folder}")
    p = launch(args, folder, ROOT)
    p.jobs = jobs
    return p


def finish(p: subprocess.Popen) -> None:
    rc = p.wait()
    p.log.close()
    if rc != 0:
        raise SystemExit(f"main_job_seeds.py: {p.folder} exited {rc} (see its stdout.log)")
    with open(os.path.join(p.folder, TIMES), "w") as f:
        json.dump({"process_wall_s": time.perf_counter() - p.t0,
                   "note": "alone" if p.jobs == 1 else f"{p.jobs} runs at a time"}, f)


def evaluate_finished(folder: str) -> dict:
    """The final evaluation of a finished run whose summary has none (a run of a version
    without it): resumed from its last checkpoint, writing nothing into the run; kept in
    <folder>/final_evaluation.json."""
    from bilevel_torchrl.checkpoint import atomic_write_json
    from bilevel_torchrl.config import load_config
    from bilevel_torchrl.factory import make_trainer
    from bilevel_torchrl.trainer import final_evaluation, read_checkpoint

    path = os.path.join(folder, "final_evaluation.json")
    if not os.path.exists(path):
        point = read_checkpoint(folder)
        cfg = load_config(point.state["config"], warn_renamed=False)
        cfg.run_dir, cfg.trainer.progress, cfg.trainer.tensorboard = folder, False, False
        trainer = make_trainer(cfg, resume=folder, write=False)
        try:
            atomic_write_json(final_evaluation(trainer), path)
        finally:
            trainer.close()
    with open(path) as f:
        return json.load(f)


def collect(runs: str, settings, seeds) -> list[dict]:
    rows = []
    for setting in settings:
        for seed in seeds:
            folder = os.path.join(runs, setting, f"seed{seed}")
            if not finished(folder):  # cut runs are resumed by the next run, not reported
                continue
            with open(os.path.join(folder, "summary.json")) as f:
                summary = json.load(f)
            wall, note = None, ""
            if os.path.exists(os.path.join(folder, TIMES)):
                with open(os.path.join(folder, TIMES)) as f:
                    t = json.load(f)
                wall, note = t["process_wall_s"], t.get("note", "alone")
            hist = load_checkpoint(list_checkpoints(folder)[-1])["history"]
            refs = [h for h in hist if "normalized_score" in h]
            for h in refs:
                rows.append({"setting": setting, "seed": seed, "kind": "curve",
                             "iteration": h["iteration"], "wall_s": h.get("time/wall_s"),
                             "normalized_score": h["normalized_score"],
                             "normalized_score_fresh": h.get("normalized_score_fresh")})
            fe = summary.get("final_evaluation") or evaluate_finished(folder)
            last = refs[-1]
            rows.append({"setting": setting, "seed": seed, "kind": "final",
                         "description": SETTINGS[setting][0],
                         "iteration": last["iteration"], "wall_s": last.get("time/wall_s"),
                         "normalized_score": last["normalized_score"],
                         "normalized_score_fresh": last.get("normalized_score_fresh"),
                         "final_S": fe.get("normalized_score"),
                         "final_S_fresh": fe.get("normalized_score_fresh"),
                         "process_wall_s": wall, "process_note": note})
    return rows


def plot(rows: list[dict], path: str) -> None:
    from bilevel_torchrl.plotting import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5.5))
    styles = {"default": "-", "continuous": ":", "former": "--"}
    for setting in styles:  # the levers are in the CSV and their table
        notes = {r["process_note"] for r in rows if r["setting"] == setting and r["kind"] == "final"}
        for i, seed in enumerate(sorted({r["seed"] for r in rows if r["setting"] == setting})):
            c = [r for r in rows if r["setting"] == setting and r["seed"] == seed
                 and r["kind"] == "curve"]
            ax.plot([r["wall_s"] for r in c], [r["normalized_score"] for r in c],
                    styles.get(setting, ":"), marker="o", ms=3, color=f"C{i}",
                    label=f"{setting}, seed {seed} ({', '.join(sorted(notes))})")
    ax.axhline(0.9, color="grey", lw=0.8, ls=":")
    ax.axvline(180, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("wall time of the outer iterations (s)")
    ax.set_ylabel("S of the training episode")
    ax.set_ylim(-0.5, 1.3)
    ax.set_title("The main job: normalized score against wall time")
    ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.13))
    fig.subplots_adjust(bottom=0.3)
    save_figure(fig, path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--settings", nargs="+", default=["default", "continuous", "former"],
                   choices=list(SETTINGS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--runs", default=os.path.join(ROOT, "runs", "main_job"))
    p.add_argument("--out", default=os.path.join(ROOT, "docs"))
    p.add_argument("--jobs", type=int, default=1, help="runs at a time")
    p.add_argument("--collect-only", action="store_true")
    a = p.parse_args(argv)
    if not a.collect_only:
        run_in_turn([(s, seed, a.runs, a.jobs) for s in a.settings for seed in a.seeds], run,
                    finish, a.jobs)
    rows = collect(a.runs, list(SETTINGS), a.seeds)  # every setting that has runs
    os.makedirs(a.out, exist_ok=True)
    atomic_write_csv(rows, os.path.join(a.out, "main_job.csv"))
    if rows:
        plot(rows, os.path.join(a.out, "main_job.png"))
    for r in rows:
        if r["kind"] == "final":
            print(f"{r['setting']} seed {r['seed']}: S {r['normalized_score']:.3f} at iteration "
                  f"{r['iteration']} ({r['wall_s']:.0f} s), final evaluation S "
                  f"{r['final_S'] if r['final_S'] is None else round(r['final_S'], 3)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
