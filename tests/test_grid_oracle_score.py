"""The grid oracle's W* and W_fixed against brute force, and the normalized score S."""

import itertools
import math

import pytest
import torch

from bilevel_torchrl.envs.standins import AnalyticLane, grid_points
from bilevel_torchrl.outer import FixedConfigurator, GridOracle, normalized_score, shift_grid

N, BOUNDS, MAX_SHIFT, K, LAM, COST = 4, 0.25, 0.2, 3, 0.9, 0.3


def oracle(J, objective="cooperative", lambda_cost=COST, max_shift=MAX_SHIFT, n=N, shifts=3):
    g = GridOracle(grid_points(n, BOUNDS), shift_grid(max_shift, shifts), max_shift,
                               BOUNDS, lambda_cost, LAM, K, objective)
    g.refresh(J)
    return g


def brute_returns(J, objective="cooperative", lambda_cost=COST, max_shift=MAX_SHIFT, n=N):
    """Every B^K shift sequence from every grid point, stepped by hand: clip the shift, add,
    clip to the box, snap to the nearest point; R_k = +/-J(next) - lambda_cost ||shift||.
    Returns the sequences and their discounted returns ``[m, B^K]``."""
    axis = [-BOUNDS + 2 * BOUNDS * i / (n - 1) for i in range(n)]
    pts = [(x, y) for x in axis for y in axis]  # x-major, as grid_points
    moves = [(dx, dy) for dx in (-max_shift, 0.0, max_shift) for dy in (-max_shift, 0.0, max_shift)]
    sign = 1.0 if objective == "cooperative" else -1.0
    def step(p, b):  # by hand: clip to the box, snap to the nearest point (lowest on ties)
        x = min(max(pts[p][0] + moves[b][0], -BOUNDS), BOUNDS)
        y = min(max(pts[p][1] + moves[b][1], -BOUNDS), BOUNDS)
        return min(range(len(pts)), key=lambda i: (pts[i][0] - x) ** 2 + (pts[i][1] - y) ** 2)

    nxt = [[step(p, b) for b in range(len(moves))] for p in range(len(pts))]
    seqs = list(itertools.product(range(len(moves)), repeat=K))
    out = torch.empty(len(pts), len(seqs), dtype=torch.float64)
    for p0 in range(len(pts)):
        for j, seq in enumerate(seqs):
            p, total = p0, 0.0
            for k, b in enumerate(seq):
                p = nxt[p][b]
                total += LAM ** k * (sign * float(J[p]) - lambda_cost * math.hypot(*moves[b]))
            out[p0, j] = total
    return seqs, moves, out


@pytest.fixture(scope="module")
def landscape():
    return torch.randn(N * N, generator=torch.Generator().manual_seed(3), dtype=torch.float64)


@pytest.mark.parametrize("objective", ["cooperative", "adversarial"])
def test_w_star_and_w_fixed_match_brute_force(landscape, objective):
    g = oracle(landscape, objective)
    seqs, moves, R = brute_returns(landscape, objective)
    zero = seqs.index((moves.index((0.0, 0.0)),) * K)
    assert torch.allclose(g.W_star, R.max(-1).values, atol=1e-12)
    assert torch.allclose(g.W_fixed, R[:, zero], atol=1e-12)
    # Never moving from p: K rewards of +/-J(p) at no cost.
    sign = 1.0 if objective == "cooperative" else -1.0
    assert torch.allclose(g.W_fixed, sign * landscape * sum(LAM ** k for k in range(K)))
    assert bool((g.W_star >= g.W_fixed - 1e-12).all())  # the zero shift is one of the oracle's
    # At the reset configuration: the snapped start ("fixed"), the grid mean ("uniform").
    p = 5
    near = g.points[p] + torch.tensor([0.03, -0.02], dtype=torch.float64)
    assert g.values_at_reset("fixed", near.tolist()) == pytest.approx(
        (float(R[p].max()), float(R[p, zero])), abs=1e-12)
    assert g.values_at_reset("uniform") == pytest.approx(
        (float(R.max(-1).values.mean()), float(R[:, zero].mean())), abs=1e-12)


def test_values_at_reset_errors():
    g = GridOracle(grid_points(3, BOUNDS), shift_grid(0.2), 0.2, BOUNDS, 0.1, 0.9, 2)
    with pytest.raises(RuntimeError, match="refresh"):
        g.values_at_reset("uniform")
    g.refresh(torch.zeros(9))
    with pytest.raises(ValueError, match="start_config: needed"):
        g.values_at_reset("fixed")
    with pytest.raises(ValueError, match="reset_mode: .* got 'corner'"):
        g.values_at_reset("corner")


def test_normalized_score_values_and_degenerate_gap():
    assert normalized_score(-30.0, -30.0, -20.0) == 0.0      # the fixed configuration
    assert normalized_score(-20.0, -30.0, -20.0) == 1.0      # the oracle
    assert normalized_score(-21.75, -30.0, -20.0) == pytest.approx(0.825)
    assert normalized_score(-35.0, -30.0, -20.0) == pytest.approx(-0.5)  # worse than staying
    assert normalized_score(torch.tensor(-25.0), -30.0, -20.0) == pytest.approx(0.5)
    # No gap: staying put is optimal on the grid, S is undefined.
    assert math.isnan(normalized_score(-5.0, -10.0, -10.0))
    assert math.isnan(normalized_score(-5.0, -10.0, -10.0 + 1e-12))
    assert math.isnan(normalized_score(-5.0, -10.0, -11.0))  # a shift set without 0
    for args, name in (((math.nan, 0.0, 1.0), "R"), ((0.0, math.inf, 1.0), "W_fixed"),
                       ((0.0, 0.0, "1"), "W_star")):
        with pytest.raises(ValueError, match=f"normalized_score.{name}: must be"):
            normalized_score(*args)


@pytest.mark.parametrize("objective", ["cooperative", "adversarial"])
@pytest.mark.parametrize("c", [-50.0, 7.5, 1000.0])
def test_normalized_score_is_invariant_to_a_constant_added_to_J(landscape, objective, c):
    seqs, moves, R = brute_returns(landscape, objective)
    seqs_c, _, R_c = brute_returns(landscape + c, objective)
    g, g_c = oracle(landscape, objective), oracle(landscape + c, objective)
    start = g.points[9].tolist()
    w, wf = g.values_at_reset("fixed", start)
    w_c, wf_c = g_c.values_at_reset("fixed", start)
    for j in (0, 100, len(seqs) // 2, len(seqs) - 1):  # some configurators' shift sequences
        s, s_c = normalized_score(float(R[9, j]), wf, w), normalized_score(float(R_c[9, j]), wf_c, w_c)
        assert s == pytest.approx(s_c, abs=1e-9)
        # ... while the ratio of returns that the docs used to quote moves with c.
        assert float(R[9, j]) / w != pytest.approx(float(R_c[9, j]) / w_c, abs=1e-3)


def test_trainer_reference_w_star_is_values_at_reset():
    """The trainer's outer/oracle_W_star equals values_at_reset's W*, fixed and uniform."""
    from bilevel_torchrl.lower import PerLane
    from bilevel_torchrl.trainer import NestedTrainer, TrainerConfig
    from bilevel_torchrl.upper import UpperConfig

    for mode in ("fixed", "uniform"):
        up = UpperConfig(max_shift=0.125, horizon=3, lambda_cost=0.2, reset_mode=mode,
                                start_config=(-0.25, -0.125), phase_frames=0)
        lanes = PerLane([AnalyticLane(bounds=up.bounds, seed=i) for i in range(2)])
        tr = NestedTrainer(TrainerConfig(lanes=2, progress=False, tensorboard=False), up, lanes,
                           FixedConfigurator())
        ref = tr.reference()
        w_star, w_fixed = tr.oracle.values_at_reset(up.reset_mode, up.start_config)
        assert ref["oracle_W_star"] == w_star
        assert w_star >= w_fixed


@pytest.mark.parametrize("n, max_shift, moves", [(5, 0.05, False), (5, 0.06, False), (5, 0.07, True),
                                                  (5, 0.125, True), (11, 0.05, True)])
def test_moves_tells_whether_a_shift_can_leave_its_grid_point(n, max_shift, moves):
    # Spacing 2 * 0.25 / (n - 1); a shift leaves its point iff max_shift > spacing / 2.
    g = GridOracle(grid_points(n, BOUNDS), shift_grid(max_shift), max_shift, BOUNDS,
                               0.0, LAM, 2)
    assert g.moves() is moves
    assert (max_shift > BOUNDS / (n - 1)) is moves
    J = torch.randn(n * n, generator=torch.Generator().manual_seed(n), dtype=torch.float64)
    g.refresh(J)
    if moves:  # with no cost, some point of a random landscape gains by moving
        assert bool((g.W_star > g.W_fixed + 1e-9).any())
    else:  # every shift snaps back: the oracle is the fixed configuration
        assert torch.equal(g.W_star, g.W_fixed)
