"""The trainer's reference: the oracle of the upper MDP on the current inner learner(s).

Up to ``box.GRID_ORACLE_MAX_DIM`` dimensions it is the grid oracle on the box's n^d grid
(seed 000's bi-level VI, exact for the discretized upper MDP); above, the sampling oracle
(cross-entropy search on the same J: a reference, not an optimum). :func:`measure` gives
W* (the oracle's value), W_fixed (staying put) and J's statistics on the grid: what the
normalized score S = (R - W_fixed) / (W* - W_fixed) is computed from.
"""

from __future__ import annotations

import torch

from ..box import GRID_ORACLE_MAX_DIM, ConfigBox
from ..outer import GridOracle, SamplingOracle
from .episode import Interrupted


def oracle_grid_size(cfg, upper) -> int:
    """Grid points per axis of Reacher's target box: ``cfg.oracle_grid`` (a TrainerConfig),
    or (0) spacing = ``upper.max_shift`` (any box: ``ConfigBox.grid_sizes``)."""
    return cfg.oracle_grid or int(round(2 * upper.bounds / upper.max_shift)) + 1


def neighbour_diff(J: torch.Tensor, n) -> float:
    """The median |J difference| between neighbouring cells of the grid (``n`` points per
    axis, or one size per axis; the first axis slowest, as ``ConfigBox.grid``): the
    resolution J's standard error has to beat."""
    sizes = (int(n), int(n)) if isinstance(n, int) else tuple(int(x) for x in n)
    g = torch.as_tensor(J, dtype=torch.float64).reshape(sizes)
    d = torch.cat([g.diff(dim=i).abs().reshape(-1) for i in range(g.ndim) if sizes[i] > 1])
    return float(d.median())


def make_reference_oracle(cfg, upper, box: ConfigBox, start: torch.Tensor | None):
    """``(oracle, kind, grid_sizes)`` for a TrainerConfig ``cfg`` and an UpperConfig
    ``upper``: the grid oracle ("grid", the grid's sizes per axis) for d <=
    GRID_ORACLE_MAX_DIM, else the sampling oracle ("sampling", None) planned from the reset
    configuration ``start`` (fixed resets) or a fixed sample of uniform ones."""
    if box.dim <= GRID_ORACLE_MAX_DIM:
        sizes = box.grid_sizes(cfg.oracle_grid)
        oracle = GridOracle(
            box.grid(sizes), box.shift_grid(cfg.oracle_shifts), None, None, upper.lambda_cost,
            upper.upper_discount, upper.horizon, upper.objective, box=box)
        return oracle, "grid", sizes
    if upper.reset_mode == "fixed":
        starts = start.double().reshape(1, -1)
    else:  # a fixed sample of reset configurations, from a stream of its own
        starts = box.uniform(8, torch.Generator().manual_seed(cfg.seed + 7)).double()
    oracle = SamplingOracle(box, upper.lambda_cost, upper.upper_discount, upper.horizon,
                            upper.objective, starts=starts, seed=cfg.seed)
    return oracle, "sampling", None


class AfterPhase:
    """The executor's J as an adapting episode sees it: at each point, after an inner phase
    of ``frames`` from the learner every outer episode starts from
    (``evaluate_after_phase_stats``), not of the learner as it stands."""

    def __init__(self, executor, frames: int, stopped=lambda: False):
        if not hasattr(executor, "evaluate_after_phase_stats"):
            raise ValueError(f"trainer.reference_phase_frames: the executor "
                             f"{type(executor).__name__} cannot train before it evaluates")
        self.executor, self.frames, self.stopped = executor, int(frames), stopped

    def evaluate_at(self, points, episodes):
        return self.evaluate_at_stats(points, episodes)[0]

    def evaluate_at_stats(self, points, episodes):
        out = self.executor.evaluate_after_phase_stats(points, self.frames, episodes)
        if self.stopped():  # its remaining points were skipped: a stop between iterations
            raise Interrupted
        return out


def measure(oracle, kind: str, grid_sizes, executor, upper, episodes: int) -> dict:
    """J on the grid from the executor's current learner(s), and the oracle's W* and W_fixed.

    Each grid point's J is the mean of ``episodes`` evaluation episodes (``J_grid_stderr``:
    the median of their standard errors over the grid, beside ``J_grid_neighbour_diff``: the
    median |J difference| between neighbouring cells). W* is the maximum over paths of that
    J, so it also picks the noise; the chosen path is evaluated again on fresh episodes (at
    the points it visits), giving ``oracle_W_star_fresh``, an unbiased estimate of what the
    oracle's path is worth. The oracle is refreshed in place (it then acts on this J).
    """
    if kind == "sampling":
        def J_fn(points):
            return executor.evaluate_at(points.float(), episodes)

        w_star = float(oracle.solve(J_fn).mean())
        return {"oracle_W_star": w_star, "oracle_W_star_fresh": float(oracle.plan_values(J_fn).mean()),
                "oracle_W_fixed": float(oracle.W_fixed.mean()),
                "oracle_evaluations": oracle.evaluations}
    evaluate = getattr(executor, "evaluate_at_stats", None)
    points = oracle.points.float()
    if evaluate is None:  # an executor without standard errors
        J_grid, se = executor.evaluate_at(points, episodes), None
    else:
        J_grid, se = evaluate(points, episodes)
    oracle.refresh(J_grid)
    mode, start = upper.reset_mode, upper.start_config
    w_star, w_fixed = oracle.values_at_reset(mode, start)
    # The chosen path, re-evaluated on fresh episodes at the points it visits.
    starts = oracle.reset_indices(mode, start)
    visited = torch.unique(oracle.paths(starts)[:, 1:])
    J_fresh = oracle.J.clone()
    J_fresh[visited] = torch.as_tensor(executor.evaluate_at(points[visited], episodes),
                                       dtype=torch.float64)
    w_fresh = float(oracle.policy_values(J_fresh)[starts].mean())
    out = {"oracle_W_star": w_star, "oracle_W_star_fresh": w_fresh, "oracle_W_fixed": w_fixed,
           "J_grid_max": float(J_grid.max()), "J_grid_min": float(J_grid.min()),
           "J_grid_neighbour_diff": neighbour_diff(J_grid, grid_sizes)}
    if se is not None:
        out["J_grid_stderr"] = float(se.double().median())
    return out


def has_solution(oracle, kind: str) -> bool:
    """Whether the oracle has been measured (the grid oracle needs it before acting)."""
    return (oracle.policies if kind == "grid" else oracle.plans) is not None
