"""Seed-grid experiments of the inner learner, in seed 001's form, resumable.

One *run* is one method with one seed: a learner built from a ``sac`` and an ``env``
mapping (the sections of ``configs/*.yaml``), optionally warm-started by BC, trained
for a number of *iterations* (one collector batch of ``sac.frames_per_batch`` frames
and its updates), with the deterministic mean policy evaluated after every iteration.
:func:`run_curve` writes the run's ``curve.json`` (atomically) after every iteration
and a checkpoint (with the replay buffer) every ``checkpoint_every`` iterations and at
the end, so a killed run resumes, a finished one is skipped, and a finished one can be
extended to more iterations. :mod:`.runner` runs many of them (task ``curve``);
:func:`percentile_rows` and :func:`plot_percentiles` give the seed's figure form: the
25th, 50th and 75th percentiles over seeds of each metric per iteration.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from ..checkpoint import save_data
from ..envs import InnerEnvConfig
from ..inner import SACConfig, behavior_clone, load_offline, sac_from_env_config
from ..plotting import pyplot, save_figure
from ..records import atomic_write_csv, atomic_write_json, read_json

CURVE = "curve.json"
METRICS = ("return", "success_rate")


def _write_json(obj: Any, path: str) -> None:
    atomic_write_json(obj, path)


def read_curve(run_dir: str) -> dict | None:
    """The ``curve.json`` of a run folder, or None when there is none yet."""
    return read_json(os.path.join(run_dir, CURVE))


def is_done(run_dir: str, iterations: int) -> bool:
    """Whether a run folder holds a finished curve of at least ``iterations`` iterations."""
    c = read_curve(run_dir)
    return bool(c) and c.get("finished_iterations", -1) >= iterations


def run_curve(run_dir: str, sac: dict, env: dict, *, iterations: int, eval_episodes: int = 10,
              bc_path: str | None = None, bc_epochs: int = 30, bc_batch_size: int = 128,
              bc_lr: float = 1e-3, eval_before: bool = False, policy_every: int = 0,
              checkpoint_every: int = 5, meta: dict | None = None) -> dict:
    """Train one run for ``iterations`` iterations, evaluating after each; resumable.

    Args:
        run_dir: the run's folder (``curve.json``, ``ckpt.pt``, ``policies/``).
        sac, env: ``SACConfig`` and ``InnerEnvConfig`` fields (plain mappings).
        iterations: the budget; iteration i collects one batch of ``sac.frames_per_batch``
            frames and runs its updates.
        eval_episodes: rollouts of the deterministic mean policy per evaluation.
        bc_path: offline data for a BC warm start of the actor (l2 on the mean action).
        eval_before: also evaluate before the first iteration (iteration 0: the BC policy,
            or the initial one).
        policy_every: save the actor to ``policies/`` after iterations 1, 1 + k, 1 + 2k, ...
            (0: never): behaviour policies for ``collect``.
        checkpoint_every: iterations between checkpoints (and always after the last).
        meta: extra fields recorded in ``curve.json`` (method, seed, ...).

    Returns the curve: ``{"records": [...], "finished_iterations", "wall_s", ...}``, one
    record per evaluation with ``iteration``, ``frames``, ``updates``, ``lam``, ``return``,
    ``return_std``, ``length``, ``success_rate`` and ``reach_rate`` (goal envs only),
    ``train_s``, ``eval_s``.
    """
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise ValueError(f"iterations: must be an int >= 0, got {iterations!r}")
    os.makedirs(run_dir, exist_ok=True)
    old = read_curve(run_dir)
    if old and old.get("finished_iterations", -1) >= iterations:
        return old
    cfg = SACConfig.from_dict(sac)
    env_cfg = InnerEnvConfig.from_dict(env)
    learner = sac_from_env_config(cfg, env_cfg)
    iter_frames = cfg.frames_per_batch
    ckpt = os.path.join(run_dir, "ckpt.pt")
    policy_dir = os.path.join(run_dir, "policies")
    t_start = time.perf_counter()
    prior_wall = 0.0
    records: list[dict] = []
    if os.path.exists(ckpt) and old:
        learner.load(ckpt)
        done_iters = learner.frames // iter_frames
        records = [r for r in old["records"] if r["iteration"] <= done_iters]
        prior_wall = float(old.get("wall_s", 0.0))
    else:
        if bc_path:
            data = load_offline(bc_path)
            sp = learner.action_spec.space
            gen = torch.Generator().manual_seed(cfg.seed)
            behavior_clone(learner.actor_net, data["observation"], data["action"],
                           sp.low.reshape(-1, learner.act_dim)[0],
                           sp.high.reshape(-1, learner.act_dim)[0], epochs=bc_epochs,
                           lr=bc_lr, batch_size=bc_batch_size, generator=gen)
        if eval_before:
            te = time.perf_counter()
            ev = learner.evaluate(eval_episodes)
            records.append(_record(0, learner, ev, 0.0, time.perf_counter() - te))
    head = {"meta": dict(meta or {}), "iterations": iterations, "iter_frames": iter_frames,
            "sac": cfg.to_dict(), "env": dict(env), "bc_path": bc_path}

    def write(finished: int) -> None:
        _write_json({**head, "records": records, "finished_iterations": finished,
                     "wall_s": prior_wall + time.perf_counter() - t_start},
                    os.path.join(run_dir, CURVE))

    done_iters = learner.frames // iter_frames
    try:
        while done_iters < iterations:
            tt = time.perf_counter()
            learner.train(iter_frames)
            train_s = time.perf_counter() - tt
            done_iters = learner.frames // iter_frames
            te = time.perf_counter()
            ev = learner.evaluate(eval_episodes)
            records.append(_record(done_iters, learner, ev, train_s, time.perf_counter() - te))
            if policy_every and (done_iters - 1) % policy_every == 0:
                os.makedirs(policy_dir, exist_ok=True)
                save_data({"config": cfg.to_dict(),
                                   "actor": learner.actor_net.state_dict(),
                                   "frames": learner.frames, "env_id": env_cfg.id},
                                  os.path.join(policy_dir, f"actor_{done_iters:04d}.pt"))
            last = done_iters >= iterations
            if last or (checkpoint_every and done_iters % checkpoint_every == 0):
                learner.save(ckpt, include_buffer=True)
            # Records past the checkpoint are redone on a resume (dropped above).
            write(done_iters if last else -1)
        write(done_iters)
    finally:
        learner.close()
    return read_curve(run_dir)


def _record(iteration: int, learner, ev: dict, train_s: float, eval_s: float) -> dict:
    out = {"iteration": iteration, "frames": learner.frames, "updates": learner.updates,
           "lam": learner.lam}
    for k in ("return", "return_std", "length", "success_rate", "reach_rate"):
        if k in ev:
            out[k] = ev[k]
    out.update(train_s=train_s, eval_s=eval_s)
    return out


# ------------------------------------------------------------------------ seed grids


# --------------------------------------------------------------------- percentiles


def percentile_rows(curves: dict[str, list[dict]], metrics: Sequence[str] = METRICS,
                    flat: Sequence[str] = ()) -> list[dict]:
    """25th/50th/75th percentiles over seeds, per method and iteration.

    ``curves`` maps a method to its runs' curves. Only iterations that every finished
    seed of a method has reached are kept. Methods in ``flat`` have one evaluation
    (iteration 0, e.g. BC) and are repeated at every iteration of the longest method.
    """
    rows = []
    longest = max((max(r["iteration"] for r in c["records"]) for cs in curves.values()
                   for c in cs if c["records"]), default=0)
    for method, cs in curves.items():
        cs = [c for c in cs if c["records"]]
        if not cs:
            continue
        by_iter = [{r["iteration"]: r for r in c["records"]} for c in cs]
        if method in flat:
            iters = range(0, longest + 1)
            get = (lambda d, i: d[min(d)])  # noqa: E731 -- the single evaluation
        else:
            common = set.intersection(*(set(d) for d in by_iter))
            iters = sorted(common)
            get = (lambda d, i: d[i])  # noqa: E731
        for it in iters:
            recs = [get(d, it) for d in by_iter]
            row = {"method": method, "iteration": it, "frames": int(np.median(
                [r["frames"] for r in recs])) if method not in flat else 0,
                "seeds": len(recs)}
            for m in metrics:
                vals = [r[m] for r in recs if m in r]
                if not vals:
                    continue
                p25, p50, p75 = np.percentile(vals, [25, 50, 75])
                row.update({f"{m}_p25": float(p25), f"{m}_p50": float(p50),
                            f"{m}_p75": float(p75)})
            rows.append(row)
    return rows


def final_runs(curves: dict[str, list[dict]], metrics: Sequence[str] = METRICS) -> list[dict]:
    """One row per run: its method, seed and ``metrics`` at the last iteration that every run
    of its method reached (a method of one evaluation, BC, at that one)."""
    rows = []
    for method, cs in curves.items():
        cs = [c for c in cs if c["records"]]
        if not cs:
            continue
        last = min(max(r["iteration"] for r in c["records"]) for c in cs)
        for c in cs:
            by = {r["iteration"]: r for r in c["records"]}
            rec = by.get(last, c["records"][-1])
            rows.append({"method": method, "seed": (c.get("meta") or {}).get("seed"),
                         "iteration": rec["iteration"], "frames": rec.get("frames"),
                         **{m: rec[m] for m in metrics if m in rec}})
    return rows


def write_final_intervals(curves: dict[str, list[dict]], out: str, baseline: str,
                          metrics: Sequence[str] = METRICS) -> list[dict]:
    """``<out>_runs.csv`` (:func:`final_runs`), ``<out>_summary.csv`` (per metric and
    method, n, IQM, median and mean [95% CI] over the runs and P(> ``baseline``) [95% CI],
    :func:`.intervals.summarize_rows`) and, with three or more runs of a method,
    ``<out>_profile.png`` (the performance profile of the first metric); returns the
    summary."""
    from .intervals import summarize_rows

    runs = final_runs(curves, metrics)
    shown = [m for m in metrics if any(m in r for r in runs)]
    summary = summarize_rows(runs, shown, baseline=baseline)
    atomic_write_csv(runs, out + "_runs.csv")
    atomic_write_csv(summary, out + "_summary.csv", record_environment=False)
    scores: dict[str, list] = {}
    for r in runs:
        scores.setdefault(r["method"], []).append(r.get(shown[0]))
    from .intervals import performance_profile

    performance_profile(scores, out + "_profile.png", LABELS.get(shown[0], shown[0]),
                        "each run's last iteration")
    return summary


def write_rows_csv(rows: list[dict], path: str) -> str:
    """The percentile rows as CSV (atomic), columns in first-seen order."""
    return atomic_write_csv(rows, path, fmt=lambda v: f"{v:.6g}" if isinstance(v, float) else v)


LABELS = {"return": "evaluation return (undiscounted, 10 rollouts)",
          "success_rate": "success rate"}


def plot_percentiles(rows: list[dict], path: str, *, metrics: Sequence[str] = METRICS,
                     title: str = "", labels: dict[str, str] | None = None) -> str:
    """Median (line) and 25th-75th percentile band (shade) per method, one panel per metric."""

    plt = pyplot()
    metrics = [m for m in metrics if any(f"{m}_p50" in r for r in rows)]
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.2 * len(metrics), 3.8), squeeze=False)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    for ax, m in zip(axes[0], metrics, strict=True):
        for k, method in enumerate(methods):
            rs = [r for r in rows if r["method"] == method and f"{m}_p50" in r]
            if not rs:
                continue
            x = [r["iteration"] for r in rs]
            color = f"C{k}"
            name = (labels or {}).get(method, method)
            ax.plot(x, [r[f"{m}_p50"] for r in rs], color=color,
                    label=f"{name} ({rs[0]['seeds']} seeds)")
            ax.fill_between(x, [r[f"{m}_p25"] for r in rs], [r[f"{m}_p75"] for r in rs],
                            color=color, alpha=0.2, linewidth=0)
        ax.set_xlabel("iteration")
        ax.set_ylabel(LABELS.get(m, m))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    if title:  # wrapped to the figure's width (about 60 characters a panel at this size)
        import textwrap

        fig.suptitle(textwrap.fill(title, 60 * len(metrics)), fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def gather_curves(run_dir: str, methods: Sequence[str]) -> dict[str, list[dict]]:
    """The curves found under ``run_dir/METHOD/SEED`` (finished or not), by method."""
    out: dict[str, list[dict]] = {}
    for method in methods:
        folder = os.path.join(run_dir, method)
        names = sorted(os.listdir(folder)) if os.path.isdir(folder) else []
        out[method] = [c for n in names if (c := read_curve(os.path.join(folder, n)))]
    return out


def write_summary(run_dir: str, out: str, curves: dict[str, list[dict]],
                  final: dict[str, dict], elapsed: float | None, **fields) -> dict:
    """``run_dir/summary.json`` (atomic): ``fields``, the final rows, each method's summed
    run wall time and the experiment's; prints the final table."""
    summary = {**fields, "final": final,
               "run_wall_s": {m: sum(c.get("wall_s", 0.0) for c in cs)
                              for m, cs in curves.items()},
               "experiment_wall_s": elapsed}
    atomic_write_json(summary, os.path.join(run_dir, "summary.json"), indent=1)
    print(f"wrote {out}.csv and {out}.png")
    print(final_table(final, ("success_rate", "return")))
    return summary


def final_summary(rows: list[dict], metrics: Sequence[str] = METRICS) -> dict[str, dict]:
    """Per method: the last iteration's row (median and quartiles of each metric)."""
    out: dict[str, dict] = {}
    for r in rows:
        if r["method"] not in out or r["iteration"] >= out[r["method"]]["iteration"]:
            out[r["method"]] = r
    return out


def final_table(final: dict[str, dict], metrics: Sequence[str] = METRICS) -> str:
    """:func:`final_summary` as a Markdown table: per method its seeds, last iteration,
    frames and each metric's median [25th, 75th percentile] (metrics it lacks are left out)."""
    names = {"return": ("return", ".1f"), "success_rate": ("success", ".2f")}
    shown = [m for m in metrics if any(f"{m}_p50" in r for r in final.values())]
    head = "| method | seeds | iteration | frames | " + " | ".join(
        f"{names.get(m, (m, ''))[0]} p50 [p25, p75]" for m in shown) + " |"
    lines = [head, "| " + " | ".join(["---"] * (4 + len(shown))) + " |"]
    for method, r in final.items():
        cells = []
        for m in shown:
            f = names.get(m, (m, ".3g"))[1]
            cells.append(f"{r[f'{m}_p50']:{f}} [{r[f'{m}_p25']:{f}}, {r[f'{m}_p75']:{f}}]")
        lines.append(f"| {method} | {r['seeds']} | {r['iteration']} | {r['frames']} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)
