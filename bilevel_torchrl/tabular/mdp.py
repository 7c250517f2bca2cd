"""Exact finite-MDP math of the bi-level configurable MDP (seed 000): the lower level.

Lower level M_L = (S, A, P, T, mu0, r, gamma): policy evaluation, policy iteration and
lower-level value iteration (Part I) over many kernels at once; the upper level
M_U = (P-space, B, Q, K, R, lambda) is in ``upper``, the whole problem in ``bilevel``.
Everything is batched over a set of kernels ``[m, S, A, S]`` and float64 by
default. Shapes, with m configurations, S states, A actions, B model-changing
actions:

    kernels  [m, S, A, S]   P(s'|s, a) for each configuration
    r        [S, A] or [m, S, A]
    mu0      [S] or [m, S]  (uniform by default, as in the seed)
    Q        [m, B, m]      Q(P'|P, b), or [m, B] long: a deterministic next index
    cost     [m, B]         C(P, b)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ._checks import (
    as_float_tensor,
    check_discount,
    check_iters,
    check_kernel,
    check_shape,
    check_simplex,
    check_tol,
)

#: Kernels per block in ``lower_level_vi`` on CPU are chosen so that one block
#: of kernels takes about this many bytes: the block then stays in the CPU
#: cache for all its iterations instead of streaming from memory every sweep.
CPU_BLOCK_BYTES = 8 * 2**20


# --------------------------------------------------------------------------- helpers
def _policy_matrix(policy, S: int, A: int, name: str, dtype, device) -> Tensor:
    """Deterministic ``[..., S]`` (long) or stochastic ``[..., S, A]`` -> ``[..., S, A]``."""
    if isinstance(policy, Tensor) and not torch.is_floating_point(policy):
        if policy.shape[-1:] != (S,):
            raise ValueError(f"{name}: deterministic policy must be [..., {S}], got "
                             f"{list(policy.shape)}")
        if bool(((policy < 0) | (policy >= A)).any()):
            raise ValueError(f"{name}: actions must be in [0, {A}), got values "
                             f"{policy.min().item()}..{policy.max().item()}")
        return torch.nn.functional.one_hot(policy.long(), A).to(dtype=dtype, device=device)
    pi = as_float_tensor(policy, name, dtype, device)
    if pi.shape[-2:] != (S, A):
        raise ValueError(f"{name}: stochastic policy must be [..., {S}, {A}], got "
                         f"{list(pi.shape)}")
    check_simplex(pi, name)
    return pi


def _reward(r, m: int | None, S: int, A: int, dtype, device) -> Tensor:
    r = as_float_tensor(r, "r", dtype, device)
    shapes = [(S, A)] + ([(m, S, A)] if m is not None else [])
    check_shape(r, "r", shapes)
    return r


def _distribution(mu, m: int, S: int, name: str, dtype, device) -> Tensor:
    if mu is None:
        return torch.full((S,), 1.0 / S, dtype=dtype, device=device)
    mu = as_float_tensor(mu, name, dtype, device)
    check_shape(mu, name, [(S,), (m, S)])
    check_simplex(mu, name)
    return mu


def bellman_q(P: Tensor, r: Tensor, V: Tensor, gamma: float) -> Tensor:
    """(B V)(s, a) = r(s, a) + gamma * sum_s' P(s'|s, a) V(s'), batched over leading dims."""
    return r + gamma * torch.einsum("...sat,...t->...sa", P, V)


# ----------------------------------------------------------------- policy evaluation
def policy_evaluation(P, r, policy, gamma) -> Tensor:
    """Closed-form value of a policy: V = (I - gamma P^pi)^-1 r^pi (seed 000).

    Args:
        P: kernel ``[S, A, S]`` or batched ``[..., S, A, S]``.
        r: reward ``[S, A]`` (shared) or ``[..., S, A]``.
        policy: deterministic ``[..., S]`` (long) or stochastic ``[..., S, A]``.
        gamma: discount in [0, 1).

    Returns:
        V of shape ``[..., S]``.
    """
    P = check_kernel(P, "P")
    gamma = check_discount(gamma, "gamma")
    S, A = P.shape[-3], P.shape[-2]
    r = as_float_tensor(r, "r", P.dtype, P.device)
    if r.shape[-2:] != (S, A):
        raise ValueError(f"r: expected shape [..., {S}, {A}], got {list(r.shape)}")
    pi = _policy_matrix(policy, S, A, "policy", P.dtype, P.device)
    P_pi = torch.einsum("...sa,...sat->...st", pi, P)
    r_pi = (pi * r).sum(-1)
    eye = torch.eye(S, dtype=P.dtype, device=P.device)
    return torch.linalg.solve(eye - gamma * P_pi, r_pi.unsqueeze(-1)).squeeze(-1)


def state_visitation(P, policy, gamma, d0=None) -> Tensor:
    """Discounted state visitation d^pi = (1 - gamma) d0^T (I - gamma P^pi)^-1, ``[..., S]``."""
    P = check_kernel(P, "P")
    gamma = check_discount(gamma, "gamma")
    S, A = P.shape[-3], P.shape[-2]
    pi = _policy_matrix(policy, S, A, "policy", P.dtype, P.device)
    if d0 is None:
        d0 = torch.full((S,), 1.0 / S, dtype=P.dtype, device=P.device)
    else:
        d0 = as_float_tensor(d0, "d0", P.dtype, P.device)
        check_simplex(d0, "d0")
    P_pi = torch.einsum("...sa,...sat->...st", pi, P)
    eye = torch.eye(S, dtype=P.dtype, device=P.device)
    M = (eye - gamma * P_pi).transpose(-1, -2)
    d0 = d0.expand(P_pi.shape[:-1])
    return (1 - gamma) * torch.linalg.solve(M, d0.unsqueeze(-1)).squeeze(-1)


def policy_iteration(P, r, gamma, max_iters: int = 1000) -> tuple[Tensor, Tensor]:
    """Exact optimal values and a deterministic optimal policy by policy iteration.

    Policy iteration ends in finitely many steps at an exact optimum, so it is
    the reference that value iteration is tested against.

    Returns:
        ``(V*, pi*)`` with shapes ``[..., S]`` and ``[..., S]`` (long).
    """
    P = check_kernel(P, "P")
    gamma = check_discount(gamma, "gamma")
    max_iters = check_iters(max_iters, "max_iters", allow_zero=False)
    S = P.shape[-3]
    r = as_float_tensor(r, "r", P.dtype, P.device)
    pi = torch.zeros(P.shape[:-3] + (S,), dtype=torch.long, device=P.device)
    for _ in range(max_iters):
        V = policy_evaluation(P, r, pi, gamma)
        q = bellman_q(P, r, V, gamma)
        best = q.argmax(-1)
        # Switch only on a strict improvement, so that ties cannot cycle.
        gain = q.gather(-1, best.unsqueeze(-1)) - q.gather(-1, pi.unsqueeze(-1))
        improve = gain.squeeze(-1) > 1e-12 * (1 + V.abs())
        if not bool(improve.any()):
            return V, pi
        pi = torch.where(improve, best, pi)
    raise RuntimeError(f"policy_iteration: no convergence in max_iters={max_iters}")


# ------------------------------------------------------------------------- lower level
@dataclass
class LowerLevelResult:
    """Output of Algorithm Part I.

    Attributes:
        values: V^{H_L} per configuration, ``[m, S]``.
        policies: greedy policy w.r.t. V^{H_L}, ``[m, S]`` (long).
        returns: J = mu0^T V^{H_L}, ``[m]``.
        q_values: (B V^{H_L})(s, a), ``[m, S, A]``.
        iterations: sweeps run per configuration, ``[m]`` (long).
        residual: Bellman residual ||B V^{H_L} - V^{H_L}||_inf per configuration, ``[m]``.
        converged: ``residual <= tol`` per configuration, or None without ``tol``.
    """

    values: Tensor
    policies: Tensor
    returns: Tensor
    q_values: Tensor
    iterations: Tensor
    residual: Tensor
    converged: Tensor | None


def lower_level_vi(kernels, r, gamma, iters: int, V0=None, mu0=None, tol=None,
                   chunk_size: int | None = None) -> LowerLevelResult:
    """Bi-level value iteration, Part I: value iteration on every kernel at once.

    For h = 1..iters and every kernel P^:
        V^{h}(s) = max_a ( r(s, a) + gamma sum_s' P^(s'|s, a) V^{h-1}(s') ),
    then pi = greedy(V^{iters}) and J = mu0^T V^{iters}.

    Args:
        kernels: ``[m, S, A, S]`` (a single ``[S, A, S]`` gives unbatched outputs).
        r: ``[S, A]`` shared by all kernels, or ``[m, S, A]``.
        gamma: lower-level discount in [0, 1).
        iters: H_L, the number of sweeps (an upper bound when ``tol`` is set).
        V0: initial values ``[S]`` or ``[m, S]``; zeros by default.
        mu0: initial-state distribution ``[S]`` or ``[m, S]``; uniform by default.
        tol: stop a block of kernels early once every sweep changes V by at most tol.
        chunk_size: kernels swept together; by default about 8 MiB of kernels on
            CPU (cache-resident) and all of them on an accelerator.
    """
    P = check_kernel(kernels, "kernels")
    unbatched = P.ndim == 3
    if unbatched:
        P = P.unsqueeze(0)
    if P.ndim != 4:
        raise ValueError(f"kernels: must have shape [m, S, A, S], got {list(P.shape)}")
    m, S, A, _ = P.shape
    gamma = check_discount(gamma, "gamma")
    iters = check_iters(iters, "iters")
    tol = check_tol(tol)
    r = _reward(r, m, S, A, P.dtype, P.device).expand(m, S, A)
    mu0 = _distribution(mu0, m, S, "mu0", P.dtype, P.device)
    if V0 is None:
        V0 = torch.zeros(m, S, dtype=P.dtype, device=P.device)
    else:
        V0 = as_float_tensor(V0, "V0", P.dtype, P.device)
        check_shape(V0, "V0", [(S,), (m, S)])
        V0 = V0.expand(m, S)
    if chunk_size is None:
        per_kernel = S * A * S * P.element_size()
        chunk_size = m if P.device.type != "cpu" else max(1, CPU_BLOCK_BYTES // per_kernel)
    chunk_size = check_iters(chunk_size, "chunk_size", allow_zero=False)

    values = torch.empty(m, S, dtype=P.dtype, device=P.device)
    q_values = torch.empty(m, S, A, dtype=P.dtype, device=P.device)
    iterations = torch.zeros(m, dtype=torch.long, device=P.device)
    for i0 in range(0, m, chunk_size):
        i1 = min(m, i0 + chunk_size)
        c = i1 - i0
        # Row-vector layout V^T [c, 1, S] @ P^T [c, S, S*A]: the fastest batched
        # matrix-vector product on CPU, with the block kept in cache.
        PT = P[i0:i1].reshape(c, S * A, S).transpose(1, 2).contiguous()
        rc = r[i0:i1].reshape(c, 1, S * A)
        V = V0[i0:i1].unsqueeze(1).clone()
        Q = torch.empty(c, 1, S * A, dtype=P.dtype, device=P.device)
        n = 0
        for _ in range(iters):
            torch.baddbmm(rc, V, PT, alpha=gamma, out=Q)
            V_new = Q.view(c, 1, S, A).amax(-1)
            n += 1
            if tol is not None and float((V_new - V).abs().amax()) <= tol:
                V = V_new
                break
            V = V_new
        torch.baddbmm(rc, V, PT, alpha=gamma, out=Q)
        values[i0:i1] = V.squeeze(1)
        q_values[i0:i1] = Q.view(c, S, A)
        iterations[i0:i1] = n
    residual = (q_values.amax(-1) - values).abs().amax(-1)
    out = LowerLevelResult(
        values=values,
        policies=q_values.argmax(-1),
        returns=(mu0 * values).sum(-1),
        q_values=q_values,
        iterations=iterations,
        residual=residual,
        converged=None if tol is None else residual <= tol,
    )
    if unbatched:
        out = LowerLevelResult(*(None if v is None else v[0] for v in vars(out).values()))
    return out
