"""Benchmark the inner SAC learner side by side with Stable-Baselines3's SAC.

    python scripts/bench_inner.py --quick            # a few minutes
    python scripts/bench_inner.py                    # the full run (tens of minutes)
    python scripts/bench_inner.py --sections throughput solve --threads 1
    python scripts/bench_inner.py --sections throughput --csv docs/bench_inner.csv

Sections (each job runs in its own process, one at a time, so its peak RSS
is its own and jobs do not share threads):

* ``throughput``: env steps/s including updates at equal settings ((256, 256)
  nets, batch 256, one update per env step, 1 env), after a 1000-frame random
  warm-up; ours (fused and TorchRL-SACLoss paths) against SB3, in rounds where
  the three take turns (each in its own persistent process), since the load of
  a shared machine drifts. Ratio = median ours / median SB3.
* ``solve``: wall-clock until the deterministic evaluation return (20
  episodes, random targets) on dense Reacher first reaches ``--solve-at``
  (-5): ours with fast settings against SB3 with its defaults, both
  evaluated every ``--eval-every`` frames; evaluation time is excluded and
  reported separately. Ratio = SB3 time / our time.
* ``sparse``: success rate (and return) on sparse Reacher after a fixed frame
  budget, HuRL (distance heuristic) against plain SAC, over several seeds.
* ``memory``: the peak RSS of every job above, printed with it.

Needs the ``bench`` extra (``pip install "stable-baselines3>=2.3,<3"``) for the
SB3 columns. The figures depend on the machine's load; compare only numbers
printed by the same run.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import multiprocessing as mp
import resource
import statistics
import sys
import time

from bilevel_torchrl._validate import MAX_THREADS
from bilevel_torchrl.console import count, path_arg, real

FAST = dict(  # the time-to-solve settings of ours
    actor_hidden=(64, 64),
    critic_hidden=(64, 64),
    actor_lr=1e-3,
    critic_lr=1e-3,
    alpha_lr=1e-3,
    gamma=0.9,
    tau=0.02,
    init_random_frames=1000,
    batch_size=256,
    num_envs=4,
    frames_per_batch=40,
    backend="fused",
)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _set_threads(n: int) -> None:
    import torch

    if n > 0:
        torch.set_num_threads(n)


# --------------------------------------------------------------------- jobs (child side)


_STATE: dict = {}  # per worker process: the model a throughput job keeps between segments


def seg_ours_throughput(backend: str, warm: int, frames: int, threads: int) -> dict:
    """One timed segment; the first call in a worker builds the learner and warms it up."""
    if "learner" not in _STATE:
        _set_threads(threads)
        from bilevel_torchrl.envs import ReacherConfig
        from bilevel_torchrl.inner import SACConfig, sac_for_reacher

        cfg = SACConfig(backend=backend, init_random_frames=warm, num_threads=threads)
        _STATE["learner"] = sac_for_reacher(cfg, ReacherConfig())
        _STATE["learner"].train(warm)
    L = _STATE["learner"]
    t = time.perf_counter()
    m = L.train(frames)
    dt = time.perf_counter() - t
    return {"steps_per_s": m["frames"] / dt,
            "update_ms": 1e3 * m["update_s"] / max(1, m["updates"]),
            "collect_ms_per_frame": 1e3 * m["collect_s"] / m["frames"],
            "peak_rss_mb": _peak_rss_mb()}


def seg_sb3_throughput(warm: int, frames: int, threads: int) -> dict:
    """One timed SB3 segment (same protocol as ``seg_ours_throughput``)."""
    if "model" not in _STATE:
        _set_threads(threads)
        import gymnasium as gym
        from stable_baselines3 import SAC

        env = gym.make("Reacher-v5")
        model = SAC("MlpPolicy", env, learning_starts=warm, batch_size=256, train_freq=1,
                    gradient_steps=1, seed=0, device="cpu", verbose=0)
        model.learn(warm)
        _STATE["model"] = model
    model = _STATE["model"]
    t = time.perf_counter()
    model.learn(frames, reset_num_timesteps=False)
    dt = time.perf_counter() - t
    return {"steps_per_s": frames / dt, "peak_rss_mb": _peak_rss_mb()}


def job_ours_solve(kw: dict, solve_at: float, eval_every: int, max_frames: int,
                   threads: int, seed: int) -> dict:
    _set_threads(threads)
    from bilevel_torchrl.envs import ReacherConfig
    from bilevel_torchrl.inner import SACConfig, sac_for_reacher

    cfg = SACConfig(**{**kw, "num_threads": threads, "seed": seed})
    L = sac_for_reacher(cfg, ReacherConfig())
    t0 = time.perf_counter()
    eval_s, curve, solved = 0.0, [], None
    while L.frames < max_frames:
        L.train(eval_every)
        te = time.perf_counter()
        r = L.evaluate(20)["return"]
        eval_s += time.perf_counter() - te
        train_s = time.perf_counter() - t0 - eval_s
        curve.append((L.frames, round(train_s, 1), round(r, 2)))
        if r >= solve_at:
            solved = {"frames": L.frames, "train_s": train_s, "eval_s": eval_s}
            break
    L.close()
    return {"solved": solved, "curve": curve, "peak_rss_mb": _peak_rss_mb()}


def job_sb3_solve(solve_at: float, eval_every: int, max_frames: int, threads: int,
                  seed: int) -> dict:
    _set_threads(threads)
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    eval_env = gym.make("Reacher-v5")

    class Stop(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t0 = time.perf_counter()
            self.eval_s = 0.0
            self.curve = []
            self.solved = None

        def _on_step(self) -> bool:
            if self.num_timesteps % eval_every:
                return True
            te = time.perf_counter()
            r, _ = evaluate_policy(self.model, eval_env, n_eval_episodes=20, deterministic=True)
            self.eval_s += time.perf_counter() - te
            train_s = time.perf_counter() - self.t0 - self.eval_s
            self.curve.append((self.num_timesteps, round(train_s, 1), round(float(r), 2)))
            if r >= solve_at:
                self.solved = {"frames": self.num_timesteps, "train_s": train_s,
                               "eval_s": self.eval_s}
                return False
            return True

    model = SAC("MlpPolicy", gym.make("Reacher-v5"), seed=seed, device="cpu", verbose=0)
    cb = Stop()
    model.learn(max_frames, callback=cb)
    return {"solved": cb.solved, "curve": cb.curve, "peak_rss_mb": _peak_rss_mb()}


def job_sparse(hurl: bool, frames: int, seed: int, threads: int) -> dict:
    _set_threads(threads)
    from bilevel_torchrl.envs import ReacherConfig
    from bilevel_torchrl.inner import HuRLConfig, SACConfig, sac_for_reacher

    h = HuRLConfig(enabled=hurl, heuristic="distance", lam0=0.5, schedule="constant")
    kw = {**FAST, "seed": seed, "num_threads": threads, "hurl": h}
    L = sac_for_reacher(SACConfig(**kw), ReacherConfig(sparse=True))
    t = time.perf_counter()
    L.train(frames)
    dt = time.perf_counter() - t
    e = L.evaluate(50)
    L.close()
    return {**e, "train_s": dt, "peak_rss_mb": _peak_rss_mb()}


# ------------------------------------------------------------------------ parent side


def run_job(fn, *args) -> dict:
    """One job in a fresh spawned process (its own threads, its own peak RSS)."""
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) as ex:
        return ex.submit(fn, *args).result()


def _have_sb3() -> bool:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return False
    return True


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small budgets (minutes)")
    ap.add_argument("--sections", nargs="+", default=["throughput", "solve", "sparse"],
                    choices=["throughput", "solve", "sparse"])
    ap.add_argument("--threads", type=count(0, MAX_THREADS), default=1,
                    help="torch threads of every job (0: default)")
    ap.add_argument("--tp-frames", type=count(1), default=None,
                    help="timed frames per round, throughput")
    ap.add_argument("--tp-rounds", type=count(1), default=None, help="rounds, throughput")
    ap.add_argument("--solve-at", type=real(), default=-5.0)
    ap.add_argument("--eval-every", type=count(1), default=1000)
    ap.add_argument("--max-frames-ours", type=count(1), default=None)
    ap.add_argument("--solve-seeds", type=count(1), default=None, help="seeds of ours, solve")
    ap.add_argument("--max-frames-sb3", type=count(1), default=None)
    ap.add_argument("--sparse-frames", type=count(1), default=None)
    ap.add_argument("--sparse-seeds", type=count(1), default=None)
    ap.add_argument("--no-sb3", action="store_true", help="skip the SB3 jobs")
    ap.add_argument("--json", default=None, help="also write all results to this file")
    ap.add_argument("--csv", type=path_arg, default=None,
                    help="also write a row per job here (rows of the sections not run kept)")
    a = ap.parse_args(argv)
    q = a.quick
    tp_frames = a.tp_frames or (300 if q else 1000)
    a.tp_rounds = a.tp_rounds or (2 if q else 3)
    a.solve_seeds = a.solve_seeds or (1 if q else 3)
    max_ours = a.max_frames_ours or (20_000 if q else 40_000)
    max_sb3 = a.max_frames_sb3 or (5_000 if q else 60_000)
    sp_frames = a.sparse_frames or (2000 if q else 10_000)
    sp_seeds = a.sparse_seeds or (2 if q else 5)
    sb3 = _have_sb3() and not a.no_sb3
    if not sb3 and not a.no_sb3:
        print("stable-baselines3 not installed: SB3 columns skipped (pip install -e '.[bench]')")
    import torch

    print(f"torch {torch.__version__}, threads per job {a.threads or 'default'}, "
          f"cpus {mp.cpu_count()}, mode {'quick' if q else 'full'}", flush=True)
    res: dict = {}
    if "throughput" in a.sections:
        print(f"\n== throughput: (256, 256), batch 256, 1 update/step, 1 env; {a.tp_rounds} "
              f"rounds of {tp_frames} timed frames, the systems taking turns (so a change in "
              f"the machine's load hits all alike)", flush=True)
        warm = 1000
        systems = {"ours[fused]": (seg_ours_throughput, ("fused",)),
                   "ours[torchrl]": (seg_ours_throughput, ("torchrl",))}
        if sb3:
            systems["SB3"] = (seg_sb3_throughput, ())
        ctx = mp.get_context("spawn")
        pools = {k: cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx) for k in systems}
        rounds: dict = {k: [] for k in systems}
        try:
            for r in range(a.tp_rounds):
                for k, (fn, extra) in systems.items():
                    out = pools[k].submit(fn, *extra, warm, tp_frames, a.threads).result()
                    rounds[k].append(out)
                print(f"round {r + 1}: " + ", ".join(
                    f"{k} {rounds[k][-1]['steps_per_s']:.1f}" for k in systems), flush=True)
        finally:
            for p in pools.values():
                p.shutdown()
        med = {k: statistics.median(x["steps_per_s"] for x in v) for k, v in rounds.items()}
        res["throughput"] = {"rounds": rounds, "median_steps_per_s": med}
        for k, v in rounds.items():
            extra = ""
            if "update_ms" in v[-1]:
                extra = (f" (update {statistics.median(x['update_ms'] for x in v):.2f} ms, "
                         f"collect {statistics.median(x['collect_ms_per_frame'] for x in v):.2f}"
                         f" ms/frame)")
            print(f"{k:14s}: median {med[k]:6.1f} env steps/s{extra}, peak RSS "
                  f"{max(x['peak_rss_mb'] for x in v):.0f} MB", flush=True)
        if sb3:
            for k in ("ours[fused]", "ours[torchrl]"):
                per = [x["steps_per_s"] / y["steps_per_s"]
                       for x, y in zip(rounds[k], rounds["SB3"], strict=True)]
                print(f"ratio {k} / SB3: {med[k] / med['SB3']:.2f}x (per round "
                      f"{[round(x, 2) for x in per]})", flush=True)
    if "solve" in a.sections:
        print(f"\n== time to solve: deterministic eval (20 episodes) >= {a.solve_at}, "
              f"checked every {a.eval_every} frames", flush=True)
        print(f"ours: {json.dumps({k: v for k, v in FAST.items()})}", flush=True)
        runs = []
        for seed in range(a.solve_seeds):
            r = run_job(job_ours_solve, FAST, a.solve_at, a.eval_every, max_ours, a.threads, seed)
            _print_solve(f"ours seed {seed}", r, max_ours)
            runs.append(r)
        res["solve_ours"] = runs
        r = runs[0]
        if a.solve_seeds > 1 and all(x["solved"] for x in runs):
            times = [x["solved"]["train_s"] for x in runs]
            print(f"ours over {a.solve_seeds} seeds: median {statistics.median(times):.1f} s "
                  f"(min {min(times):.1f}, max {max(times):.1f}); the ratio below uses seed 0, "
                  f"like SB3's", flush=True)
        if sb3:
            r2 = run_job(job_sb3_solve, a.solve_at, a.eval_every, max_sb3, a.threads, 0)
            res["solve_sb3"] = r2
            _print_solve("SB3 defaults", r2, max_sb3)
            if r["solved"] and r2["solved"]:
                print(f"ratio SB3 time / ours: "
                      f"{r2['solved']['train_s'] / r['solved']['train_s']:.2f}x "
                      f"(frames {r2['solved']['frames']} vs {r['solved']['frames']})")
            elif r["solved"]:
                last = r2["curve"][-1][1] if r2["curve"] else float("nan")
                print(f"ratio SB3 time / ours: > {last / r['solved']['train_s']:.2f}x "
                      f"(SB3 unsolved after {max_sb3} frames, {last:.0f} s)")
    if "sparse" in a.sections:
        print(f"\n== sparse Reacher: {sp_frames} frames, {sp_seeds} seeds, success radius 0.01, "
              f"gamma 0.9, 50 eval episodes", flush=True)
        for name, hurl in (("SAC", False), ("HuRL(distance, lam=0.5)", True)):
            runs = [run_job(job_sparse, hurl, sp_frames, s, a.threads) for s in range(sp_seeds)]
            res[f"sparse_{'hurl' if hurl else 'sac'}"] = runs
            sr = [r["success_rate"] for r in runs]
            rr = [r["reach_rate"] for r in runs]
            ret = [r["return"] for r in runs]
            print(f"{name:24s}: success {statistics.mean(sr):.2f} (per seed "
                  f"{[round(x, 2) for x in sr]}), reach {statistics.mean(rr):.2f}, return "
                  f"{statistics.mean(ret):.1f}, train {statistics.mean(r['train_s'] for r in runs):.0f}"
                  f" s/run, peak RSS {max(r['peak_rss_mb'] for r in runs):.0f} MB", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
    if a.csv:
        write_csv(res, a.csv, threads=a.threads, tp_frames=tp_frames)
    return res


def csv_rows(res: dict, **settings) -> list[dict]:
    """A row per job: the section, the system, the round or seed, and its figures."""
    rows = []
    for system, runs in res.get("throughput", {}).get("rounds", {}).items():
        rows += [dict(section="throughput", system=system, round=i, **x, **settings)
                 for i, x in enumerate(runs)]
    for key, system in (("solve_ours", "ours"), ("solve_sb3", "SB3")):
        runs = res.get(key)
        runs = [runs] if isinstance(runs, dict) else (runs or [])
        for seed, r in enumerate(runs):
            s = r["solved"] or {}
            rows.append(dict(section="solve", system=system, seed=seed,
                             frames=s.get("frames", ""), train_s=s.get("train_s", ""),
                             eval_s=s.get("eval_s", ""), peak_rss_mb=r["peak_rss_mb"],
                             **settings))
    for key, system in (("sparse_sac", "SAC"), ("sparse_hurl", "HuRL")):
        rows += [dict(section="sparse", system=system, seed=seed,
                      **{k: v for k, v in r.items() if isinstance(v, int | float)}, **settings)
                 for seed, r in enumerate(res.get(key, []))]
    return rows


def write_csv(res: dict, path: str, **settings) -> None:
    """The rows of this run, beside an existing file's rows of the sections not run."""
    from bilevel_torchrl.records import atomic_update_csv

    new = csv_rows(res, **settings)
    ran = {r["section"] for r in new}
    atomic_update_csv(new, path, lambda r: r["section"] in ran)


def _print_solve(name: str, r: dict, budget: int) -> None:
    s = r["solved"]
    curve = " ".join(f"{f}:{ret}" for f, _, ret in r["curve"])
    if s:
        print(f"{name}: reached after {s['frames']} frames, {s['train_s']:.1f} s training "
              f"(+ {s['eval_s']:.1f} s evaluating); peak RSS {r['peak_rss_mb']:.0f} MB", flush=True)
    else:
        print(f"{name}: not reached within {budget} frames; peak RSS {r['peak_rss_mb']:.0f} MB",
              flush=True)
    print(f"  curve (frames:return) {curve}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
