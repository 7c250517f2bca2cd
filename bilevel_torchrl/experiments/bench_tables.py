"""The benchmark tables of docs/, rendered from the CSVs the bench scripts write
(``scripts/bench_tabular.py``, ``bench_envs.py``, ``bench_inner.py`` and
``bench_scaling.py``, each with ``--csv``). :mod:`.report` lists them in its ``TABLES``."""

from __future__ import annotations

import math
import statistics

from .cells import fmt, num


def _ratio(a, b, spec: str = ".2f") -> str:
    a, b = num(a), num(b)
    return "-" if math.isnan(a) or math.isnan(b) or b == 0 else f"{format(a / b, spec)}x"


# ------------------------------------------------------------------ bench_tabular
TABULAR_BASE = {"lower": "the per-kernel NumPy loop", "upper": "the per-configuration loop",
                "upper-det": "the one-hot loop"}


def tabular_table(data):
    (rows,) = data
    out = [["level", "implementation", "seconds", "peak MiB", "speed-up vs the level's loop"]]
    for r in rows:
        sp = "1.0x (the loop)" if r["speedup"] in ("", None) else f"{fmt(r['speedup'], '.1f')}x"
        out.append([r["level"], r["impl"], fmt(r["seconds"], ".3f"), fmt(r["peak_mib"], ".1f"), sp])
    return out


# ------------------------------------------------------------------ bench_envs
def envs_single_table(data):
    (rows,) = data
    by = {r["system"]: r for r in rows if r["section"] == "single"}
    v5, cr = num(by["Reacher-v5"]["steps_per_s"]), num(by["ConfigurableReacher"]["steps_per_s"])
    return [["env", "steps/s", "against Reacher-v5"],
            ["Reacher-v5", f"{v5:.0f}", ""],
            ["ConfigurableReacher", f"{cr:.0f}",
             f"{cr / v5:.2f}x as fast ({100 * (v5 / cr - 1):+.1f}% time per step; aim: at most "
             f"+10%)"]]


BATCHED = ("gym vector", "TorchRL rollout", "collector", "GymWrapper(SyncVectorEnv)",
           "SerialEnv(GymEnv)", "ParallelEnv(2 workers)")


def envs_batched_table(data):
    (rows,) = data
    rows = [r for r in rows if r["section"] == "batched"]
    systems = [s for s in BATCHED if any(r["system"] == s for r in rows)]
    head = ["num_envs", "gym vector", "TorchRL rollout", "ratio", "collector", "ratio"]
    out = [head + systems[3:]]
    for n in sorted({int(r["num_envs"]) for r in rows}):
        sps = {r["system"]: r["steps_per_s"] for r in rows if int(r["num_envs"]) == n}
        g = sps["gym vector"]
        line = [str(n), fmt(g, ".0f"), fmt(sps["TorchRL rollout"], ".0f"),
                _ratio(g, sps["TorchRL rollout"])[:-1], fmt(sps["collector"], ".0f"),
                _ratio(g, sps["collector"])[:-1]]
        out.append(line + [fmt(sps.get(s), ".0f") for s in systems[3:]])
    return out


# ------------------------------------------------------------------ bench_inner
INNER_NAMES = {"ours[fused]": "ours, `fused`", "ours[torchrl]": "ours, `torchrl` (SACLoss)",
               "SB3": "Stable-Baselines3 SAC"}


def _median(rows, key) -> float:
    vals = [num(r.get(key)) for r in rows]
    vals = [x for x in vals if not math.isnan(x)]
    return statistics.median(vals) if vals else math.nan


def _throughput(rows):
    tp = [r for r in rows if r["section"] == "throughput"]
    return {s: [r for r in tp if r["system"] == s] for s in INNER_NAMES if
            any(r["system"] == s for r in tp)}


def inner_throughput_table(data):
    (rows,) = data
    out = [["system", "env steps/s (median of rounds)", "per round", "update", "collection",
            "peak RSS"]]
    for s, rs in _throughput(rows).items():
        upd = _median(rs, "update_ms")
        col = _median(rs, "collect_ms_per_frame")
        out.append([INNER_NAMES[s], fmt(_median(rs, "steps_per_s"), ".1f"),
                    ", ".join(fmt(r["steps_per_s"], ".1f") for r in rs),
                    "" if math.isnan(upd) else f"{upd:.1f} ms",
                    "" if math.isnan(col) else f"{col:.2f} ms/frame",
                    f"{max(num(r['peak_rss_mb']) for r in rs):.0f} MB"])
    return out


def inner_ratio_table(data):
    (rows,) = data
    tp = _throughput(rows)
    med = {s: _median(rs, "steps_per_s") for s, rs in tp.items()}
    r0 = next(iter(tp.values()))[0]
    sb3 = med.get("SB3", math.nan)
    return [["threads per job", "timed frames per round x rounds", "ours, fused update",
             "ours, TorchRL SACLoss", "SB3 SAC", "fused / SB3"],
            [r0["threads"] or "default", f"{r0['tp_frames']} x {len(next(iter(tp.values())))}",
             fmt(med.get("ours[fused]"), ".1f"), fmt(med.get("ours[torchrl]"), ".1f"),
             fmt(sb3, ".1f"), f"**{_ratio(med.get('ours[fused]'), sb3)}**"]]


def inner_solve_table(data):
    (rows,) = data
    out = [["system", "seed", "frames to solve", "training time", "evaluating", "peak RSS"]]
    for r in rows:
        if r["section"] != "solve":
            continue
        solved = r["frames"] not in ("", None)
        out.append([r["system"], r["seed"], r["frames"] if solved else "not solved",
                    f"{fmt(r['train_s'], '.1f')} s" if solved else "-",
                    f"{fmt(r['eval_s'], '.1f')} s" if solved else "-",
                    f"{fmt(r['peak_rss_mb'], '.0f')} MB"])
    return out


def inner_sparse_table(data):
    (rows,) = data
    out = [["system", "success rate (mean) [per seed]", "reach rate", "return",
            "train time/run", "peak RSS"]]
    for s, label in (("SAC", "SAC"), ("HuRL", "HuRL, distance heuristic, lam = 0.5 constant")):
        rs = [r for r in rows if r["section"] == "sparse" and r["system"] == s]
        if not rs:
            continue
        sr = [num(r["success_rate"]) for r in rs]
        out.append([label, f"{statistics.mean(sr):.2f} [{', '.join(f'{x:.2f}' for x in sr)}]",
                    f"{statistics.mean(num(r['reach_rate']) for r in rs):.2f}",
                    f"{statistics.mean(num(r['return']) for r in rs):.1f}",
                    f"{statistics.mean(num(r['train_s']) for r in rs):.0f} s",
                    f"{max(num(r['peak_rss_mb']) for r in rs):.0f} MB"])
    return out


# ------------------------------------------------------------------ bench_scaling
def _label(rows, label, section):
    return [r for r in rows if r["label"] == label and r["section"] == section]


def scaling_variants_table(label: str):
    def render(data):
        (rows,) = data
        vs = _label(rows, label, "variant")
        base = next(r for r in vs if r["variant"] == "serial G=1")
        out = [["variant", "build s", "wall s", "outer steps/s (all / steady)",
                "x serial G = 1 (all / steady)", "S at the last reference (iteration)"]]
        for r in vs:
            S = "-" if r["S"] in ("", None) else f"{fmt(r['S'], '.3f')} ({r['ref_iteration']})"
            out.append([r["variant"], fmt(r["build_s"], ".1f"), fmt(r["wall_s"], ".1f"),
                        f"{fmt(r['steps_per_s'], '.2f')} / {fmt(r['steady_steps_per_s'], '.2f')}",
                        f"{_ratio(r['steps_per_s'], base['steps_per_s'])} / "
                        f"{_ratio(r['steady_steps_per_s'], base['steady_steps_per_s'])}", S])
        return out
    return render


def scaling_pieces_table(data):
    (rows,) = data
    (p,) = _label(rows, "cost_model", "pieces")
    return [["piece", "measured"],
            ["t_frame, collecting one inner frame", f"{num(p['collect_per_frame']) * 1e3:.2f} ms"],
            ["t_update, one SAC update", f"{num(p['update_s']) * 1e3:.2f} ms"],
            ["t_episode, one 50-step evaluation episode",
             f"{num(p['eval_episode_s']) * 1e3:.1f} ms"],
            ["t_other, per outer step", f"{num(p['step_overhead_s']) * 1e3:.0f} ms"],
            ["t_ppo, one configurator update", f"{num(p['configurator_update_s']):.3f} s"],
            ["data moved per outer step (targets down, `InnerResult` up)",
             f"{num(p['bytes_per_step']) / 1024:.1f} KiB"]]


def scaling_prediction_table(data):
    (rows,) = data
    out = [["workers = G", "outer steps/s", "per outer iteration", "iterations, no reference"]]
    for r in _label(rows, "cost_model", "prediction"):
        out.append([r["workers"], fmt(r["predicted_steps_per_s"], ".2f"),
                    f"{fmt(r['iteration_s'], '.1f')} s",
                    f"{r['iterations']}: {num(r['run_s']) / 60:.1f} min"])
    return out


def scaling_cluster_table(data):
    (rows,) = data
    out = [["nodes", "measured (steady)", "predicted", "measured / predicted"]]
    for r in _label(rows, "cost_model", "cluster"):
        out.append([r["workers"], fmt(r["steady_steps_per_s"], ".2f"),
                    fmt(r["predicted_steps_per_s"], ".2f"),
                    _ratio(r["steady_steps_per_s"], r["predicted_steps_per_s"])[:-1]])
    return out


_INNER_TP = ("python scripts/bench_inner.py --sections throughput --threads 2 --tp-frames 600 "
             "--tp-rounds 2 --csv docs/bench_inner.csv")
_INNER_LONG = "python scripts/bench_inner.py --sections solve sparse --csv docs/bench_inner.csv"
_SCALING = "python scripts/bench_scaling.py --csv docs/bench_scaling.csv"
#: name: (CSVs, the command that writes them, the renderer), for :data:`.report.TABLES`
BENCH = {
    "bench_tabular": (("docs/bench_tabular.csv",),
                      "python scripts/bench_tabular.py --csv docs/bench_tabular.csv",
                      tabular_table),
    "bench_envs_single": (("docs/bench_envs.csv",),
                          "python scripts/bench_envs.py --alternatives --csv docs/bench_envs.csv",
                          envs_single_table),
    "bench_envs_batched": (("docs/bench_envs.csv",),
                           "python scripts/bench_envs.py --alternatives --csv docs/bench_envs.csv",
                           envs_batched_table),
    "bench_inner_throughput": (("docs/bench_inner.csv",), _INNER_TP, inner_throughput_table),
    "bench_inner_ratio": (("docs/bench_inner.csv",), _INNER_TP, inner_ratio_table),
    "bench_inner_solve": (("docs/bench_inner.csv",), _INNER_LONG, inner_solve_table),
    "bench_inner_sparse": (("docs/bench_inner.csv",), _INNER_LONG, inner_sparse_table),
    "scaling_variants": (("docs/bench_scaling.csv",), f"{_SCALING} --label variants4",
                         scaling_variants_table("variants4")),
    "scaling_job": (("docs/bench_scaling.csv",),
                    f"{_SCALING} --iterations 31 --oracle-every 5 --variants serial:1 ray:2 "
                    "--label job31", scaling_variants_table("job31")),
    "scaling_pieces": (("docs/bench_scaling.csv",),
                       f"{_SCALING} --variants serial:1 --iterations 1 --cost-model "
                       "--label cost_model", scaling_pieces_table),
    "scaling_prediction": (("docs/bench_scaling.csv",),
                           f"{_SCALING} --variants serial:1 --iterations 1 --cost-model "
                           "--label cost_model", scaling_prediction_table),
    "scaling_cluster": (("docs/bench_scaling.csv",),
                        f"{_SCALING} --variants serial:1 --iterations 1 --cost-model "
                        "--label cost_model", scaling_cluster_table),
}
