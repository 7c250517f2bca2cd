"""Compare configurators on configurable Reacher: PPO, fixed, random shifts, the grid oracle.

Each (method, seed) is one run of the nested trainer with the same config
(`--config-name`, Hydra overrides after `--`); the figure shows the 25th, 50th
and 75th percentiles over seeds of the upper return per outer episode.

    python scripts/compare.py --seeds 0 1 2                       # configs/compare.yaml
    python scripts/compare.py --config-name smoke --seeds 0 1 --out /tmp/cmp
    python scripts/compare.py --methods ppo fixed -- upper.lambda_cost=0.2
    python scripts/compare.py --executor ray --seeds 0 1 2        # the grid as Ray tasks

Writes <out>/comparison.csv (one row per method, seed and outer iteration),
<out>/comparison_scores.csv (per seed, each method's normalized score on the last grid
reference, paired by seed; also printed) and <out>/comparison.png ("Performance
comparison of configurable Reacher").

Each run keeps its own folder <runs>/<method>_seed<seed> (checkpoints, history.json). A rerun
skips the runs whose history.json is complete and resumes the ones that stopped part-way,
so a long grid can be stopped and continued.

``--executor ray`` runs the (method, seed) grid as concurrent Ray tasks (``--cpus-per-run``
CPUs each, on a local Ray or the cluster of ``--ray-address``); inside a task, the run's lane
groups run in the task's process (``executor=serial``), since the grid itself is what fills
the CPUs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from bilevel_torchrl.checkpoint import atomic_write_csv
from bilevel_torchrl.config import compose, split_overrides
from bilevel_torchrl.trainer import CONFIGURATORS

METHODS = CONFIGURATORS  # the trainer's configurators, in their order
FINAL = "final_evaluation.json"  # a run's final evaluation, beside its history.json
LABELS = {"ppo": "PPO configurator", "fixed": "fixed configuration", "random": "random shifts",
          "grid_oracle": "grid oracle (bi-level VI)"}


def run_one(raw: dict) -> list[dict]:
    """One run of the grid, resumed from its folder's checkpoints when it has some; its
    history is written to <run_dir>/history.json when it finishes."""
    import json

    from bilevel_torchrl.checkpoint import list_checkpoints
    from bilevel_torchrl.config import load_config
    from bilevel_torchrl.factory import make_trainer

    cfg = load_config(raw)
    done = os.path.join(cfg.run_dir, "history.json")
    if os.path.exists(done):
        with open(done) as f:
            hist = json.load(f)
        if len(hist) == cfg.trainer.outer_iterations:
            return hist
    trainer = make_trainer(cfg, resume=cfg.run_dir if list_checkpoints(cfg.run_dir) else None)
    try:
        hist = trainer.run()
        finished = len(hist) == cfg.trainer.outer_iterations and trainer.partial is None
        if finished and cfg.trainer.final_evaluation:
            from bilevel_torchrl.checkpoint import atomic_write_json
            from bilevel_torchrl.trainer import final_evaluation

            # before history.json: a run cut here is resumed (its last iteration's checkpoint)
            atomic_write_json(final_evaluation(trainer), os.path.join(cfg.run_dir, FINAL))
    finally:
        trainer.close()
    if len(hist) == cfg.trainer.outer_iterations:
        from bilevel_torchrl.checkpoint import atomic_write_json

        atomic_write_json(hist, done)
    return hist


def read_final(run_dir: str) -> dict | None:
    """A run's final evaluation (``trainer.final_evaluation``), or None."""
    import json

    path = os.path.join(run_dir, FINAL)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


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
    """The paired table: S (against W*) and S_fresh (against W* on fresh episodes) per seed,
    then the median over seeds."""
    methods = [m for m in METHODS if any(f"{m}_S" in r for r in scores)]
    fmt = lambda v: "      -" if v is None else f"{v:7.3f}"  # noqa: E731
    print("normalized score S = (R - W_fixed) / (W* - W_fixed) on the last reference, per seed "
          "(S / S with the fresh W*)")
    print("seed " + "".join(f"{m:>18}" for m in methods))
    for r in scores:
        print(f"{r['seed']:>4} " + "".join(f"  {fmt(r.get(f'{m}_S'))}/{fmt(r.get(f'{m}_S_fresh'))}"
                                            for m in methods))
    med = []
    for m in methods:
        vals = [r[f"{m}_S"] for r in scores if r.get(f"{m}_S") is not None and r[f"{m}_S"] == r[f"{m}_S"]]
        fresh = [r[f"{m}_S_fresh"] for r in scores
                 if r.get(f"{m}_S_fresh") is not None and r[f"{m}_S_fresh"] == r[f"{m}_S_fresh"]]
        med.append((float(np.median(vals)) if vals else None, float(np.median(fresh)) if fresh else None))
    print("med  " + "".join(f"  {fmt(a)}/{fmt(b)}" for a, b in med))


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


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    argv, overrides = split_overrides(argv)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--config-name", default="compare")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--out", default="docs", help="folder of comparison.csv and comparison.png")
    ap.add_argument("--runs", default="runs/compare", help="folder of the runs' events/checkpoints")
    ap.add_argument("--executor", default="serial", choices=("serial", "ray"),
                    help="serial: one run after another; ray: the runs as concurrent Ray tasks")
    ap.add_argument("--cpus-per-run", type=float, default=1.0, help="CPUs of each Ray task")
    ap.add_argument("--ray-address", default=None, help="null: a local Ray; auto or HOST:PORT")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    jobs = {}
    for m in a.methods:
        for s in a.seeds:
            extra = ["executor=serial"] if a.executor == "ray" else []
            jobs[(m, s)] = compose(a.config_name, overrides + extra + [
                f"trainer.configurator={m}", f"trainer.seed={s}", "trainer.progress=false",
                f"run_dir={os.path.abspath(os.path.join(a.runs, f'{m}_seed{s}'))}"])
    t0 = time.perf_counter()
    hists = {}

    def report(key, hist):
        hists[key] = hist
        print(f"{key[0]:>12} seed {key[1]}: final upper return {hist[-1]['episode_return']:.3f} "
              f"({time.perf_counter() - t0:.0f} s since the start)", flush=True)

    if a.executor == "ray":
        from bilevel_torchrl.config import RayConfig
        from bilevel_torchrl.lower import run_tasks

        key_of = {id(raw): key for key, raw in jobs.items()}
        run_tasks(run_one, [{"raw": raw} for raw in jobs.values()], RayConfig(address=a.ray_address),
                  cpus_per_task=a.cpus_per_run,
                  on_result=lambda job, hist: report(key_of[id(job["raw"])], hist),
                  describe=lambda job: job["raw"]["run_dir"])
    else:
        for key, raw in jobs.items():
            report(key, run_one(raw))
    rows = []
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
                                                                       "target_y_final")}})
    print(f"grid of {len(jobs)} runs: {time.perf_counter() - t0:.0f} s ({a.executor})")
    csv_path = atomic_write_csv(rows, os.path.join(a.out, "comparison.csv"))
    finals = {key: read_final(raw["run_dir"]) for key, raw in jobs.items()}
    scores = paired_scores(hists, finals)
    if scores:
        atomic_write_csv(scores, os.path.join(a.out, "comparison_scores.csv"))
        print_scores(scores)
    png = os.path.join(a.out, "comparison.png")
    env_id = (next(iter(jobs.values())).get("env") or {}).get("id") or "Reacher"
    plot(rows, png, f"Performance comparison of configurable {env_id}")
    print(f"wrote {csv_path} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
