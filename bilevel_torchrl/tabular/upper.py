"""Exact upper-level math (seed 000, Part II): M_U = (P-space, B, Q, K, R, lambda), whose
state is the lower-level kernel P; R(P, b) = sum_P' Q(P'|P, b) J(P') - C(P, b) (eq. 1).
Shapes as in ``mdp``: Q ``[m, B, m]`` or ``[m, B]`` long, returns ``[m]``, cost ``[m, B]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ._checks import (
    as_float_tensor,
    check_discount,
    check_iters,
    check_shape,
    check_simplex,
    check_tol,
)
from .mdp import _policy_matrix


# ------------------------------------------------------------------------- upper level
def _upper_kernel(Q, m: int | None = None, name: str = "Q", dtype=torch.float64,
                  device=None) -> tuple[Tensor, bool]:
    """Dense ``[m, B, m]`` probabilities, or ``[m, B]`` long next-configuration indices."""
    if isinstance(Q, Tensor) and not torch.is_floating_point(Q):
        if Q.ndim != 2:
            raise ValueError(f"{name}: index form must be [m, B], got {list(Q.shape)}")
        n = Q.shape[0] if m is None else m
        if Q.shape[0] != n or bool(((Q < 0) | (Q >= n)).any()):
            raise ValueError(f"{name}: indices must be in [0, {n}) with {n} rows, got shape "
                             f"{list(Q.shape)} and values {Q.min().item()}..{Q.max().item()}")
        return Q.long().to(device) if device is not None else Q.long(), True
    Q = as_float_tensor(Q, name, dtype, device)
    if Q.ndim != 3 or Q.shape[0] != Q.shape[2] or (m is not None and Q.shape[0] != m):
        raise ValueError(f"{name}: must have shape [m, B, m], got {list(Q.shape)}")
    check_simplex(Q, name)
    return Q, False


def _expect_next(Q: Tensor, deterministic: bool, x: Tensor) -> Tensor:
    """E_{P' ~ Q(.|P, b)} x(P') for every (P, b): ``[m, B]``."""
    if deterministic:
        return x[Q]
    m, B, _ = Q.shape
    return torch.mv(Q.reshape(m * B, m), x).view(m, B)


def _upper_inputs(Q, returns, cost, dtype=torch.float64):
    Qt, det = _upper_kernel(Q, dtype=dtype)
    m, B = Qt.shape[0], Qt.shape[1]
    dev = Qt.device
    J = as_float_tensor(returns, "returns", Qt.dtype if not det else dtype, dev)
    check_shape(J, "returns", [(m,)])
    if cost is None:
        C = torch.zeros(m, B, dtype=J.dtype, device=dev)
    else:
        C = as_float_tensor(cost, "cost", J.dtype, dev)
        check_shape(C, "cost", [(m, B)])
    return Qt, det, J, C


def upper_reward(Q, returns, cost=None) -> Tensor:
    """Upper-level reward, eq. (1): R(P, b) = sum_P' Q(P'|P, b) J(P') - C(P, b), ``[m, B]``."""
    Qt, det, J, C = _upper_inputs(Q, returns, cost)
    return _expect_next(Qt, det, J) - C


@dataclass
class UpperLevelResult:
    """Output of Algorithm Part II.

    Attributes:
        values: W^{H_U}, ``[m]``.
        policy: Theta, greedy w.r.t. W^{H_U}, ``[m]`` (long index into B).
        q_values: sum_P' Q(P'|P, b)(J(P') + lam W(P')) - C(P, b), ``[m, B]``.
        iterations: sweeps run.
        residual: ||T W - W||_inf of the returned W.
        converged: ``residual <= tol``, or None without ``tol``.
    """

    values: Tensor
    policy: Tensor
    q_values: Tensor
    iterations: int
    residual: float
    converged: bool | None


def upper_level_vi(Q, returns, lam, iters: int, cost=None, W0=None, tol=None) -> UpperLevelResult:
    """Bi-level value iteration, Part II, over configurations.

    W^{h+1}(P) = max_b ( sum_P' Q(P'|P, b) (J(P') + lam W^h(P')) - C(P, b) ).
    Without ``cost`` this is the seed's Part II form; with it, C(P, b) of eq. (1)
    is subtracted.

    Args:
        Q: ``[m, B, m]`` transition probabilities, or ``[m, B]`` long indices of a
            deterministic next configuration (the fast path for grids of targets).
        returns: J per configuration, ``[m]`` (from Part I).
        lam: upper-level discount in [0, 1).
        iters: H_U (an upper bound when ``tol`` is set).
        cost: C(P, b), ``[m, B]``.
        W0: initial estimate ``[m]``; zeros by default.
        tol: stop once a sweep changes W by at most tol.
    """
    Qt, det, J, C = _upper_inputs(Q, returns, cost)
    lam = check_discount(lam, "lam")
    iters = check_iters(iters, "iters")
    tol = check_tol(tol)
    m = J.shape[0]
    if W0 is None:
        W = torch.zeros(m, dtype=J.dtype, device=J.device)
    else:
        W = as_float_tensor(W0, "W0", J.dtype, J.device)
        check_shape(W, "W0", [(m,)])
    R = _expect_next(Qt, det, J) - C  # eq. (1), independent of W: computed once
    n = 0
    for _ in range(iters):
        W_new = (R + lam * _expect_next(Qt, det, W)).amax(-1)
        n += 1
        delta = float((W_new - W).abs().max())
        W = W_new
        if tol is not None and delta <= tol:
            break
    U = R + lam * _expect_next(Qt, det, W)
    residual = float((U.amax(-1) - W).abs().max())
    return UpperLevelResult(
        values=W,
        policy=U.argmax(-1),
        q_values=U,
        iterations=n,
        residual=residual,
        converged=None if tol is None else residual <= tol,
    )


def upper_policy_evaluation(Q, returns, theta, lam, cost=None) -> Tensor:
    """Exact value of a configuration policy Theta:
    W^Theta = (I - lam Q^Theta)^-1 (Q^Theta J - C^Theta), ``[m]``.

    ``theta`` is ``[m]`` (long, deterministic) or ``[m, B]`` (stochastic).
    """
    Qt, det, J, C = _upper_inputs(Q, returns, cost)
    lam = check_discount(lam, "lam")
    m, B = C.shape
    if det:
        Qt = torch.nn.functional.one_hot(Qt, m).to(J.dtype)
    pi = _policy_matrix(theta, m, B, "theta", J.dtype, J.device)
    Q_theta = torch.einsum("pb,pbq->pq", pi, Qt)
    R_theta = (pi * (torch.einsum("pbq,q->pb", Qt, J) - C)).sum(-1)
    eye = torch.eye(m, dtype=J.dtype, device=J.device)
    return torch.linalg.solve(eye - lam * Q_theta, R_theta)
