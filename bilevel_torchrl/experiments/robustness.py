"""Robustness of a trained learner over its configuration space: J on a held-out grid.

A run's final learner (its newest checkpoint) is evaluated, with no training, at every point
of a grid of ``n`` points per dimension placed at the centres of n equal cells of the box
(:func:`heldout_grid`), checked disjoint from the run's training grid (the grid reference's,
``trainer.oracle_grid``), by ``scripts/robustness.py``. Per run: the mean J over the grid,
the worst case, CVaR at 10% (the mean of the lowest 10% of the grid's J) and, where the
lower level reports it, the success rate. Per method and metric: n, IQM, median and mean
over the seeds with 95% bootstrap CIs, and the probability of improvement over domain
randomization (:func:`~.intervals.summarize_rows`, rliable). The grid's points run on the run's executor
(``executor.evaluate_at_scores``).
"""

from __future__ import annotations

import math

import torch

from ..box import ConfigBox
from ..outer import TeacherConfig
from ..outer.paired import ROLES

METRICS = ("mean_J", "worst_J", "cvar10_J", "success_rate")


#: The most points a held-out grid may have (n^d): J at each costs episodes of the learner.
MAX_POINTS = 100_000


def heldout_grid(box: ConfigBox, n: int) -> torch.Tensor:
    """``n^d`` points ``[n^d, d]``: the centres of n equal cells per dimension of the box."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"points per dimension: must be an int >= 1, got {n!r}")
    if n ** box.dim > MAX_POINTS:
        raise ValueError(f"points per dimension: {n} gives {n}^{box.dim} grid points, more than "
                         f"{MAX_POINTS}")
    axes = [lo + (torch.arange(n, dtype=torch.float64) + 0.5) * (hi - lo) / n
            for lo, hi in zip(box.low.tolist(), box.high.tolist(), strict=True)]
    mesh = torch.meshgrid(*axes, indexing="ij")
    return torch.stack([m.reshape(-1) for m in mesh], -1)


def training_grid(box: ConfigBox, oracle_grid: int = 0) -> torch.Tensor:
    """The points of a run's grid reference (``trainer.oracle_grid`` on its box): what its
    oracle and heatmaps saw."""
    return box.grid(box.grid_sizes(oracle_grid))


def _clash(points: torch.Tensor, train: torch.Tensor, tol: float = 1e-9) -> int | None:
    """The index of the first held-out point on the training grid, else None."""
    d = torch.cdist(points, train.to(points.dtype))
    hit = (d < tol).any(-1)
    return int(torch.nonzero(hit)[0]) if bool(hit.any()) else None


def working_points(box: ConfigBox, train: torch.Tensor, upto: int = 20) -> list[int]:
    """The numbers of points per dimension (up to ``upto``) whose held-out grid misses
    ``train``."""
    return [n for n in range(1, upto + 1)
            if n ** box.dim <= MAX_POINTS and _clash(heldout_grid(box, n), train) is None]


def check_disjoint(points: torch.Tensor, train: torch.Tensor, tol: float = 1e-9,
                   box: ConfigBox | None = None) -> None:
    """ValueError when a held-out point is a training-grid point; with ``box`` it names the
    numbers of points that would do."""
    i = _clash(points, train, tol)
    if i is not None:
        ok = "" if box is None else f" (these do: {working_points(box, train)})"
        raise ValueError(f"points per dimension: the held-out point {points[i].tolist()} is on "
                         f"the run's training grid; choose another number of points{ok}")


#: The learners a run may be judged by: PAIRED's two, or a run's one (its "protagonist").
LEARNERS = tuple(ROLES)


def learner_groups(cfg, learner: str = "protagonist") -> tuple[list[int] | None, str]:
    """The lane groups whose learner is judged and its name: a PAIRED run's protagonist
    (group 0) or antagonist (group 1); any other run's every group (``"all"``), which has no
    antagonist."""
    if learner not in LEARNERS:
        raise ValueError(f"--learner: must be one of {list(LEARNERS)}, got {learner!r}")
    if cfg.trainer.configurator == "paired":
        return [ROLES[learner]], learner
    if learner == "antagonist":
        raise ValueError(f"--learner: antagonist: the run's configurator "
                         f"{cfg.trainer.configurator!r} trains one learner, not PAIRED's two")
    return None, "all"


def method_name(cfg) -> str:
    """The run's method: its configurator or teacher, "ppo_adversarial" for the PPO
    configurator under the adversarial objective, "<teacher>_beta<b>" for a buffer teacher
    at another rank temperature than the default's."""
    kind = cfg.trainer.configurator
    if kind == "ppo" and cfg.upper.objective == "adversarial":
        return "ppo_adversarial"
    if kind in ("plr", "robust_plr", "accel") and cfg.teacher.temperature != TeacherConfig().temperature:
        return f"{kind}_beta{cfg.teacher.temperature:g}"
    return kind


#: The columns of a held-out grid row that name its run (scripts/robustness.py's ``info``);
#: the configuration's own names follow them, then J.
INFO_COLUMNS = ("run", "method", "learner", "seed", "env", "iteration", "inner_frames",
                "learner_frames")


def config_names(columns: list[str]) -> list[str]:
    """The configuration's names among a robustness.csv's ``columns``."""
    return [c for c in columns[:columns.index("J")] if c not in INFO_COLUMNS]


def grid_rows(info: dict, names, points: torch.Tensor, out: dict) -> list[dict]:
    """One row per grid point: the run's ``info``, the point's coordinates, J, its standard
    error and the success rate where ``out`` (``evaluate_at_scores``) has one."""
    rows = []
    for i, p in enumerate(points.tolist()):
        row = {**info, **{name: x for name, x in zip(names, p, strict=True)},
               "J": float(out["J"][i]),
               # one episode per point has no standard error: left empty, not NaN
               "J_stderr": se if math.isfinite(se := float(out["J_stderr"][i])) else ""}
        if "success_rate" in out:
            row["success_rate"] = float(out["success_rate"][i])
        rows.append(row)
    return rows


def cvar(values: torch.Tensor, alpha: float = 0.1) -> float:
    """The mean of the lowest ceil(alpha * m) of ``m`` values (CVaR at level alpha)."""
    k = max(1, math.ceil(alpha * len(values)))
    return float(torch.sort(values).values[:k].mean())


def run_metrics(rows: list[dict]) -> dict:
    """Mean, worst case and CVaR 10% of J over one run's grid (and its mean success rate)."""
    J = torch.tensor([r["J"] for r in rows], dtype=torch.float64)
    out = {"mean_J": float(J.mean()), "worst_J": float(J.min()), "cvar10_J": cvar(J, 0.1)}
    if all("success_rate" in r for r in rows):
        out["success_rate"] = float(sum(r["success_rate"] for r in rows) / len(rows))
    return out


#: The method each other is compared with (probability of improvement), where it ran.
BASELINE = "domain_randomization"


def summarize(rows: list[dict], methods: list[str] | None = None) -> tuple[list[dict], list[dict]]:
    """``(per run, per method)``: each run's metrics, and per method and metric the
    :func:`~.intervals.summarize_rows` row over its runs (seeds), methods in ``methods``'
    order, with the method's env and its seeds."""
    from .intervals import summarize_rows

    runs: dict[str, list[dict]] = {}
    for r in rows:
        runs.setdefault(r["run"], []).append(r)
    per_run = []
    for name, rs in runs.items():
        first = rs[0]
        # which learner, its frames, and where its rows were measured
        frames = {k: first[k] for k in ("learner", "learner_frames", "measured_on") if k in first}
        per_run.append({"run": name, "method": first["method"], "seed": first["seed"],
                        "env": first["env"], "points": len(rs), **frames, **run_metrics(rs)})
    order = methods or sorted({r["method"] for r in per_run})
    ordered = [r for m in order for r in per_run if r["method"] == m]
    metrics = [k for k in METRICS if all(k in r for r in per_run)]
    per_method = []
    for row in summarize_rows(ordered, metrics, baseline=BASELINE):
        rs = [r for r in per_run if r["method"] == row["method"]]
        per_method.append({"env": rs[0]["env"], **row, "seed_list": " ".join(
            str(r["seed"]) for r in sorted(rs, key=lambda r: r["seed"]))})
    return per_run, per_method


def heatmap(rows: list[dict], names: list[str], path: str, methods: list[str] | None = None,
            title: str = "") -> None:
    """For d = 2: each method's median J over its seeds at every held-out point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = methods or sorted({r["method"] for r in rows})
    order = [m for m in order if any(r["method"] == m for r in rows)]
    xs = sorted({r[names[0]] for r in rows})
    ys = sorted({r[names[1]] for r in rows})
    grids = []
    for m in order:
        by = {}
        for r in rows:
            if r["method"] == m:
                by.setdefault((r[names[0]], r[names[1]]), []).append(r["J"])
        grids.append(torch.tensor([[float(torch.tensor(by[(x, y)]).median()) for x in xs]
                                   for y in ys]))
    lo = min(float(g.min()) for g in grids)
    hi = max(float(g.max()) for g in grids)
    fig, axes = plt.subplots(1, len(order), figsize=(2.6 * len(order) + 1, 2.8), squeeze=False,
                             sharey=True)
    half = [(xs[1] - xs[0]) / 2 if len(xs) > 1 else 0.5, (ys[1] - ys[0]) / 2 if len(ys) > 1 else 0.5]
    for ax, m, g in zip(axes[0], order, grids, strict=True):
        # each cell centred on its grid point
        im = ax.imshow(g.numpy(), origin="lower", aspect="auto", vmin=lo, vmax=hi,
                       cmap="viridis", extent=(xs[0] - half[0], xs[-1] + half[0],
                                               ys[0] - half[1], ys[-1] + half[1]))
        ax.set_title(LABELS.get(m, m), fontsize=9)
        ax.set_xlabel(names[0])
    axes[0][0].set_ylabel(names[1])
    fig.colorbar(im, ax=axes[0].tolist(), label="J (median over seeds)")
    if title:
        fig.suptitle(title, fontsize=10, y=1.06)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


LABELS = {"fixed": "fixed (the nominal configuration)", "domain_randomization": "DR",
          "plr": "PLR", "robust_plr": "robust PLR", "accel": "ACCEL",
          "ppo_adversarial": "PPO, adversarial objective", "plr_beta1": "PLR, beta = 1",
          "robust_plr_beta1": "robust PLR, beta = 1", "accel_beta1": "ACCEL, beta = 1",
          "paired": "PAIRED (its protagonist)", "paired_antagonist": "PAIRED's antagonist"}


def robustness_table(data) -> list[list[str]]:
    """docs/teachers.md's table from a robustness_summary.csv: per method, n and the IQM over
    its seeds [95% CI] of each run's mean, CVaR 10% and worst J on the grid, and the
    probability that its mean J beats domain randomization's [95% CI]."""
    from .intervals import ci_text

    (rows,) = data
    by = {(r["method"], r["metric"]): r for r in rows}
    methods = list(dict.fromkeys(r["method"] for r in rows))
    metrics = list(dict.fromkeys(r["metric"] for r in rows))
    success = "success_rate" in metrics
    out = [["method", "n", "mean J", "CVaR 10% of J", "worst J"]
           + (["success rate"] if success else []) + ["P(mean J > DR's)"]]
    for m in methods:
        mean = by[(m, "mean_J")]
        out.append([LABELS.get(m, m), str(mean["n"]), ci_text(mean, 2),
                    ci_text(by[(m, "cvar10_J")], 2), ci_text(by[(m, "worst_J")], 2)]
                   + ([ci_text(by[(m, "success_rate")], 2)] if success else [])
                   + [ci_text(mean, 2, "poi")])
    return out
