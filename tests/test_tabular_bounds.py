"""Property tests: the three lemma bounds of seed 000 hold on random instances."""

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from bilevel_torchrl.tabular import (
    bilevel_error_bound,
    estimation_error_bound,
    lower_level_vi,
    max_tv_distance,
    perturb_kernel,
    policy_evaluation,
    policy_iteration,
    propagated_reward_error_bound,
    tv_distance,
    upper_policy_evaluation,
    upper_reward,
)

SETTINGS = settings(max_examples=40, deadline=None)


def dirichlet(gen, shape, conc=1.0):
    e = -torch.log(torch.rand(shape, generator=gen, dtype=torch.float64).clamp_min(1e-300))
    e = e ** (1 / conc)
    return e / e.sum(-1, keepdim=True)


def optimal_returns(P, r, gamma):
    V, _ = policy_iteration(P, r, gamma)
    return V.mean(-1)


def test_tv_distance_is_half_l1():
    p = torch.tensor([[0.5, 0.5, 0.0], [0.2, 0.3, 0.5]], dtype=torch.float64)
    q = torch.tensor([[0.0, 0.5, 0.5], [0.2, 0.3, 0.5]], dtype=torch.float64)
    assert tv_distance(p, q).tolist() == [0.5, 0.0]
    assert max_tv_distance(p, q) == 0.5


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), delta=st.floats(0.0, 1.0),
       gamma=st.floats(0.0, 0.97), S=st.integers(2, 6), A=st.integers(1, 3))
def test_perturbed_kernel_respects_tv_and_lemma_one(seed, delta, gamma, S, A):
    gen = torch.Generator().manual_seed(seed)
    P = dirichlet(gen, (S, A, S), 0.5)
    r = torch.rand(S, A, generator=gen, dtype=torch.float64)  # r in [0, 1]
    P_hat = perturb_kernel(P, delta, gen)
    d = max_tv_distance(P, P_hat)
    assert d <= delta + 1e-12
    bound = estimation_error_bound(gamma, d, r_max=1.0)
    pi = torch.randint(0, A, (S,), generator=gen)
    gap = (policy_evaluation(P, r, pi, gamma) - policy_evaluation(P_hat, r, pi, gamma)).abs()
    assert float(gap.max()) <= bound + 1e-9
    gap_opt = (policy_iteration(P, r, gamma)[0] - policy_iteration(P_hat, r, gamma)[0]).abs()
    assert float(gap_opt.max()) <= bound + 1e-9


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), dg=st.floats(0.0, 0.5), dc=st.floats(0.0, 0.5),
       gamma=st.floats(0.0, 0.95), m=st.integers(2, 5))
def test_propagated_reward_error_bound_eq2(seed, dg, dc, gamma, m):
    S, A, B = 4, 2, 3
    gen = torch.Generator().manual_seed(seed)
    P_c = dirichlet(gen, (m, S, A, S), 0.5)  # ideal configured kernels
    P_hat = perturb_kernel(P_c, dg + dc, gen)  # TV(P_c, P^) <= delta_g + delta_c
    r = torch.rand(S, A, generator=gen, dtype=torch.float64)
    Q = dirichlet(gen, (m, B, m))
    C = torch.rand(m, B, generator=gen, dtype=torch.float64)
    R = upper_reward(Q, optimal_returns(P_c, r, gamma), C)
    R_hat = upper_reward(Q, optimal_returns(P_hat, r, gamma), C)
    # Every deterministic Theta picks one entry per row: the max over (P, b) covers all.
    measured = max_tv_distance(P_c, P_hat)
    bound = propagated_reward_error_bound(gamma, measured, 0.0, 1.0)
    assert float((R - R_hat).abs().max()) <= bound + 1e-9
    assert bound <= propagated_reward_error_bound(gamma, dg, dc, 1.0) + 1e-12


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), dl=st.floats(0.0, 0.4), Delta=st.floats(0.0, 0.5),
       gamma=st.floats(0.0, 0.95), lam=st.floats(0.0, 0.95), m=st.integers(2, 5))
def test_bilevel_error_bound_eq3(seed, dl, Delta, gamma, lam, m):
    S, A, B = 4, 2, 3
    gen = torch.Generator().manual_seed(seed)
    P_c = dirichlet(gen, (m, S, A, S), 0.5)
    P_hat = perturb_kernel(P_c, dl, gen)
    r = torch.rand(S, A, generator=gen, dtype=torch.float64)
    Q = dirichlet(gen, (m, B, m), 0.5)
    Q_hat = perturb_kernel(Q, Delta, gen)
    C = 0.3 * torch.rand(m, B, generator=gen, dtype=torch.float64)
    J, J_hat = optimal_returns(P_c, r, gamma), optimal_returns(P_hat, r, gamma)
    theta = torch.randint(0, B, (m,), generator=gen)
    W = upper_policy_evaluation(Q, J, theta, lam, C)
    W_hat = upper_policy_evaluation(Q_hat, J_hat, theta, lam, C)
    R_max = float(torch.cat([upper_reward(Q, J, C), upper_reward(Q_hat, J_hat, C)]).abs().max())
    bound = bilevel_error_bound(gamma, lam, max_tv_distance(P_c, P_hat), 0.0,
                                max_tv_distance(Q, Q_hat), 1.0, R_max)
    assert float((W - W_hat).abs().max()) <= bound + 1e-9


def test_seed_literal_mu0_inf_form_of_eq3_fails_and_the_l1_form_holds():
    """Two configurations, one shift, lam = 0: the upper error is Delta * span(J).

    Config 0 sends every state to the rewarding state 0, config 1 to the
    unrewarding state 1, so span(J) = gamma / (1 - gamma) = gamma V_max. The
    literal bound 2 Delta ||mu0||_inf V_max = 2 Delta V_max / S is smaller for S = 4.
    """
    S, A, gamma, lam, Delta = 4, 1, 0.9, 0.0, 0.2
    r = torch.zeros(S, A, dtype=torch.float64)
    r[0] = 1.0
    P = torch.zeros(2, S, A, S, dtype=torch.float64)
    P[0, :, :, 0] = 1.0
    P[1, :, :, 1] = 1.0
    J = lower_level_vi(P, r, gamma, 3000, tol=1e-14).returns
    Q = torch.tensor([[[1.0, 0.0]], [[1.0, 0.0]]], dtype=torch.float64)
    Q_hat = torch.tensor([[[1 - Delta, Delta]], [[1 - Delta, Delta]]], dtype=torch.float64)
    theta = torch.zeros(2, dtype=torch.long)
    err = float((upper_policy_evaluation(Q, J, theta, lam)
                 - upper_policy_evaluation(Q_hat, J, theta, lam)).abs().max())
    np.testing.assert_allclose(err, Delta * gamma / (1 - gamma), rtol=1e-9)
    R_max = float(J.abs().max())
    literal = bilevel_error_bound(gamma, lam, 0.0, 0.0, Delta, 1.0, R_max, mu0_norm=1 / S)
    corrected = bilevel_error_bound(gamma, lam, 0.0, 0.0, Delta, 1.0, R_max)
    assert err > literal
    assert err <= corrected
