"""The error bounds of seed 000: physical discrepancy and estimation error.

Symbols (seed 000):
    delta_g  TV(P(.|s,a), P^(.|s,a)) <= delta_g, estimation error of the lower kernel
    delta_c  TV(P_c(.|s,a), P(.|s,a)) <= delta_c, physical discrepancy between the
             ideally configured kernel P_c and the real one
    Delta    TV(Q(.|P,b), Q^(.|P,b)) <= Delta, estimation error of the upper kernel
    V_max    r_max / (1 - gamma)
    W_max    R_max / (1 - lambda)

Assumptions made explicit here (the seed leaves them implicit):
    * lower rewards lie in [0, r_max] (the lemmas use |(p - q)^T V| <= TV(p, q) V_max,
      which needs V to range over an interval of width V_max); for rewards in
      [r_lo, r_hi] pass r_max = r_hi - r_lo;
    * |R| <= R_max for the upper rewards of the estimated problem.

On eq. (3): the seed writes its second term with ||mu0||_inf. The difference
(Q - Q^) J^ is bounded by 2 Delta ||J^||_inf and J^ = mu0^T V^ <= ||mu0||_1 V_max,
so the factor that makes the bound hold is ||mu0||_1 = 1. With a uniform mu0 over
S > 2 states ||mu0||_inf = 1/S and the literal form fails (a counterexample is in
tests/test_tabular_bounds.py). ``bilevel_error_bound`` therefore takes
``mu0_norm`` with the default 1.0; the seed's literal form is
``bilevel_error_bound(..., mu0_norm=mu0.max())``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ._checks import as_float_tensor, check_discount, check_nonnegative, check_simplex


def tv_distance(p, q) -> Tensor:
    """Total variation 1/2 ||p - q||_1 over the last dimension (batched).

    For kernels ``[..., S, A, S]`` this is TV(P(.|s,a), P^(.|s,a)) for every
    (s, a); ``.max()`` of it is the smallest delta with TV <= delta everywhere.
    """
    p = as_float_tensor(p, "p")
    q = as_float_tensor(q, "q", p.dtype, p.device)
    if p.shape != q.shape:
        raise ValueError(f"q: shape {list(q.shape)} differs from p's {list(p.shape)}")
    check_simplex(p, "p")
    check_simplex(q, "q")
    return 0.5 * (p - q).abs().sum(-1)


def max_tv_distance(p, q) -> float:
    """max over all rows of ``tv_distance(p, q)``."""
    return float(tv_distance(p, q).max())


def _vmax(r_max: float, gamma: float) -> float:
    return r_max / (1.0 - gamma)


def estimation_error_bound(gamma, delta_g, r_max) -> float:
    """Estimation error Lemma:
    ||V_P^pi - V_P^^pi||_inf <= gamma delta_g V_max / (1 - gamma),  V_max = r_max / (1 - gamma).

    Holds for every policy pi and for the optimal values of both kernels.
    """
    gamma = check_discount(gamma, "gamma")
    delta_g = check_nonnegative(delta_g, "delta_g")
    r_max = check_nonnegative(r_max, "r_max")
    return gamma * delta_g * _vmax(r_max, gamma) / (1.0 - gamma)


def propagated_reward_error_bound(gamma, delta_g, delta_c, r_max) -> float:
    """Propagated Reward Error Bound, eq. (2):
    ||R_Q^Theta - R^_Q^Theta||_inf <= gamma (delta_g + delta_c) V_max / (1 - gamma).

    R is eq. (1) with the returns J of the optimal lower policies of the ideal
    kernels P_c, R^ with those of the estimated kernels P^, under one Q.
    """
    delta_c = check_nonnegative(delta_c, "delta_c")
    delta_g = check_nonnegative(delta_g, "delta_g")
    return estimation_error_bound(gamma, delta_g + delta_c, r_max)


def bilevel_error_bound(gamma, lam, delta_g, delta_c, Delta, r_max, R_max,
                        mu0_norm: float = 1.0) -> float:
    """Error bound Lemma of bi-level MDPs, eq. (3):

    ||W_Q^Theta - W_Q^^Theta||_inf <= gamma (delta_g + delta_c) V_max / ((1 - gamma)(1 - lambda))
        + (2 Delta mu0_norm V_max + 2 lambda Delta W_max) / (1 - lambda),  W_max = R_max/(1 - lambda).

    ``mu0_norm`` is ||mu0||_1 = 1 by default; see the module docstring for why
    the seed's ||mu0||_inf is not enough.
    """
    gamma = check_discount(gamma, "gamma")
    lam = check_discount(lam, "lam")
    Delta = check_nonnegative(Delta, "Delta")
    R_max = check_nonnegative(R_max, "R_max")
    mu0_norm = check_nonnegative(mu0_norm, "mu0_norm")
    v_max = _vmax(check_nonnegative(r_max, "r_max"), gamma)
    w_max = R_max / (1.0 - lam)
    first = propagated_reward_error_bound(gamma, delta_g, delta_c, r_max) / (1.0 - lam)
    second = (2 * Delta * mu0_norm * v_max + 2 * lam * Delta * w_max) / (1.0 - lam)
    return first + second


def perturb_kernel(P, delta, generator: torch.Generator | None = None) -> Tensor:
    """A kernel P^ with TV(P(.|s,a), P^(.|s,a)) <= delta for every row.

    Mixes each row with a random distribution: P^ = (1 - delta) P + delta D,
    whose TV to P is delta * TV(P, D) <= delta. Used to build test instances.
    """
    P = as_float_tensor(P, "P")
    check_simplex(P, "P")
    delta = check_nonnegative(delta, "delta")
    if delta > 1:
        raise ValueError(f"delta: must be in [0, 1], got {delta}")
    g = torch.rand(P.shape, generator=generator, dtype=P.dtype).to(P.device)
    D = -torch.log(g.clamp_min(1e-300))  # exponential -> Dirichlet(1) after normalising
    D = D / D.sum(-1, keepdim=True)
    return (1 - delta) * P + delta * D
