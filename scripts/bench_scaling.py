"""Scaling of the bi-level loop over lane groups and executors, side by side in one run.

    python scripts/bench_scaling.py                         # default.yaml, 4 outer iterations
    python scripts/bench_scaling.py --iterations 31         # the whole default job per variant
    python scripts/bench_scaling.py --cost-model            # + the cost model of docs/scaling.md
    python scripts/bench_scaling.py --csv docs/bench_scaling.csv --label NAME  # docs' tables

Variants (``--variants``, EXECUTOR:G): serial:1, serial:2, ray:2 by default. Each builds the
trainer of ``--config-name`` with ``executor`` and ``inner.lane_groups`` set, runs
``--iterations`` outer iterations (no TensorBoard, no figures, a temporary run folder) and
reports build time (Ray: actors started and their learners built), wall time of the
iterations, outer steps per second (lanes x K outer steps per iteration) and the ratios.
With the reference on (``--oracle-every``), the final upper return is shown beside the grid
oracle's W* and the normalized score S = (R - W_fixed) / (W* - W_fixed).

``--csv F --label NAME`` also writes every row (variants, pieces, predictions, cluster
checks) to F under NAME, keeping F's rows of other labels: docs/scaling.md's tables are
rendered from docs/bench_scaling.csv.

``--cost-model`` measures the pieces of one outer step on a scaled ``paper.yaml`` (inner
frame, SAC update and evaluation episode times at its network sizes, configurator update,
bytes moved per outer step), predicts outer steps/s against workers for ``paper.yaml`` and
checks the prediction on Ray's simulated multi-node cluster (``ray.cluster_utils.Cluster``,
one CPU per node) at the scaled size.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import tempfile
import time

import torch

from bilevel_torchrl.config import compose, load_config
from bilevel_torchrl.console import count, path_arg
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.upper import InnerResult

QUIET = ["trainer.tensorboard=false", "trainer.progress=false", "trainer.figure_every=0"]


def run_variant(config_name: str, executor: str, groups: int, iterations: int, oracle_every: int,
                extra: list[str], address: str | None = None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        over = [*QUIET, f"executor={executor}", f"inner.lane_groups={groups}",
                f"trainer.outer_iterations={iterations}", f"trainer.oracle_every={oracle_every}",
                f"run_dir={tmp}", *extra]
        if address:
            over.append(f"ray.address={address}")
        cfg = load_config(compose(config_name, over))
        t0 = time.perf_counter()
        trainer = make_trainer(cfg)
        build = time.perf_counter() - t0
        try:
            t1 = time.perf_counter()
            hist = trainer.run()
            wall = time.perf_counter() - t1
        finally:
            trainer.close()
    steps = cfg.trainer.lanes * cfg.upper.horizon * iterations
    last = hist[-1]
    ref = next((h for h in reversed(hist) if h.get("oracle_W_star") is not None), {})
    # Steady state: the median over the iterations after the first (which holds the random
    # warm-up frames and each process's first-call costs).
    per_it = sorted(h["time/outer_steps_per_s"] for h in hist[1:]) or [steps / wall]
    return {"variant": f"{executor} G={groups}", "build_s": build, "wall_s": wall,
            "steps_per_s": steps / wall, "steady_steps_per_s": per_it[len(per_it) // 2],
            "final_return": last["episode_return"],
            # the last iteration that had a reference (trainer.oracle_every)
            "ref_iteration": ref.get("iteration"), "ref_return": ref.get("episode_return"),
            "W_star": ref.get("oracle_W_star"), "S": ref.get("normalized_score"),
            "timings": dict(trainer.timings)}


def table(rows: list[dict]) -> None:
    base = rows[0]
    ref2 = {r["variant"]: r for r in rows}.get("serial G=2")
    print(f"{'variant':<12} {'build s':>8} {'wall s':>8} {'steps/s':>8} {'steady':>8} "
          f"{'x serial G=1':>13} {'x serial G=2':>13} {'final R':>9} {'ref it':>6} {'R there':>9} "
          f"{'W*':>9} {'S':>6}")
    print(f"{'':<12} {'':>8} {'':>8} {'(all)':>8} {'steps/s':>8} {'(all / steady)':>13} "
          f"{'(all / steady)':>13}")
    for r in rows:
        x1 = f"{r['steps_per_s'] / base['steps_per_s']:.2f}/" \
             f"{r['steady_steps_per_s'] / base['steady_steps_per_s']:.2f}"
        x2 = f"{r['steps_per_s'] / ref2['steps_per_s']:.2f}/" \
             f"{r['steady_steps_per_s'] / ref2['steady_steps_per_s']:.2f}" if ref2 else "-"
        has = r["W_star"] is not None
        w = f"{r['W_star']:.3f}" if has else "-"
        s = f"{r['S']:.2f}" if has else "-"
        it = f"{r['ref_iteration']}" if has else "-"
        rt = f"{r['ref_return']:.3f}" if has else "-"
        print(f"{r['variant']:<12} {r['build_s']:>8.1f} {r['wall_s']:>8.1f} {r['steps_per_s']:>8.3f} "
              f"{r['steady_steps_per_s']:>8.3f} {x1:>13} {x2:>13} {r['final_return']:>9.3f} "
              f"{it:>6} {rt:>9} {w:>9} {s:>6}")


# ------------------------------------------------------------------ the cost model
def measure_pieces(config_name: str, extra: list[str]) -> dict:
    """Seconds per inner frame (collection) and per SAC update, per evaluation episode and
    per configurator update, at ``config_name``'s sizes, from one short serial run."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = load_config(compose(config_name, [*QUIET, "trainer.outer_iterations=2",
                                                "trainer.oracle_every=0", f"run_dir={tmp}",
                                                "executor=serial", "inner.lane_groups=1",
                                                *extra]))
        trainer = make_trainer(cfg)
        seen: list[tuple[float, InnerResult]] = []

        class Record:
            t = time.perf_counter()

            def __getattr__(self, name):
                return lambda *a: None

            def on_iteration_start(self, tr):
                self.t = time.perf_counter()

            def on_outer_step(self, tr, k, result, step):
                now = time.perf_counter()
                seen.append((now - self.t, result))
                self.t = now

        trainer.callbacks.append(Record())
        trainer.run()
        group = trainer.executor.groups[0]
        learner = group.lower.learner
        collect_per_frame = learner.timings["collect"] / max(learner.frames, 1)
        update_s = learner.timings["update"] / max(learner.updates, 1)
        t0 = time.perf_counter()
        trainer.executor.evaluate_at(torch.zeros(4, 2), 1)
        eval_episode = (time.perf_counter() - t0) / 4
        # What an outer step costs beyond its frames, updates and evaluation episodes
        # (configure, collector reset, the upper MDP's step), over the second iteration.
        L, N, E = cfg.trainer.lanes, cfg.upper.phase_frames, cfg.trainer.eval_episodes
        steady = seen[cfg.upper.horizon:]
        per_step = sum(w for w, _ in steady) / len(steady)
        modelled = L * N * (collect_per_frame + cfg.sac.utd_ratio * update_s) + L * E * eval_episode
        res = seen[-1][1]
        moved = len(pickle.dumps(res)) + len(pickle.dumps(torch.zeros(cfg.trainer.lanes, 2)))
        trainer.close()
    return {"collect_per_frame": collect_per_frame, "update_s": update_s,
            "eval_episode_s": eval_episode, "step_overhead_s": max(per_step - modelled, 0.0),
            "configurator_update_s": trainer.timings["update"] / 2,
            "bytes_per_step": moved, "utd": cfg.sac.utd_ratio,
            "init_random": cfg.sac.init_random_frames}


def predict(p: dict, lanes: int, K: int, N: int, eval_episodes: int, workers: int) -> float:
    """Outer steps/s (lanes x K per iteration) with G = workers groups, one per worker: an
    outer step takes the slowest group's inner phase and J plus the measured per-step
    overhead, and an iteration adds one configurator update (the reference is left out: it
    runs every ``oracle_every``)."""
    per_group = lanes // workers
    phase = per_group * N * (p["collect_per_frame"] + p["utd"] * p["update_s"])
    evaluate = per_group * eval_episodes * p["eval_episode_s"]
    step = phase + evaluate + p["step_overhead_s"]
    iteration = K * step + p["configurator_update_s"]
    return lanes * K / iteration


def cost_model(args) -> list[dict]:
    import ray
    from ray.cluster_utils import Cluster

    paper = load_config(compose("paper"))
    scaled = ["upper.horizon=2", "upper.phase_frames=200", "trainer.lanes=2",
              "trainer.eval_episodes=2", "sac.init_random_frames=100"]
    print("\ncost model: pieces measured on a scaled paper.yaml (one serial group)")
    p = measure_pieces("paper", scaled)
    print(f"  inner frame (collection) {p['collect_per_frame'] * 1e3:.2f} ms, SAC update "
          f"{p['update_s'] * 1e3:.2f} ms (utd {p['utd']}), evaluation episode "
          f"{p['eval_episode_s'] * 1e3:.1f} ms, other work per outer step "
          f"{p['step_overhead_s'] * 1e3:.0f} ms, configurator update "
          f"{p['configurator_update_s']:.2f} s, data per outer step "
          f"{p['bytes_per_step'] / 1024:.1f} KiB")
    up, tr = paper.upper, paper.trainer
    rows = [dict(section="pieces", **{k: float(x) for k, x in p.items()})]
    print(f"  prediction for paper.yaml (lanes {tr.lanes}, K {up.horizon}, N {up.phase_frames}, "
          f"{tr.eval_episodes} eval episodes), G = workers:")
    for w in [w for w in (1, 2, 4, 8, 16) if tr.lanes % w == 0]:
        s = predict(p, tr.lanes, up.horizon, up.phase_frames, tr.eval_episodes, w)
        rows.append(dict(section="prediction", workers=w, predicted_steps_per_s=s,
                         iteration_s=tr.lanes * up.horizon / s,
                         iterations=tr.outer_iterations,
                         run_s=tr.outer_iterations * tr.lanes * up.horizon / s))
        print(f"    {w} worker(s): {s:.4f} outer steps/s, {tr.lanes * up.horizon / s / 60:.1f} min "
              f"per outer iteration, {tr.outer_iterations * tr.lanes * up.horizon / s / 3600:.1f} h "
              f"for {tr.outer_iterations} iterations")
    # The check: the same scaled config on a simulated cluster of W one-CPU nodes.
    lanes, K, N, E = 2, 2, 200, 2
    if ray.is_initialized():
        ray.shutdown()
    print("  check on Ray's simulated cluster (one CPU per node), scaled config:")
    for w in (1, 2):
        cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
        for _ in range(w):
            cluster.add_node(num_cpus=1)
        try:
            r = run_variant("paper", "ray", w, 3, 0, scaled, address=cluster.address)
        finally:
            ray.shutdown()
            cluster.shutdown()
        pred = predict(p, lanes, K, N, E, w)
        m = r["steady_steps_per_s"]
        print(f"    {w} node(s): measured {m:.4f} (steady), predicted {pred:.4f} outer steps/s "
              f"(measured / predicted {m / pred:.2f})")
        rows.append(dict(section="cluster", workers=w, steady_steps_per_s=m,
                         predicted_steps_per_s=pred))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--config-name", default="default")
    ap.add_argument("--iterations", type=count(1), default=4)
    ap.add_argument("--oracle-every", type=count(), default=0,
                    help="reference every this many iterations (0: none; the last row's W*/S need it)")
    ap.add_argument("--variants", nargs="+", default=["serial:1", "serial:2", "ray:2"])
    ap.add_argument("--cost-model", action="store_true")
    ap.add_argument("--csv", type=path_arg, default=None, help="also write the rows here, under --label")
    ap.add_argument("--label", default="run", help="this run's name in --csv")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides for every variant")
    a = ap.parse_args(argv)
    print(f"machine: {os.cpu_count()} CPUs; torch {torch.__version__}; config {a.config_name}, "
          f"{a.iterations} outer iteration(s) per variant")
    rows = []
    for v in a.variants:
        ex, g = v.split(":")
        rows.append(run_variant(a.config_name, ex, int(g), a.iterations, a.oracle_every, a.overrides,
                                None))
        print(f"  done {rows[-1]['variant']}: {rows[-1]['wall_s']:.1f} s", flush=True)
    table(rows)
    out = [dict(section="variant", **{k: x for k, x in r.items() if k != "timings"},
                **{f"timing_{k}": x for k, x in r["timings"].items()},
                iterations=a.iterations, oracle_every=a.oracle_every) for r in rows]
    if a.cost_model:
        out += cost_model(a)
    if a.csv:
        write_csv(out, a.csv, a.label, f"{a.config_name} {' '.join(a.overrides)}".strip())
    return 0


def write_csv(rows: list[dict], path: str, label: str, config: str) -> None:
    """``rows`` under ``label`` in the CSV at ``path``, its rows of other labels kept."""
    from bilevel_torchrl.records import atomic_update_csv

    atomic_update_csv([dict(label=label, config=config, **r) for r in rows], path,
                      lambda r: r["label"] == label)


if __name__ == "__main__":
    sys.exit(main())
