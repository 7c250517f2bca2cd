"""The main job over seeds: S against wall time, the default beside the settings measured on the way.

    python scripts/main_job_seeds.py --settings default --jobs 2   # seeds 0-9, two at a time
    python scripts/main_job_seeds.py --settings default --seeds 0
    python scripts/main_job_seeds.py --settings default --ray-address HOST:PORT  # on a cluster
    python scripts/main_job_seeds.py --collect-only     # CSVs and figures from the finished runs

Each run is ``bilevel_torchrl.api.train`` (what `make train` runs) with configs/default.yaml and
the setting's overrides, in <runs>/<setting>/seed<s>, placed by the experiment runner
(``bilevel_torchrl.experiments.runner``): ``--jobs N`` local processes at a time (N = 2 halves
the cores each one has, so its wall time is not the job's own), or Ray tasks (``--ray``,
``--ray-address``). A finished run is skipped, a cut one resumed, and so is a run whose row
<out>/main_job.csv holds under the same config digest (measured before, here or on another
machine): the CSV keeps the rows of the runs whose folders are not here. Writes to <out>:
main_job.csv (per run: every reference's S against the run's wall time, and one ``final`` row
with the last reference, the final evaluation and the run's wall time), main_job_summary.csv
(per setting and score: n, IQM, median and mean [95% CI], P(better than the default) [95% CI],
from rliable), main_job.png (S against wall time) and main_job_profile.png (the performance
profile of the final evaluation's S); docs/benchmarks.md and the README render theirs from
the CSVs (``python scripts/report.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bilevel_torchrl.console import count, path_arg  # noqa: E402
from bilevel_torchrl.experiments import runner  # noqa: E402
from bilevel_torchrl.experiments.cells import earlier_rows, kept_rows  # noqa: E402
from bilevel_torchrl.experiments.intervals import ci_text, performance_profile, summarize  # noqa: E402
from bilevel_torchrl.experiments.runner import Run, read_result  # noqa: E402
from bilevel_torchrl.experiments.tasks import finished, read_history, read_summary  # noqa: E402
from bilevel_torchrl.records import atomic_write_csv, read_json  # noqa: E402


def file_overrides(name: str) -> list[str]:
    """configs/<name>.yaml's fields as overrides (``section.key=value``), in its order."""
    import yaml

    with open(os.path.join(ROOT, "configs", f"{name}.yaml")) as f:
        data = yaml.safe_load(f)
    return [f"{section}.{key}={json.dumps(value).replace(' ', '')}"
            for section, fields in data.items() for key, value in fields.items()]


#: The settings: "default" is configs/default.yaml as it is, "it31" the default before its 41
#: iterations, "former_learners" the one before its fast learner; the others are the levers
#: measured on the way (docs/benchmarks.md), each as overrides of configs/default.yaml, so that
#: each stays what it was measured as.
IT31 = ["trainer.outer_iterations=31", "trainer.oracle_every=5"]  # the default before 41
FL = [*IT31, *file_overrides("former_learners")]  # the learners the settings below had
C = [*FL, "ppo.action=continuous"]  # every setting measured before the grid action
FORMER = ["trainer.lanes=4", *C, "upper.phase_frames=250", "sac.utd_ratio=0.5",
          "trainer.warmup_frames=0", "trainer.outer_iterations=30", "trainer.oracle_every=3",
          "ppo.init_log_std=-0.5"]
RAY2 = [*FL, "executor=ray", "inner.lane_groups=2"]  # measured with the former learners
SETTINGS = {
    "default": ("configs/default.yaml", []),
    "it31": ("the default at 31 outer iterations, references every 5 (the default before 41)",
             IT31),
    "former_learners": ("it31 with configs/former_learners.yaml's learners: SAC of "
                        "(128, 128) nets at lr 3e-4, gamma 0.99, tau 0.005, batches of 128 at "
                        "utd 0.25, and PPO's lr 3e-3 (the default before the fast learner)", FL),
    "fast": ("it31 with PPO's lr 3e-3 (the fast learner with the former PPO step)",
             [*IT31, "ppo.lr=3e-3"]),
    "warmup5000": ("it31 with a warm-up of 5000 frames per lane instead of 1250",
                   [*IT31, "trainer.warmup_frames=5000"]),
    "former": ("4 lanes, N = 250, utd 0.5, no warm-up, 30 iterations, PPO log std -0.5", FORMER),
    "continuous": ("former_learners with PPO's TanhNormal head (the default before the grid "
                   "action)", C),
    "lanes4_n100": ("the former with N = 100, 50 iterations, PPO log std -1.0",
                    FORMER[:1] + [*C, "sac.utd_ratio=0.5", "trainer.warmup_frames=0",
                                  "trainer.outer_iterations=50", "trainer.oracle_every=7"]),
    "lanes4_warmup": ("4 lanes, utd 0.5, warm-up 2500 frames per lane, 46 iterations",
                      ["trainer.lanes=4", *C, "sac.utd_ratio=0.5", "trainer.warmup_frames=2500",
                       "trainer.outer_iterations=46"]),
    "lanes8_utd05": ("continuous with utd 0.5, 25 iterations (references every 4)",
                     [*C, "sac.utd_ratio=0.5", "trainer.outer_iterations=25",
                      "trainer.oracle_every=4"]),
    "logstd15": ("continuous with PPO's initial log std -1.5", ["ppo.init_log_std=-1.5", *C]),
    "anneal25": ("continuous with PPO's log std capped from -1.0 down to -2.5 over 30 updates",
                 ["ppo.final_log_std=-2.5", "ppo.anneal_updates=30", *C]),
    "statestd": ("continuous with PPO's log std a head of its MLP (per outer step)",
                 ["ppo.state_std=true", *C]),
    "grid_stay05": ("former_learners with the grid head starting at staying put with "
                    "probability 0.5", [*FL, "ppo.grid_stay_prob=0.5"]),
    "ray2": ("former_learners on both cores: two lane groups of 4 lanes, each a Ray actor",
             RAY2),
    "ray2_ref6": ("ray2 with 6 episodes behind each grid point's J, references at iterations 1 "
                  "and 31 only", [*RAY2, "trainer.oracle_every=30", "trainer.reference_episodes=6"]),
    "ray2_it46": ("ray2 with 46 outer iterations", [*RAY2, "trainer.outer_iterations=46"]),
    "ray2_it46_ref6": ("ray2 with 46 outer iterations and 6 episodes behind each grid point's "
                       "J, references at iterations 1 and 46 only",
                       [*RAY2, "trainer.outer_iterations=46", "trainer.oracle_every=45",
                        "trainer.reference_episodes=6"]),
    "ray2_ref6_warm5000": ("ray2_ref6 with a warm-up of 5000 frames per lane",
                           [*RAY2, "trainer.oracle_every=30", "trainer.reference_episodes=6",
                            "trainer.warmup_frames=5000"]),
    "ray2_stationary": ("ray2 with every outer episode starting from the warmed-up learner "
                        "(upper.inner_reset=per_episode: J depends on the configurations "
                        "only, as in seed 000)", [*RAY2, "upper.inner_reset=per_episode"]),
    "ray2_ref6_eval4": ("ray2_ref6 with 4 episodes behind each lane's J (the outer reward)",
                        [*RAY2, "trainer.oracle_every=30", "trainer.reference_episodes=6",
                         "trainer.eval_episodes=4"]),
}
TIMES = "process_wall.json"  # the wall time of a run started by this script before the runner


def grid(settings, seeds, runs: str) -> list[Run]:
    """The runs: every setting x seed, in <runs>/<setting>/seed<s>."""
    return [Run(os.path.join(runs, setting, f"seed{seed}"), "bilevel",
                {"config_name": "default", "overrides": [*SETTINGS[setting][1],
                                                         f"trainer.seed={seed}"]},
                {"setting": setting, "seed": seed})
            for setting in settings for seed in seeds]


def process_wall(folder: str, rec: dict | None) -> tuple[float | None, str]:
    """The run's wall time and how it ran (alone, or beside others); ``rec`` its
    run_result.json."""
    t = read_json(os.path.join(folder, TIMES))
    if t is not None:
        return t["process_wall_s"], t.get("note", "alone")
    if rec is None or rec["wall_s"] < 1.0:  # done before the runner saw it: no wall of its own
        return None, ""
    return rec["wall_s"], rec.get("note", "")


def evaluate_finished(folder: str, name: str = "final_evaluation.json") -> dict:
    """The final evaluation of a finished run, again: resumed from its last checkpoint
    (serially, by the one reader of a run), writing nothing into the run but
    <folder>/<name>. For a run of a version whose summary has none, or none of the paired
    score; it repeats the run's own numbers (the same state and random streams)."""
    from bilevel_torchrl.api import read_run
    from bilevel_torchrl.factory import make_trainer
    from bilevel_torchrl.records import atomic_write_json
    from bilevel_torchrl.trainer import final_evaluation

    path = os.path.join(folder, name)
    if not os.path.exists(path):
        point, cfg = read_run(folder)  # its run_dir is the run's own folder
        trainer = make_trainer(cfg, resume=point.path, write=False)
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
            summary = read_summary(folder)
            rec = read_result(folder)
            wall, note = process_wall(folder, rec)
            refs = [h for h in read_history(folder) if "normalized_score" in h]
            for h in refs:
                rows.append({"setting": setting, "seed": seed, "kind": "curve",
                             "iteration": h["iteration"], "wall_s": h.get("time/wall_s"),
                             "normalized_score": h["normalized_score"],
                             "normalized_score_fresh": h.get("normalized_score_fresh")})
            fe = summary.get("final_evaluation") or evaluate_finished(folder)
            if "normalized_score_paired" not in fe:  # run before the paired score was kept
                fe = {**evaluate_finished(folder, "final_evaluation_paired.json"), **fe}
            last = refs[-1]
            rows.append({"setting": setting, "seed": seed, "kind": "final",
                         "description": SETTINGS[setting][0],
                         "iteration": last["iteration"], "wall_s": last.get("time/wall_s"),
                         "normalized_score": last["normalized_score"],
                         "normalized_score_fresh": last.get("normalized_score_fresh"),
                         "final_S": fe.get("normalized_score"),
                         "final_S_fresh": fe.get("normalized_score_fresh"),
                         "final_S_paired": fe.get("normalized_score_paired"),
                         "process_wall_s": wall, "process_note": note,
                         "config_digest": (rec or {}).get("digest")})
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


def summary_rows(rows: list[dict]) -> list[dict]:
    """IQM, median and mean [95% CI] and n per setting of the scores (S of the last
    reference's training episode, S of the final evaluation, against W* and paired), and each
    setting's probability
    of improvement over the default (:func:`~bilevel_torchrl.experiments.intervals.summarize`)."""
    finals = [r for r in rows if r["kind"] == "final"]
    out = []
    for metric in ("final_S", "final_S_paired", "normalized_score"):
        scores = {}
        for r in finals:
            scores.setdefault(r["setting"], []).append(r[metric])
        base = "default" if "default" in scores else None
        out += [{"metric": metric, **row} for row in summarize(scores, baseline=base)]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--settings", nargs="+", default=["default", "continuous", "former"],
                   choices=list(SETTINGS))
    p.add_argument("--seeds", nargs="+", type=count(), default=list(range(10)))
    p.add_argument("--runs", type=path_arg, default=os.path.join(ROOT, "runs", "main_job"))
    p.add_argument("--out", type=path_arg, default=os.path.join(ROOT, "docs", "main_job_seeds"))
    p.add_argument("--collect-only", action="store_true")
    runner.add_arguments(p)
    a = p.parse_args(argv)
    placement = runner.placement_from(a, p)
    csv_path = os.path.join(a.out, "main_job.csv")
    earlier = earlier_rows(csv_path, text=("setting", "kind", "description", "process_note"),
                           ints=("seed", "iteration"))
    if not a.collect_only:
        def done(run, rec):
            r = rec["result"].get("final_evaluation") or {}
            print(f"{run.labels['setting']} seed {run.labels['seed']}: final evaluation S "
                  f"{r.get('normalized_score')}", flush=True)

        try:
            runner.run_grid(grid(a.settings, a.seeds, a.runs), placement, on_result=done,
                            recorded=runner.recorded_in([r for r in earlier if r["kind"] == "final"],
                                                        ("setting", "seed")))
        except runner.GridError as err:
            print(f"main_job_seeds.py: {err}", file=sys.stderr)
            return err.status
    rows = collect(a.runs, list(SETTINGS), a.seeds)  # every setting that has runs
    rows = kept_rows(earlier, rows, ("setting", "seed")) + rows
    if not rows:
        print(f"main_job_seeds.py: no finished runs under {a.runs}", file=sys.stderr)
        return 1
    order = {s: i for i, s in enumerate(SETTINGS)}  # settings in their order, then seeds
    rows.sort(key=lambda r: (order.get(r["setting"], len(order)), r["seed"]))
    os.makedirs(a.out, exist_ok=True)
    atomic_write_csv(rows, csv_path)
    summary = summary_rows(rows)
    atomic_write_csv(summary, os.path.join(a.out, "main_job_summary.csv"))
    plot(rows, os.path.join(a.out, "main_job.png"))
    finals = {}
    for r in rows:
        if r["kind"] == "final":
            finals.setdefault(r["setting"], []).append(r["final_S"])
    performance_profile(finals, os.path.join(a.out, "main_job_profile.png"),
                        "S of the final evaluation", "The main job's settings over seeds")
    for r in summary:
        poi = "" if r["poi"] == "" else f", P(> default) {ci_text(r, 2, 'poi')}"
        print(f"{r['metric']:>16} {r['method']:>14}: IQM {ci_text(r)} (n = {r['n']}){poi}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
