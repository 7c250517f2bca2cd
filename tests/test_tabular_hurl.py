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
    prop_4_2_bounds,
    prop_4_3_bound,
    reshape_mdp,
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
    from bilevel_torchrl.envs.oracles import reacher_grid_mdp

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
