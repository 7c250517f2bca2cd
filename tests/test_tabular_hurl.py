"""Property tests of seed 001's tabular results (Theorem 4.1, Props. 4.2-4.4, Cor. 4.1)."""

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from bilevel_torchrl.tabular import (
    corollary_4_1_bound,
    heuristic_offset_error,
    hurl_decomposition,
    is_improvable,
    policy_evaluation,
    policy_iteration,
    prop_4_1_regret,
    prop_4_2_bounds,
    prop_4_3_bound,
    reshape_mdp,
    reshaped_optimal_advantage,
)

SETTINGS = settings(max_examples=40, deadline=None)


def instance(seed, S=5, A=3):
    gen = torch.Generator().manual_seed(seed)
    e = -torch.log(torch.rand(S, A, S, generator=gen, dtype=torch.float64))
    P = e / e.sum(-1, keepdim=True)
    r = torch.rand(S, A, generator=gen, dtype=torch.float64)
    pi = torch.rand(S, A, generator=gen, dtype=torch.float64)
    return P, r, pi / pi.sum(-1, keepdim=True), gen


def test_reshape_matches_formula_elementwise():
    P, r, _, gen = instance(0)
    h = torch.randn(5, generator=gen, dtype=torch.float64)
    lam, gamma = 0.3, 0.9
    r_t, g_t = reshape_mdp(P, r, h, lam, gamma)
    for s in range(5):
        for a in range(3):
            want = r[s, a] + (1 - lam) * gamma * sum(P[s, a, t] * h[t] for t in range(5))
            assert abs(r_t[s, a] - want) < 1e-14
    assert g_t == lam * gamma
    r1, g1 = reshape_mdp(P, r, h, 1.0, gamma)  # lam = 1: the original MDP
    assert torch.equal(r1, r) and g1 == gamma


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), lam=st.floats(0.0, 1.0), gamma=st.floats(0.0, 0.95),
       scale=st.floats(0.0, 20.0), b=st.floats(-50.0, 50.0))
def test_theorem_4_1_decomposition_and_offset_invariance(seed, lam, gamma, scale, b):
    P, r, pi, gen = instance(seed)
    h = scale * torch.rand(5, generator=gen, dtype=torch.float64)
    dec = hurl_decomposition(P, r, h, lam, gamma, pi)
    assert abs(dec.gap - (dec.regret + dec.bias)) <= 1e-8 * (1 + abs(dec.gap))
    # Independent check of the left side.
    V_star, _ = policy_iteration(P, r, gamma)
    V_pi = policy_evaluation(P, r, pi, gamma)
    assert abs(dec.gap - float((V_star - V_pi).mean())) < 1e-9
    shifted = hurl_decomposition(P, r, h + b, lam, gamma, pi)
    assert abs(shifted.bias - dec.bias) <= 1e-8 * (1 + abs(b) / (1 - gamma))
    assert abs(shifted.regret - dec.regret) <= 1e-8 * (1 + abs(b) / (1 - gamma))


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), lam=st.floats(0.0, 1.0), gamma=st.floats(0.0, 0.95),
       frac=st.floats(0.0, 1.0))
def test_prop_4_2_ranges(seed, lam, gamma, frac):
    P, r, pi, gen = instance(seed)
    h = frac * torch.rand(5, generator=gen, dtype=torch.float64) / (1 - gamma)
    r_max, v_max = prop_4_2_bounds(gamma, lam)
    r_t, g_t = reshape_mdp(P, r, h, lam, gamma)
    assert float(r_t.min()) >= 0 and float(r_t.max()) <= r_max + 1e-12
    Vt = policy_evaluation(P, r_t, pi, g_t)
    assert float(Vt.min()) >= -1e-12 and float(Vt.max()) <= v_max + 1e-9


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), lam=st.floats(0.0, 1.0), gamma=st.floats(0.0, 0.95),
       c=st.floats(0.0, 1.0))
def test_prop_4_4_improvable_heuristics_are_lower_bounds(seed, lam, gamma, c):
    P, r, pi, _ = instance(seed)
    # h = c V^pi with r >= 0 is improvable: (B h)(s, pi) = c V^pi + (1 - c) r^pi >= h.
    h = c * policy_evaluation(P, r, pi, gamma)
    assert is_improvable(P, r, h, gamma)
    r_t, g_t = reshape_mdp(P, r, h, lam, gamma)
    Vt_star, _ = policy_iteration(P, r_t, g_t)
    assert bool((Vt_star >= h - 1e-9).all())


def test_is_improvable_detects_an_overestimate():
    P, r, _, _ = instance(3)
    V_star, _ = policy_iteration(P, r, 0.9)
    assert is_improvable(P, r, V_star, 0.9)
    assert not is_improvable(P, r, V_star + 1.0, 0.9)


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), lam=st.floats(0.0, 1.0), gamma=st.floats(0.0, 0.95),
       noise=st.floats(0.0, 5.0))
def test_corollary_4_1_and_prop_4_3_bound_the_bias(seed, lam, gamma, noise):
    P, r, pi, gen = instance(seed)
    V_star, _ = policy_iteration(P, r, gamma)
    h = V_star + noise * torch.randn(5, generator=gen, dtype=torch.float64)
    dec = hurl_decomposition(P, r, h, lam, gamma, pi)
    eps = heuristic_offset_error(h, V_star)
    assert dec.bias <= corollary_4_1_bound(eps, gamma, lam) + 1e-8
    assert dec.bias <= prop_4_3_bound(P, r, h, lam, gamma, pi) + 1e-8


def test_heuristic_offset_error_is_the_best_constant_shift():
    h = torch.tensor([0.0, 1.0, 5.0], dtype=torch.float64)
    V = torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64)
    eps = heuristic_offset_error(h, V)
    grid = np.linspace(-10, 10, 20001)
    brute = min(np.abs(h.numpy() + b - V.numpy()).max() for b in grid)
    assert abs(eps - brute) < 1e-3


def test_previous_configurations_value_is_no_improvable_heuristic():
    """What the prev_critic heuristic does, exactly: h = V* of the previous configuration's
    MDP, used in the next one. Prop. 4.5's condition fails, h is not improvable, it
    overestimates the new MDP's optimal value, and Prop. 4.4's conclusion V~* >= h fails."""
    from bilevel_torchrl.envs.standins import reacher_grid_mdp

    gamma, lam = 0.9, 0.5
    kernels, r, _, points = reacher_grid_mdp(n=5, bounds=0.25, gamma=gamma)
    near = int(torch.cdist(points, torch.tensor([[0.125, 0.0]], dtype=torch.float64)).argmin())
    corner = int(torch.cdist(points, torch.tensor([[-0.25, -0.25]], dtype=torch.float64)).argmin())
    P = kernels[0]  # the same kernel in every configuration; the target changes the reward
    h, _ = policy_iteration(P, r[near], gamma)          # the previous configuration's value
    V_new, _ = policy_iteration(P, r[corner], gamma)    # the optimum of the new one
    assert bool((h > V_new + 1e-6).any())               # an overestimate of every policy's value
    assert not is_improvable(P, r[corner], h, gamma)
    r_t, g_t = reshape_mdp(P, r[corner], h, lam, gamma)
    Vt_star, _ = policy_iteration(P, r_t, g_t)
    assert bool((Vt_star < h - 1e-6).any())
    # The same h is improvable in its own MDP (it is that MDP's V*), so the failure is the
    # change of configuration, not the heuristic's construction.
    assert is_improvable(P, r[near], h, gamma)


def _by_hand(P, r, h, lam, gamma, pi, discount, d0=None):
    """Prop. 4.1's right side from scratch: r~ by its formula, V~* by value iteration,
    A~* with ``discount``, and the expectation over trajectories as a truncated sum of
    the state distributions d0 (P^pi)^t (no closed-form visitation)."""
    S = P.shape[0]
    d = torch.full((S,), 1.0 / S, dtype=P.dtype) if d0 is None else d0
    r_t = r + (1 - lam) * gamma * (P @ h)
    V = torch.zeros(S, dtype=P.dtype)
    for _ in range(5000):
        V_new = (r_t + lam * gamma * (P @ V)).amax(-1)
        if float((V_new - V).abs().max()) < 1e-14:
            V = V_new
            break
        V = V_new
    adv = r_t + discount * (P @ V) - V[:, None]
    P_pi = torch.einsum("sa,sat->st", pi, P)
    total, weight = 0.0, 1.0
    for _ in range(2000):
        total += weight * float((d[:, None] * pi * adv).sum())
        d, weight = d @ P_pi, weight * gamma
        if weight < 1e-16:
            break
    return -total, adv


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), lam=st.floats(0.0, 1.0), gamma=st.floats(0.0, 0.95),
       scale=st.floats(0.0, 20.0))
def test_prop_4_1_holds_with_lam_gamma_in_the_advantage(seed, lam, gamma, scale):
    P, r, pi, gen = instance(seed)
    h = scale * torch.rand(5, generator=gen, dtype=torch.float64)
    regret = hurl_decomposition(P, r, h, lam, gamma, pi).regret  # eq. (3), from V~*, V~^pi
    got = prop_4_1_regret(P, r, h, lam, gamma, pi)
    assert abs(got - regret) <= 1e-8 * (1 + abs(regret))
    hand, adv_hand = _by_hand(P, r, h, lam, gamma, pi, lam * gamma)
    assert abs(got - hand) <= 1e-7 * (1 + abs(hand))
    adv = reshaped_optimal_advantage(P, r, h, lam, gamma)
    assert torch.allclose(adv, adv_hand, atol=1e-9)
    # The action gap of M~'s optimal policy: <= 0, and 0 at M~'s greedy actions.
    assert float(adv.max()) <= 1e-9
    assert float(adv.amax(-1).abs().max()) <= 1e-9


def test_prop_4_1_as_printed_with_gamma_fails():
    """The seed prints A~* = r~ + gamma E[V~*(s')] - V~*(s); on this instance that form
    misses Regret(h, lam, pi) by far more than rounding, and its 'action gap' is positive."""
    P, r, pi, gen = instance(7)
    h = 5.0 * torch.rand(5, generator=gen, dtype=torch.float64)
    lam, gamma = 0.5, 0.9
    regret = hurl_decomposition(P, r, h, lam, gamma, pi).regret
    printed = prop_4_1_regret(P, r, h, lam, gamma, pi, discount=gamma)
    hand, adv_hand = _by_hand(P, r, h, lam, gamma, pi, gamma)
    assert abs(printed - hand) <= 1e-7 * (1 + abs(hand))  # the function computes the printed form
    assert abs(printed - regret) > 1.0 and regret >= 0
    assert float(reshaped_optimal_advantage(P, r, h, lam, gamma, discount=gamma).max()) > 0.1
    # The gap is (1 - lam) gamma E_{rho^pi} sum_t gamma^t V~*(s_{t+1}) (the two discounts'
    # difference): zero only at lam = 1, where M~ is M.
    assert abs(prop_4_1_regret(P, r, h, 1.0, gamma, pi, discount=gamma)
               - hurl_decomposition(P, r, h, 1.0, gamma, pi).regret) < 1e-8
