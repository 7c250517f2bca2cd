"""The default experiment's change cost matters: on an exact J landscape of Reacher's scale,
the grid oracle's choice at upper.lambda_cost differs from its choice at lambda_cost = 0."""

import csv
import itertools
import math
import os
import re

import pytest
import torch
import yaml

from bilevel_torchrl.config import load_config
from bilevel_torchrl.envs.standins import (
    FINGERTIP_START,
    TabularLane,
    grid_points,
    reacher_episode_lane,
    reacher_grid_mdp,
)
from bilevel_torchrl.experiments.cost_bands import oracle_solution
from bilevel_torchrl.trainer import oracle_grid_size

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def default_config():
    with open(os.path.join(ROOT, "configs", "default.yaml")) as f:
        raw = yaml.safe_load(f)
    raw.pop("defaults"), raw.pop("hydra")
    return load_config(raw)


@pytest.fixture(scope="module")
def setting():
    cfg = default_config()
    up, tr = cfg.upper, cfg.trainer
    n = oracle_grid_size(tr, up)
    points = grid_points(n, up.bounds)
    J = reacher_episode_lane(n, up.bounds, cfg.reacher.max_episode_steps).evaluate_at(points)
    return cfg, points, J


def oracle_path(cfg, points, J, lambda_cost):
    """The grid oracle's path from the reset target (as a list) and its W*, W_fixed there."""
    path, w_star, w_fixed = oracle_solution(cfg, points, J, lambda_cost)
    return list(path), w_star, w_fixed


def brute_force(cfg, points, J, lambda_cost):
    """Every sequence of the 3 x 3 shifts over K steps from the start, stepped by hand
    (add, clip to the box, snap to the nearest point): the returns, the final points and
    the visited grid indices ``[sequences, K + 1]``."""
    up = cfg.upper
    axis = (-up.max_shift, 0.0, up.max_shift)
    moves = torch.tensor([(dx, dy) for dx in axis for dy in axis], dtype=torch.float64)
    seqs = torch.tensor(list(itertools.product(range(9), repeat=up.horizon)))
    xy = torch.tensor(up.start_config, dtype=torch.float64).expand(len(seqs), 2)
    p = torch.cdist(xy, points).argmin(-1)
    xy, visited = points[p], [p]
    total = torch.zeros(len(seqs), dtype=torch.float64)
    for k in range(up.horizon):
        shift = moves[seqs[:, k]]
        p = torch.cdist((xy + shift).clamp(-up.bounds, up.bounds), points).argmin(-1)
        xy = points[p]
        visited.append(p)
        total += up.upper_discount ** k * (J[p] - lambda_cost * shift.norm(dim=-1))
    return total, xy, torch.stack(visited, 1)


def best_path(cfg, points, J, lambda_cost) -> torch.Tensor:
    """The points visited by the best of all 9^K shift sequences ``[K + 1, 2]``."""
    R, _, visited = brute_force(cfg, points, J, lambda_cost)
    return points[visited[int(R.argmax())]]


def test_the_exact_landscape_has_reachers_scale(setting):
    cfg, points, J = setting
    # The fast solver agrees with Algorithm Part I on the same MDP (a smaller grid).
    ref = TabularLane.reacher_grid(n=5, gamma=0.98, start=FINGERTIP_START, iters=20000,
                                     tol=1e-13)
    assert torch.allclose(reacher_episode_lane(5).returns, ref.returns, atol=1e-9)
    # mu0 is a point mass on the reachable cell nearest the fingertip's start.
    _, _, mu0, pts = reacher_grid_mdp(5, start=FINGERTIP_START)
    assert float(mu0.sum()) == 1.0 and pts[int(mu0.argmax())].tolist() == [0.125, 0.0]
    with pytest.raises(ValueError, match="start: must be finite"):
        reacher_grid_mdp(5, start=(float("nan"), 0.0))
    # J spans about 10 over the trainer's grid (the SAC's measured J spans about 13).
    assert 8.0 < float(J.max() - J.min()) < 14.0
    assert cfg.upper.start_config == (-0.2, -0.2) and cfg.upper.objective == "cooperative"


def test_default_lambda_cost_changes_the_oracles_choice(setting):
    cfg, points, J = setting
    lam_c = cfg.upper.lambda_cost
    path, w_star, w_fixed = oracle_path(cfg, points, J, lam_c)
    free, w_free, _ = oracle_path(cfg, points, J, 0.0)
    assert path != free
    # Independently: brute force over all 9^K shift sequences.
    R, final, _ = brute_force(cfg, points, J, lam_c)
    R0, final0, _ = brute_force(cfg, points, J, 0.0)
    assert float(R.max()) == pytest.approx(w_star, abs=1e-9)
    assert float(R0.max()) == pytest.approx(w_free, abs=1e-9)
    # Every sequence that is optimal without the cost is clearly suboptimal with it.
    assert float(R[R0 >= R0.max() - 1e-9].max()) < w_star - 0.5
    # The configurator still wants to move: into the arm's reach (radius 0.21), well above
    # staying put ...
    assert w_star > w_fixed + 10.0 and path[1] != path[0]
    assert float(points[path[-1]].norm()) < 0.21 < float(points[path[0]].norm())
    # ... and then stops: the last outer steps keep the target where it is, whereas without
    # the cost the oracle keeps moving towards the fingertip's start to the last step.
    assert path[-1] == path[-2] and all(a != b for a, b in zip(free, free[1:], strict=False))
    assert torch.allclose(final[R >= R.max() - 1e-9], points[path[-1]].expand(1, 2))


def test_small_costs_do_not_change_the_choice_and_large_ones_stop_it(setting):
    cfg, points, J = setting
    free = oracle_path(cfg, points, J, 0.0)[0]
    # The old default (0.5) and a tenth of the new one choose as if moving were free ...
    assert oracle_path(cfg, points, J, 0.5)[0] == free
    assert oracle_path(cfg, points, J, cfg.upper.lambda_cost / 10)[0] == free
    # ... ten times the new one never moves.
    stay, w_star, w_fixed = oracle_path(cfg, points, J, cfg.upper.lambda_cost * 10)
    assert len(set(stay)) == 1 and w_star == pytest.approx(w_fixed)


def _parse_path(text: str) -> torch.Tensor:
    pts = re.findall(r"\(([-0-9.]+), ([-0-9.]+)\)", text)
    return torch.tensor([[float(x), float(y)] for x, y in pts], dtype=torch.float64)


def test_every_row_of_the_cost_band_table(setting):
    """docs/cost_bands.csv (the table of docs/bilevel.md, configs/default.yaml's comment):
    each row's path is the brute-force optimum inside its band, at both of its edges, and
    just past its upper edge the optimum is the next row's."""
    cfg, points, J = setting
    with open(os.path.join(ROOT, "docs", "cost_bands.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 3 and rows[-1]["lambda_high"] == ""  # the last band has no upper edge
    for r in rows:  # strict CSV: no infinity written, an empty edge is unbounded
        r["lambda_high"] = r["lambda_high"] or "inf"
    assert float(rows[0]["lambda_low"]) == 0.0 and math.isinf(float(rows[-1]["lambda_high"]))
    for a, b in zip(rows, rows[1:], strict=False):
        assert a["lambda_high"] == b["lambda_low"]  # contiguous
        assert a["path"] != b["path"]  # an edge is where the path changes
    for i, r in enumerate(rows):
        lo, hi = float(r["lambda_low"]), float(r["lambda_high"])
        path = _parse_path(r["path"])
        assert path.shape == (cfg.upper.horizon + 1, 2), r
        inside = [lo * 1.01, hi * 0.99, (lo + hi) / 2] if math.isfinite(hi) else [lo * 1.01, lo * 10]
        for lam in inside:
            assert torch.allclose(best_path(cfg, points, J, lam), path, atol=1e-6), (r, lam)
        steps = (path[1:] - path[:-1]).norm(dim=-1)
        assert int(r["moves"]) == int((steps > 1e-9).sum())
        assert float(r["shift_distance"]) == pytest.approx(float(steps.sum()), abs=1e-3)
        assert (float(r["final_x"]), float(r["final_y"])) == pytest.approx(tuple(path[-1].tolist()))
        if math.isfinite(hi):
            nxt = _parse_path(rows[i + 1]["path"])
            assert torch.allclose(best_path(cfg, points, J, hi * 1.01), nxt, atol=1e-6), (r, hi)
    # The default lambda_cost sits inside a band, more than 1.5x above its lower edge and 1.4x
    # below its upper one (docs/cost_bands.csv).
    lam = cfg.upper.lambda_cost
    (band,) = [r for r in rows if float(r["lambda_low"]) < lam < float(r["lambda_high"])]
    assert lam / float(band["lambda_low"]) > 1.5 and float(band["lambda_high"]) / lam > 1.4
    assert int(band["moves"]) == 2
