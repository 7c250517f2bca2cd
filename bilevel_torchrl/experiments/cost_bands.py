"""Where the change cost changes the grid oracle's choice: the bands of lambda_cost.

On an exact J landscape (``envs.standins.reacher_episode_lane`` on the trainer's grid), the
grid oracle's path from the reset configuration is a step function of
``upper.lambda_cost``: :func:`cost_bands` finds its steps (a scan on a log grid, then
bisection of each change) and gives one row per band, the path and the band's edges.
``docs/cost_bands.csv`` is this table for ``configs/default.yaml``
(``python scripts/report.py --bands``); ``tests/test_default_cost.py`` checks every row
against brute force over all 9^K shift sequences.
"""

from __future__ import annotations

import math

import torch

from ..envs.standins import grid_points, reacher_episode_lane
from ..outer import GridOracle, shift_grid
from ..trainer.reference import oracle_grid_size

#: The columns of docs/cost_bands.csv.
BAND_COLUMNS = ("lambda_low", "lambda_high", "path", "final_x", "final_y", "moves",
                "shift_distance")


def exact_landscape(cfg):
    """``(points, J)`` of the exact stand-in on the grid of a BilevelConfig's reference."""
    up = cfg.upper
    n = oracle_grid_size(cfg.trainer, up)
    points = grid_points(n, up.bounds)
    J = reacher_episode_lane(n, up.bounds, cfg.reacher.max_episode_steps).evaluate_at(points)
    return points, J


def oracle_solution(cfg, points, J, lambda_cost: float) -> tuple[tuple[int, ...], float, float]:
    """The grid oracle's path (grid indices, the start first) at ``lambda_cost``, its W* and
    W_fixed at the reset configuration."""
    up, tr = cfg.upper, cfg.trainer
    g = GridOracle(points, shift_grid(up.max_shift, tr.oracle_shifts), up.max_shift, up.bounds,
                   float(lambda_cost), up.upper_discount, up.horizon, up.objective)
    g.refresh(J)
    p = int(g.snap(torch.tensor([up.start_config]))[0])
    path = [p]
    for k in range(up.horizon):
        p = int(g.next_index[p, g.policies[k, p]])
        path.append(p)
    return (tuple(path), *g.values_at_reset(up.reset_mode, up.start_config))


def oracle_path(cfg, points, J, lambda_cost: float) -> tuple[int, ...]:
    """The grid oracle's path (grid indices, the start first) at ``lambda_cost``."""
    return oracle_solution(cfg, points, J, lambda_cost)[0]


def cost_bands(cfg, points, J, lambda_max: float = 1000.0, steps: int = 400,
               tol: float = 1e-3) -> list[dict]:
    """The bands of lambda_cost in [0, ``lambda_max``] over which the oracle's path is one:
    rows ``{"lambda_low", "lambda_high", "path"}`` in order (``lambda_high`` of the last is
    inf when its path holds at ``lambda_max``). The edges are bisected to ``tol`` (relative);
    a band narrower than the scan's step (a factor of about ``lambda_max ** (1 / steps)``)
    can be missed."""
    grid = [0.0] + [lambda_max ** (i / steps) * 1e-2 ** (1 - i / steps) for i in range(steps + 1)]
    paths = [oracle_path(cfg, points, J, lam) for lam in grid]
    edges = []
    for i in range(len(grid) - 1):
        if paths[i] != paths[i + 1]:
            lo, hi = grid[i], grid[i + 1]
            while hi - lo > tol * max(hi, 1e-9):
                mid = 0.5 * (lo + hi)
                if oracle_path(cfg, points, J, mid) == paths[i]:
                    lo = mid
                else:
                    hi = mid
            edges.append((0.5 * (lo + hi), paths[i], paths[i + 1]))
    rows, low = [], 0.0
    for edge, path, _ in edges:
        rows.append({"lambda_low": low, "lambda_high": edge, "path": path})
        low = edge
    rows.append({"lambda_low": low, "lambda_high": math.inf, "path": paths[-1]})
    return rows


def band_table(cfg, rows: list[dict], points) -> list[dict]:
    """The CSV rows of :func:`cost_bands`: edges rounded to 3 significant digits, the path as
    ``x,y`` points joined by ``" > "``, its end, its number of moves and its shift distance."""
    out = []
    for r in rows:
        xy = points[list(r["path"])]
        steps = (xy[1:] - xy[:-1]).norm(dim=-1)
        out.append({
            "lambda_low": float(f"{r['lambda_low']:.3g}"),
            "lambda_high": r["lambda_high"] if math.isinf(r["lambda_high"])
            else float(f"{r['lambda_high']:.3g}"),
            "path": " > ".join(f"({x + 0.0:.2f}, {y + 0.0:.2f})" for x, y in xy.round(decimals=6).tolist()),
            "final_x": round(float(xy[-1, 0]), 4) + 0.0, "final_y": round(float(xy[-1, 1]), 4) + 0.0,
            "moves": int((steps > 1e-9).sum()),
            "shift_distance": round(float(steps.sum()), 4),
        })
    return out
