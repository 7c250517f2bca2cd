"""Tabular heuristic-guided RL (HuRL, seed 001).

The reshaped MDP M~ of a heuristic h: S -> R and a mixing coefficient lam in [0, 1]:
    r~(s, a) = r(s, a) + (1 - lam) gamma E_{s'|s,a}[h(s')],   discount gamma~ = lam gamma.
Tilde quantities (V~^pi, V~*) are values in M~; plain ones are values in M.
d^pi is the discounted state(-action) visitation of pi in M from d0.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ._checks import (
    as_float_tensor,
    check_discount,
    check_kernel,
    check_simplex,
    check_unit_interval,
)
from .mdp import _policy_matrix, policy_evaluation, policy_iteration, state_visitation


def _inputs(P, r, h, gamma, lam):
    P = check_kernel(P, "P")
    S, A = P.shape[-3], P.shape[-2]
    r = as_float_tensor(r, "r", P.dtype, P.device)
    if r.shape[-2:] != (S, A):
        raise ValueError(f"r: expected shape [..., {S}, {A}], got {list(r.shape)}")
    h = as_float_tensor(h, "h", P.dtype, P.device)
    if h.shape[-1:] != (S,):
        raise ValueError(f"h: expected shape [..., {S}], got {list(h.shape)}")
    return P, r, h, check_discount(gamma, "gamma"), check_unit_interval(lam, "lam")



def _one_mdp_inputs(P, r, h, gamma, lam, d0, policy):
    """The checked inputs of one MDP (a single kernel), its start distribution and ``policy``
    as an ``[S, A]`` matrix."""
    P, r, h, gamma, lam = _inputs(P, r, h, gamma, lam)
    if P.ndim != 3:
        raise ValueError(f"P: expected a single kernel [S, A, S], got {list(P.shape)}")
    S, A = P.shape[0], P.shape[1]
    d0 = _d0(d0, S, P.dtype, P.device)
    return P, r, h, gamma, lam, d0, _policy_matrix(policy, S, A, "policy", P.dtype, P.device)

def reshape_mdp(P, r, h, lam, gamma) -> tuple[Tensor, float]:
    """HuRL's reshaped MDP (seed 001, eq. (1)).

    Returns:
        ``(r_tilde, gamma_tilde)`` with r~ = r + (1 - lam) gamma P h and gamma~ = lam gamma.
    """
    P, r, h, gamma, lam = _inputs(P, r, h, gamma, lam)
    Ph = torch.einsum("...sat,...t->...sa", P, h)
    return r + (1.0 - lam) * gamma * Ph, lam * gamma


def _d0(d0, S, dtype, device):
    if d0 is None:
        return torch.full((S,), 1.0 / S, dtype=dtype, device=device)
    d0 = as_float_tensor(d0, "d0", dtype, device)
    check_simplex(d0, "d0")
    return d0


@dataclass
class HuRLDecomposition:
    """Both sides of Theorem 4.1: ``gap == regret + bias``.

    Attributes:
        gap: V*(d0) - V^pi(d0).
        regret: lam (V~*(d0) - V~^pi(d0)) + (1 - lam)/(1 - gamma) (V~*(d^pi) - V~^pi(d^pi)), eq. (3).
        bias: (V*(d0) - V~*(d0)) + gamma (1 - lam)/(1 - gamma) E_{d^pi} E_{s'|s,a}[h(s') - V~*(s')], eq. (4).
        V_star, V_pi, Vt_star, Vt_pi: the value vectors ``[S]`` used.
        d_pi: the discounted state visitation of pi in M, ``[S]``.
    """

    gap: float
    regret: float
    bias: float
    V_star: Tensor
    V_pi: Tensor
    Vt_star: Tensor
    Vt_pi: Tensor
    d_pi: Tensor


def hurl_decomposition(P, r, h, lam, gamma, policy, d0=None) -> HuRLDecomposition:
    """Regret and bias of a policy in the reshaped MDP (Theorem 4.1), computed exactly.

    Optimal values come from policy iteration (exact), policy values from the
    closed form. ``policy`` is ``[S]`` (long) or ``[S, A]``.
    """
    P, r, h, gamma, lam, d0, pi = _one_mdp_inputs(P, r, h, gamma, lam, d0, policy)
    r_t, gamma_t = reshape_mdp(P, r, h, lam, gamma)
    V_star, _ = policy_iteration(P, r, gamma)
    V_pi = policy_evaluation(P, r, pi, gamma)
    Vt_star, _ = policy_iteration(P, r_t, gamma_t)
    Vt_pi = policy_evaluation(P, r_t, pi, gamma_t)
    d_pi = state_visitation(P, pi, gamma, d0)
    d_sa = d_pi.unsqueeze(-1) * pi
    regret = lam * (d0 @ (Vt_star - Vt_pi)) + (1 - lam) / (1 - gamma) * (d_pi @ (Vt_star - Vt_pi))
    next_gap = torch.einsum("sat,t->sa", P, h - Vt_star)
    bias = d0 @ (V_star - Vt_star) + gamma * (1 - lam) / (1 - gamma) * (d_sa * next_gap).sum()
    return HuRLDecomposition(
        gap=float(d0 @ (V_star - V_pi)),
        regret=float(regret),
        bias=float(bias),
        V_star=V_star,
        V_pi=V_pi,
        Vt_star=Vt_star,
        Vt_pi=Vt_pi,
        d_pi=d_pi,
    )


def reshaped_optimal_advantage(P, r, h, lam, gamma, discount=None) -> Tensor:
    """The action gap of M~'s optimal policy, ``[S, A]``:
    A~*(s, a) = r~(s, a) + discount E_{s'|s,a}[V~*(s')] - V~*(s).

    ``discount`` defaults to M~'s own discount lam gamma: then A~* <= 0, with equality at
    M~'s greedy actions, and Prop. 4.1 holds (see :func:`prop_4_1_regret`). Seed 001 prints
    gamma here (``discount=gamma``), a different quantity for lam < 1: it is not <= 0 in
    general, and Prop. 4.1 fails with it (docs/theory.md, "An erratum").
    """
    P, r, h, gamma, lam = _inputs(P, r, h, gamma, lam)
    if P.ndim != 3:
        raise ValueError(f"P: expected a single kernel [S, A, S], got {list(P.shape)}")
    discount = lam * gamma if discount is None else check_unit_interval(discount, "discount")
    r_t, gamma_t = reshape_mdp(P, r, h, lam, gamma)
    Vt_star, _ = policy_iteration(P, r_t, gamma_t)
    return r_t + discount * torch.einsum("sat,t->sa", P, Vt_star) - Vt_star.unsqueeze(-1)


def prop_4_1_regret(P, r, h, lam, gamma, policy, d0=None, discount=None) -> float:
    """Prop. 4.1's right side: -E_{rho^pi(d0)}[ sum_t gamma^t A~*(s_t, a_t) ], exactly.

    With ``d^pi`` the discounted state visitation of pi in M, the expectation is
    ``sum_{s,a} d^pi(s) pi(a|s) A~*(s, a) / (1 - gamma)``. ``discount`` is the one inside
    A~* (:func:`reshaped_optimal_advantage`): the default lam gamma gives Regret(h, lam, pi)
    of eq. (3) (Lemma B.6 with V = V~*, whose backup uses M~'s discount); the seed's printed
    gamma does not.
    """
    P, r, h, gamma, lam, d0, pi = _one_mdp_inputs(P, r, h, gamma, lam, d0, policy)
    adv = reshaped_optimal_advantage(P, r, h, lam, gamma, discount)
    d_pi = state_visitation(P, pi, gamma, d0)
    return float(-(d_pi.unsqueeze(-1) * pi * adv).sum() / (1 - gamma))


def prop_4_2_bounds(gamma, lam) -> tuple[float, float]:
    """Prop. 4.2: with r in [0, 1] and h in [0, 1/(1 - gamma)],
    r~ lies in [0, 1 + (1 - lam) gamma / (1 - gamma)] and V~^pi in [0, 1/(1 - gamma)].

    Returns ``(r_tilde_max, V_tilde_max)``.
    """
    gamma = check_discount(gamma, "gamma")
    lam = check_unit_interval(lam, "lam")
    return 1.0 + (1.0 - lam) * gamma / (1.0 - gamma), 1.0 / (1.0 - gamma)


def is_improvable(P, r, h, gamma, atol: float = 1e-10) -> bool:
    """h is improvable w.r.t. M when max_a (B h)(s, a) >= h(s) for every s (Prop. 4.4)."""
    P, r, h, gamma, _ = _inputs(P, r, h, gamma, 1.0)
    Bh = r + gamma * torch.einsum("...sat,...t->...sa", P, h)
    return bool((Bh.amax(-1) >= h - atol).all())


def heuristic_offset_error(h, V_star) -> float:
    """epsilon = inf_b ||h + b - V*||_inf = (max(V* - h) - min(V* - h)) / 2 (Cor. 4.1)."""
    h = as_float_tensor(h, "h")
    V_star = as_float_tensor(V_star, "V_star", h.dtype, h.device)
    if h.shape != V_star.shape:
        raise ValueError(f"V_star: shape {list(V_star.shape)} differs from h's {list(h.shape)}")
    d = V_star - h
    return float((d.max() - d.min()) / 2)


def corollary_4_1_bound(eps, gamma, lam) -> float:
    """Cor. 4.1: Bias(h, lam, pi) <= (1 - lam gamma)^2 / (1 - gamma)^2 * epsilon."""
    gamma = check_discount(gamma, "gamma")
    lam = check_unit_interval(lam, "lam")
    eps = float(eps)
    if eps < 0:
        raise ValueError(f"eps: must be >= 0, got {eps}")
    return (1 - lam * gamma) ** 2 / (1 - gamma) ** 2 * eps


def discounted_future_sum(P, policy, g, eta, d0=None) -> float:
    """C(pi, g, eta) = E_{rho^pi(d0)} [ sum_{t>=1} eta^{t-1} g(s_t) ] = d0^T P^pi (I - eta P^pi)^-1 g."""
    P = check_kernel(P, "P")
    S, A = P.shape[0], P.shape[1]
    eta = check_unit_interval(eta, "eta")
    pi = _policy_matrix(policy, S, A, "policy", P.dtype, P.device)
    g = as_float_tensor(g, "g", P.dtype, P.device)
    d0 = _d0(d0, S, P.dtype, P.device)
    P_pi = torch.einsum("sa,sat->st", pi, P)
    eye = torch.eye(S, dtype=P.dtype, device=P.device)
    if eta >= 1.0:
        raise ValueError(f"eta: must be < 1 for the sum to converge, got {eta}")
    return float(d0 @ P_pi @ torch.linalg.solve(eye - eta * P_pi, g))


def prop_4_3_bound(P, r, h, lam, gamma, policy, d0=None) -> float:
    """Prop. 4.3: Bias <= (1 - lam) gamma ( C(pi*, V* - h, lam gamma) + C(pi, h - V~*, gamma) )."""
    P, r, h, gamma, lam = _inputs(P, r, h, gamma, lam)
    V_star, pi_star = policy_iteration(P, r, gamma)
    r_t, gamma_t = reshape_mdp(P, r, h, lam, gamma)
    Vt_star, _ = policy_iteration(P, r_t, gamma_t)
    first = discounted_future_sum(P, pi_star, V_star - h, lam * gamma, d0)
    second = discounted_future_sum(P, policy, h - Vt_star, gamma, d0)
    return (1 - lam) * gamma * (first + second)
