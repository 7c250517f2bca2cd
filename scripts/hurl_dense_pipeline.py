"""Seed 001's dense pipeline (Table 3 and its appendix) on a gymnasium MuJoCo env, resumable.

    python scripts/hurl_dense_pipeline.py                         # Hopper-v5, reduced budget
    python scripts/hurl_dense_pipeline.py --seeds 5 --iterations 20 --behavior-iterations 40
    python scripts/hurl_dense_pipeline.py --plot-only

1. *Behaviour policies*: SAC from scratch (``configs/hurl_dense_hopper.yaml``, seed
   ``--behavior-seed``) for ``--behavior-iterations`` iterations, its actor saved after
   iterations 1, 1 + k, ... (``--policy-every`` k; the seed: 200 iterations, every 4, 50
   policies). They are fixed across seeds, as in the seed.
2. *Offline data*, per seed: each behaviour policy acts stochastically for
   ``--frames-per-policy`` frames (the seed: at most 10 000); returns-to-go discounted
   with ``sac.gamma`` (``bilevel_torchrl.inner.offline.collect``, what
   ``scripts/collect_offline.py`` runs).
3. *The comparison*, per seed, ``--iterations`` iterations each, evaluated after every
   one (iteration 0: before any RL): BC (the BC policy alone, one evaluation), SAC,
   SAC w/ BC, HuRL-zero (BC + h = 0, Table 3's lam0 0.98, alpha 1e-5) and HuRL-MC (BC +
   the Monte-Carlo heuristic fitted to that seed's data: (256, 256), Adam 1e-3,
   minibatch 128, 30 epochs; Table 3's lam0 0.95, alpha 1e5), both with the tanh lam
   schedule. BC: l2 on the mean action, 30 epochs (``train.bc_epochs``), minibatch 128.

Every step is a run of the experiment runner (``--jobs N`` local processes, ``--ray`` /
``--ray-address`` Ray tasks) that writes its result under ``--run-dir`` as it finishes; a
rerun skips what is done and resumes the rest.
Then the 25/50/75th percentiles over seeds of the evaluation return per iteration go to
``OUT.csv`` and ``OUT.png`` (``--out``, default ``docs/hurl_dense_hopper``), each run's last
iteration to ``OUT_runs.csv`` and their IQM [95% CI] and P(> SAC w/ BC) to ``OUT_summary.csv``.
"""

from __future__ import annotations

import argparse
import glob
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
    is_done,
    percentile_rows,
    plot_percentiles,
    read_curve,
    write_final_intervals,
    write_rows_csv,
    write_summary,
)
from bilevel_torchrl.experiments.runner import Run

METHODS = ("bc", "sac", "sac_bc", "hurl_zero", "hurl_mc")
LABELS = {"bc": "BC", "sac": "SAC", "sac_bc": "SAC w/ BC", "hurl_zero": "HuRL-zero",
          "hurl_mc": "HuRL-MC"}
#: Table 3's lam schedules (Hopper): (heuristic, lam0, alpha).
HURL = {"hurl_zero": ("zero", 0.98, 1e-5), "hurl_mc": ("mc", 0.95, 1e5)}


def _copy(d):
    return json.loads(json.dumps(d))


def method_job(cfg: dict, run_dir: str, method: str, seed: int, iterations: int,
               data_path: str) -> dict:
    """The ``run_curve`` job of one method and seed."""
    sac = _copy(cfg["sac"])
    sac["seed"] = seed
    sac["hurl"]["num_iters"] = max(iterations, 1)
    if method in HURL:
        h, lam0, alpha = HURL[method]
        sac["hurl"].update(enabled=True, heuristic=h, lam0=lam0, alpha=alpha)
        if h == "mc":
            sac["hurl"]["mc_path"] = data_path
    else:
        sac["hurl"]["enabled"] = False
    t = cfg["train"]
    return {"run_dir": os.path.join(run_dir, method, f"seed{seed}"), "sac": sac,
            "env": cfg["env"], "iterations": 0 if method == "bc" else iterations,
            "eval_episodes": int(t["eval_episodes"]),
            "bc_path": None if method == "sac" else data_path,
            "bc_epochs": int(t["bc_epochs"]), "bc_batch_size": int(sac["batch_size"]),
            "eval_before": True, "meta": {"method": method, "seed": seed}}


def report(run_dir: str, out: str, budget: dict, elapsed: float | None) -> dict:
    curves = gather_curves(run_dir, METHODS)
    rows = percentile_rows(curves, metrics=("return",), flat=("bc",))
    if not rows:
        raise SystemExit(f"hurl_dense_pipeline.py: no finished iteration under {run_dir}")
    write_rows_csv(rows, out + ".csv")
    plot_percentiles(rows, out + ".png", metrics=("return",), labels=LABELS, title=(
        f"{budget.get('env_id')}: seed 001's dense pipeline, reduced budget "
        f"({budget.get('behavior_policies')} behaviour policies); 25/50/75th percentiles"))
    write_final_intervals(curves, out, baseline="sac_bc", metrics=("return",))
    final = final_summary(rows, metrics=("return",))
    behavior = read_curve(os.path.join(run_dir, "behavior")) or {}
    return write_summary(run_dir, out, curves, final, elapsed, budget=budget,
                         seeds={m: len(cs) for m, cs in curves.items()},
                         behavior_wall_s=behavior.get("wall_s"))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run-dir", type=path_arg, default="runs/hurl_dense_hopper")
    ap.add_argument("--out", type=path_arg, default="docs/hurl_dense_hopper",
                    help="prefix of the CSV and PNG")
    ap.add_argument("--config-name", default="hurl_dense_hopper")
    ap.add_argument("--override", nargs="*", default=[], help="Hydra overrides of the config")
    ap.add_argument("--behavior-seed", type=count(), default=1000)
    ap.add_argument("--behavior-iterations", type=count(1), default=40)
    ap.add_argument("--policy-every", type=count(1), default=4)
    ap.add_argument("--frames-per-policy", type=count(1), default=5000)
    ap.add_argument("--seeds", type=count(1), default=5, help="seeds 0 .. N-1")
    ap.add_argument("--iterations", type=count(1), default=20, help="RL iterations per run")
    ap.add_argument("--plot-only", action="store_true")
    runner.add_arguments(ap)
    a = ap.parse_args(argv)
    placement = runner.placement_from(a, ap)
    for name in ("behavior_iterations", "policy_every", "frames_per_policy", "seeds",
                 "iterations"):
        if getattr(a, name) < 1:
            ap.error(f"--{name.replace('_', '-')}: must be >= 1, got {getattr(a, name)}")
    cfg = compose(a.config_name, a.override)
    from bilevel_torchrl.envs import InnerEnvConfig
    from bilevel_torchrl.inner import SACConfig

    env_cfg = InnerEnvConfig.from_dict(cfg["env"])  # a bad env.id stops here
    SACConfig.from_dict(cfg["sac"])
    n_pol = len(range(1, a.behavior_iterations + 1, a.policy_every))
    fpb = int(cfg["sac"]["frames_per_batch"])
    budget = {"env_id": env_cfg.id, "behavior_iterations": a.behavior_iterations,
              "policy_every": a.policy_every, "behavior_policies": n_pol,
              "frames_per_policy": a.frames_per_policy, "iterations": a.iterations,
              "frames_per_iteration": fpb, "updates_per_iteration":
                  cfg["sac"]["updates_per_batch"], "seeds": a.seeds}
    if a.plot_only:
        report(a.run_dir, a.out, budget, None)
        return
    print(f"budget: {json.dumps(budget)}", flush=True)
    t0 = time.perf_counter()

    def log(run, rec):
        res = rec["result"]
        tail = (f"iteration {res['records'][-1]['iteration']}, return "
                f"{res['records'][-1]['return']:.1f} ({res['wall_s']:.0f} s)"
                if isinstance(res, dict) and "records" in res else res)
        print(f"[{time.perf_counter() - t0:7.0f} s] {run.labels}: {tail}", flush=True)

    def grid(runs):
        try:
            runner.run_grid(runs, placement, on_result=log)
        except runner.GridError as err:
            raise SystemExit(f"hurl_dense_pipeline.py: {err}") from None

    # 1. Behaviour policies.
    bdir = os.path.join(a.run_dir, "behavior")
    bsac = _copy(cfg["sac"])
    bsac["seed"] = a.behavior_seed
    bsac["hurl"]["enabled"] = False
    if not is_done(bdir, a.behavior_iterations):
        job = {"run_dir": bdir, "sac": bsac, "env": cfg["env"],
               "iterations": a.behavior_iterations,
               "eval_episodes": int(cfg["train"]["eval_episodes"]),
               "policy_every": a.policy_every,
               "meta": {"method": "behavior", "seed": a.behavior_seed}}
        grid([Run(bdir, "curve", job, job["meta"])])
    policies = sorted(glob.glob(os.path.join(bdir, "policies", "actor_*.pt")))
    policies = [p for p in policies
                if int(os.path.basename(p)[6:10]) <= a.behavior_iterations][:n_pol]
    # 2. Offline data per seed, from the same behaviour policies.
    seeds = list(range(a.seeds))
    data = {s: os.path.join(a.run_dir, "data", f"seed{s}_{a.frames_per_policy}.pt")
            for s in seeds}
    # each data file's run keeps its records in a folder of its own beside it
    grid([Run(data[s] + ".run", "offline_data",
              {"path": os.path.abspath(data[s]), "policies": policies, "env": cfg["env"],
               "frames_per_policy": a.frames_per_policy, "gamma": float(cfg["sac"]["gamma"]),
               "seed": s}, {"data": os.path.basename(data[s])})
          for s in seeds if not os.path.exists(data[s])])
    # 3. The comparison; the longest runs first.
    jobs = [method_job(cfg, a.run_dir, m, s, a.iterations, data[s])
            for m in ("hurl_mc", "hurl_zero", "sac_bc", "sac", "bc") for s in seeds]
    grid([Run(j["run_dir"], "curve", j, j["meta"]) for j in jobs])
    report(a.run_dir, a.out, budget, time.perf_counter() - t0)


if __name__ == "__main__":
    sys.exit(main())
