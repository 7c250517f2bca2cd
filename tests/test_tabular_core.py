"""Bi-level value iteration against independent NumPy computations and brute force."""

import itertools
from collections import deque

import numpy as np
import pytest
import torch

from bilevel_torchrl.tabular import (
    BilevelMDP,
    bilevel_value_iteration,
    configurable_gridworld,
    lower_level_vi,
    policy_evaluation,
    policy_iteration,
    random_bilevel_mdp,
    state_visitation,
    upper_level_vi,
    upper_policy_evaluation,
    upper_reward,
)


def random_mdp(seed, S=4, A=3, m=None):
    rng = np.random.default_rng(seed)
    shape = (S, A) if m is None else (m, S, A)
    P = rng.dirichlet(np.ones(S), size=shape)
    r = rng.uniform(0, 1, size=(S, A))
    return P, r


def np_eval(P, r, pi, gamma):
    """Independent closed form with NumPy, deterministic pi [S]."""
    S = P.shape[0]
    P_pi = P[np.arange(S), pi]
    r_pi = r[np.arange(S), pi]
    return np.linalg.solve(np.eye(S) - gamma * P_pi, r_pi)


# ---------------------------------------------------------------- policy evaluation
@pytest.mark.parametrize("seed", range(5))
def test_closed_form_matches_iterative_evaluation(seed):
    P, r = random_mdp(seed)
    gamma = 0.9
    rng = np.random.default_rng(100 + seed)
    pi = rng.dirichlet(np.ones(3), size=4)  # stochastic [S, A]
    V = np.zeros(4)
    P_pi = np.einsum("sa,sat->st", pi, P)
    r_pi = (pi * r).sum(1)
    for _ in range(2000):
        V = r_pi + gamma * P_pi @ V
    got = policy_evaluation(torch.tensor(P), torch.tensor(r), torch.tensor(pi), gamma)
    assert got.dtype == torch.float64
    np.testing.assert_allclose(got.numpy(), V, atol=1e-10)


def test_policy_evaluation_batched_and_deterministic():
    P, r = random_mdp(0, m=5)
    pis = np.random.default_rng(1).integers(0, 3, size=(5, 4))
    got = policy_evaluation(torch.tensor(P), torch.tensor(r), torch.tensor(pis), 0.8)
    want = np.stack([np_eval(P[i], r, pis[i], 0.8) for i in range(5)])
    np.testing.assert_allclose(got.numpy(), want, atol=1e-12)


def test_state_visitation_sums_to_one_and_matches_rollout_sum():
    P, r = random_mdp(3)
    pi = np.array([0, 1, 2, 0])
    d = state_visitation(torch.tensor(P), torch.tensor(pi), 0.7).numpy()
    P_pi = P[np.arange(4), pi]
    x, acc = np.full(4, 0.25), np.zeros(4)
    for t in range(400):
        acc += 0.3 * 0.7**t * x
        x = x @ P_pi
    np.testing.assert_allclose(d, acc, atol=1e-12)
    assert abs(d.sum() - 1) < 1e-12


# ------------------------------------------------------------------------ lower VI
@pytest.mark.parametrize("seed", range(6))
def test_lower_vi_matches_brute_force_over_deterministic_policies(seed):
    m, S, A, gamma = 3, 4, 3, 0.85
    P, r = random_mdp(seed, S, A, m)
    best = np.full((m, S), -np.inf)
    for i in range(m):
        for pi in itertools.product(range(A), repeat=S):
            best[i] = np.maximum(best[i], np_eval(P[i], r, np.array(pi), gamma))
    res = lower_level_vi(torch.tensor(P), torch.tensor(r), gamma, iters=5000, tol=1e-13)
    np.testing.assert_allclose(res.values.numpy(), best, atol=1e-10)
    np.testing.assert_allclose(res.returns.numpy(), best.mean(1), atol=1e-10)
    assert bool(res.converged.all())
    # The greedy policy attains the optimum.
    for i in range(m):
        np.testing.assert_allclose(np_eval(P[i], r, res.policies[i].numpy(), gamma), best[i],
                                   atol=1e-8)


def test_lower_vi_fixed_iterations_equals_reference_sweeps():
    P, r = random_mdp(7, m=4)
    gamma, H = 0.9, 17
    V = np.zeros((4, 4))
    for _ in range(H):
        V = (r + gamma * np.einsum("msat,mt->msa", P, V)).max(-1)
    res = lower_level_vi(torch.tensor(P), torch.tensor(r), gamma, iters=H)
    np.testing.assert_allclose(res.values.numpy(), V, atol=1e-12)
    assert res.iterations.tolist() == [H] * 4
    assert res.converged is None


def test_lower_vi_blocks_give_the_same_answer():
    mdp = random_bilevel_mdp(m=10, S=5, A=2, seed=3)
    a = lower_level_vi(mdp.kernels, mdp.r, 0.9, 50, chunk_size=1)
    b = lower_level_vi(mdp.kernels, mdp.r, 0.9, 50, chunk_size=3)
    c = lower_level_vi(mdp.kernels, mdp.r, 0.9, 50)
    for x in (b, c):
        torch.testing.assert_close(a.values, x.values, rtol=0, atol=1e-13)
        assert torch.equal(a.policies, x.policies)


def test_lower_vi_per_config_reward_mu0_and_v0():
    P, _ = random_mdp(2, m=2)
    rng = np.random.default_rng(5)
    r = rng.uniform(size=(2, 4, 3))
    mu0 = np.array([0.7, 0.1, 0.1, 0.1])
    res = lower_level_vi(torch.tensor(P), torch.tensor(r), 0.5, 3000, mu0=torch.tensor(mu0),
                         V0=torch.ones(4, dtype=torch.float64), tol=1e-14)
    V_pi, _ = policy_iteration(torch.tensor(P), torch.tensor(r), 0.5)
    torch.testing.assert_close(res.values, V_pi, atol=1e-11, rtol=0)
    np.testing.assert_allclose(res.returns.numpy(), V_pi.numpy() @ mu0, atol=1e-11)


def test_unbatched_kernel_gives_unbatched_outputs():
    P, r = random_mdp(1)
    res = lower_level_vi(torch.tensor(P), torch.tensor(r), 0.9, 10)
    assert res.values.shape == (4,) and res.policies.shape == (4,) and res.returns.ndim == 0


# ------------------------------------------------------------------------ upper VI
def np_upper_eval(Q, J, C, theta, lam):
    m = Q.shape[0]
    Qt = Q[np.arange(m), theta]
    Rt = Qt @ J - C[np.arange(m), theta]
    return np.linalg.solve(np.eye(m) - lam * Qt, Rt)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("with_cost", [False, True])
def test_upper_vi_matches_brute_force_over_configuration_policies(seed, with_cost):
    rng = np.random.default_rng(seed)
    m, B, lam = 4, 3, 0.8
    Q = rng.dirichlet(np.ones(m), size=(m, B))
    J = rng.normal(size=m)
    C = rng.uniform(0, 0.5, size=(m, B)) if with_cost else np.zeros((m, B))
    best = np.full(m, -np.inf)
    for theta in itertools.product(range(B), repeat=m):
        best = np.maximum(best, np_upper_eval(Q, J, C, np.array(theta), lam))
    res = upper_level_vi(torch.tensor(Q), torch.tensor(J), lam, 10000,
                         cost=torch.tensor(C) if with_cost else None, tol=1e-13)
    np.testing.assert_allclose(res.values.numpy(), best, atol=1e-10)
    assert res.converged
    W_theta = upper_policy_evaluation(torch.tensor(Q), torch.tensor(J), res.policy, lam,
                                      cost=torch.tensor(C))
    np.testing.assert_allclose(W_theta.numpy(), best, atol=1e-8)


def test_upper_reward_is_equation_one():
    rng = np.random.default_rng(0)
    Q = rng.dirichlet(np.ones(3), size=(3, 2))
    J, C = rng.normal(size=3), rng.uniform(size=(3, 2))
    R = upper_reward(torch.tensor(Q), torch.tensor(J), torch.tensor(C)).numpy()
    for p in range(3):
        for b in range(2):
            assert abs(R[p, b] - (sum(Q[p, b, q] * J[q] for q in range(3)) - C[p, b])) < 1e-12


def test_index_form_q_equals_dense_one_hot():
    rng = np.random.default_rng(4)
    nxt = torch.tensor(rng.integers(0, 6, size=(6, 3)))
    J = torch.tensor(rng.normal(size=6))
    C = torch.tensor(rng.uniform(size=(6, 3)))
    dense = torch.nn.functional.one_hot(nxt, 6).double()
    a = upper_level_vi(nxt, J, 0.9, 3000, cost=C, tol=1e-13)
    b = upper_level_vi(dense, J, 0.9, 3000, cost=C, tol=1e-13)
    torch.testing.assert_close(a.values, b.values, atol=1e-10, rtol=0)
    assert torch.equal(a.policy, b.policy)
    torch.testing.assert_close(upper_policy_evaluation(nxt, J, a.policy, 0.9, C),
                               upper_policy_evaluation(dense, J, a.policy, 0.9, C))


# -------------------------------------------------------------------------- examples
def bfs_distances(size, walls, goal):
    free = {(i, j) for i in range(size) for j in range(size)} - set(walls)
    dist = {goal: 0}
    q = deque([goal])
    while q:
        c = q.popleft()
        for d in [(-1, 0), (1, 0), (0, -1), (0, 1)]:
            n = (c[0] + d[0], c[1] + d[1])
            if n in free and n not in dist:
                dist[n] = dist[c] + 1
                q.append(n)
    return dist


def test_gridworld_returns_match_shortest_paths_without_slip():
    gamma = 0.9
    mdp = configurable_gridworld(size=4, slip=0.0, gamma=gamma, walls=[(1, 1), (2, 1)])
    res = bilevel_value_iteration(mdp, tol=1e-13)
    cells = mdp.info["cells"]
    for g, goal in enumerate(cells):
        dist = bfs_distances(4, mdp.info["walls"], goal)
        # Being at the goal pays 1 per step forever: V(s) = gamma^d / (1 - gamma).
        want = np.mean([gamma ** dist[c] / (1 - gamma) for c in cells])
        assert abs(res.lower.returns[g].item() - want) < 1e-9


def test_gridworld_configurator_prefers_high_return_goals():
    mdp = configurable_gridworld(cost_per_move=0.0, lam=0.9)
    res = bilevel_value_iteration(mdp)
    J = res.lower.returns
    # With free moves and lam > 0 every goal ends up where J is maximal: the
    # greedy path from each configuration reaches an argmax of J.
    nxt = mdp.Q
    for start in range(mdp.num_configs):
        p = start
        for _ in range(2 * mdp.info["size"]):
            p = int(nxt[p, res.upper.policy[p]])
        assert J[p] >= J.max() - 1e-9


def test_random_bilevel_mdp_is_seeded():
    a, b = random_bilevel_mdp(seed=11), random_bilevel_mdp(seed=11)
    c = random_bilevel_mdp(seed=12)
    assert torch.equal(a.kernels, b.kernels) and torch.equal(a.Q, b.Q)
    assert not torch.equal(a.kernels, c.kernels)


def test_bilevel_mdp_container_validates_everything():
    mdp = random_bilevel_mdp(m=3, S=3, A=2, B=2)
    with pytest.raises(ValueError, match="lam"):
        BilevelMDP(mdp.kernels, mdp.r, 0.9, mdp.Q, lam=1.0)
    with pytest.raises(ValueError, match="Q"):
        BilevelMDP(mdp.kernels, mdp.r, 0.9, mdp.Q[:2], lam=0.5)
    with pytest.raises(ValueError, match="cost"):
        BilevelMDP(mdp.kernels, mdp.r, 0.9, mdp.Q, lam=0.5, cost=torch.zeros(3, 5))
