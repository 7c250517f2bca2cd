"""Bad input gives a ValueError naming the argument, before any computation."""

import math

import pytest
import torch

from bilevel_torchrl.tabular import (
    bilevel_error_bound,
    estimation_error_bound,
    hurl_decomposition,
    lower_level_vi,
    policy_evaluation,
    reshape_mdp,
    tv_distance,
    upper_level_vi,
)


def good():
    g = torch.Generator().manual_seed(0)
    P = torch.rand(2, 3, 2, 3, generator=g, dtype=torch.float64)
    P = P / P.sum(-1, keepdim=True)
    r = torch.rand(3, 2, generator=g, dtype=torch.float64)
    Q = torch.rand(2, 2, 2, generator=g, dtype=torch.float64)
    Q = Q / Q.sum(-1, keepdim=True)
    return P, r, Q


def test_rows_not_summing_to_one():
    P, r, _ = good()
    P = P.clone()
    P[0, 1, 1, 0] += 0.3
    with pytest.raises(ValueError, match=r"kernels: rows must sum to 1.*\(0, 1, 1\)"):
        lower_level_vi(P, r, 0.9, 10)


def test_negative_entries():
    P, r, _ = good()
    P = P.clone()
    P[1, 0, 0] = torch.tensor([1.5, -0.5, 0.0], dtype=torch.float64)
    with pytest.raises(ValueError, match="kernels: entries must be >= 0, found -0.5"):
        lower_level_vi(P, r, 0.9, 10)


@pytest.mark.parametrize("gamma", [1.0, -0.1, 1.5, math.nan, "0.9", True])
def test_gamma_outside_unit_interval(gamma):
    P, r, _ = good()
    with pytest.raises(ValueError, match="gamma"):
        lower_level_vi(P, r, gamma, 10)
    with pytest.raises(ValueError, match="gamma"):
        policy_evaluation(P[0], r, torch.zeros(3, dtype=torch.long), gamma)


@pytest.mark.parametrize("lam", [1.0, -0.01, math.inf])
def test_upper_lam_outside_unit_interval(lam):
    _, _, Q = good()
    with pytest.raises(ValueError, match="lam: must"):
        upper_level_vi(Q, torch.zeros(2), lam, 10)


def test_hurl_lam_outside_closed_interval():
    P, r, _ = good()
    with pytest.raises(ValueError, match="lam: must be in \\[0, 1\\], got 1.2"):
        reshape_mdp(P[0], r, torch.zeros(3), 1.2, 0.9)


def test_mismatched_shapes():
    P, r, Q = good()
    with pytest.raises(ValueError, match="r: expected shape"):
        lower_level_vi(P, r[:2], 0.9, 10)
    with pytest.raises(ValueError, match="returns: expected shape"):
        upper_level_vi(Q, torch.zeros(3), 0.5, 10)
    with pytest.raises(ValueError, match="kernels: first and last state dimensions differ"):
        lower_level_vi(P[..., :2], r, 0.9, 10)
    with pytest.raises(ValueError, match="mu0"):
        lower_level_vi(P, r, 0.9, 10, mu0=torch.ones(4) / 4)
    with pytest.raises(ValueError, match="policy"):
        policy_evaluation(P[0], r, torch.zeros(4, dtype=torch.long), 0.9)
    with pytest.raises(ValueError, match="policy: actions must be in"):
        policy_evaluation(P[0], r, torch.full((3,), 2, dtype=torch.long), 0.9)
    with pytest.raises(ValueError, match="q: shape"):
        tv_distance(P[0, 0], P[0, :, 0])
    with pytest.raises(ValueError, match="Q: index form"):
        upper_level_vi(torch.zeros(2, dtype=torch.long), torch.zeros(2), 0.5, 10)
    with pytest.raises(ValueError, match="Q: indices must be in"):
        upper_level_vi(torch.full((2, 2), 5), torch.zeros(2), 0.5, 10)


def test_nan_and_inf():
    P, r, Q = good()
    r = r.clone()
    r[0, 0] = math.nan
    with pytest.raises(ValueError, match="r: must be finite, found nan"):
        lower_level_vi(P, r, 0.9, 10)
    J = torch.tensor([0.0, math.inf])
    with pytest.raises(ValueError, match="returns: must be finite, found inf"):
        upper_level_vi(Q, J, 0.5, 10)
    P2 = P.clone()
    P2[0, 0, 0, 0] = math.nan
    with pytest.raises(ValueError, match="kernels: must be finite"):
        lower_level_vi(P2, good()[1], 0.9, 10)
    with pytest.raises(ValueError, match="h: must be finite"):
        hurl_decomposition(P[0], good()[1], torch.tensor([0.0, math.nan, 0.0]), 0.5, 0.9,
                           torch.zeros(3, dtype=torch.long))


def test_iteration_counts_and_bounds_arguments():
    P, r, _ = good()
    with pytest.raises(ValueError, match="iters: must be >= 0, got -1"):
        lower_level_vi(P, r, 0.9, -1)
    with pytest.raises(ValueError, match="iters: must be an int"):
        lower_level_vi(P, r, 0.9, 2.5)
    with pytest.raises(ValueError, match="tol"):
        lower_level_vi(P, r, 0.9, 10, tol=-1.0)
    with pytest.raises(ValueError, match="delta_g"):
        estimation_error_bound(0.9, -0.1, 1.0)
    with pytest.raises(ValueError, match="Delta"):
        bilevel_error_bound(0.9, 0.5, 0.1, 0.0, math.nan, 1.0, 1.0)
