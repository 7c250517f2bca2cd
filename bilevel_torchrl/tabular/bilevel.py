"""The whole finite bi-level configurable MDP (seed 000) and its exact solution: Part I
(lower-level VI on every configuration) then Part II (upper-level VI on the J it gives)."""

from __future__ import annotations

from dataclasses import dataclass, field

from torch import Tensor

from ._checks import as_float_tensor, check_discount, check_kernel, check_shape
from .mdp import LowerLevelResult, _distribution, _reward, lower_level_vi
from .upper import UpperLevelResult, _upper_kernel, upper_level_vi


# ---------------------------------------------------------------------- whole problem
@dataclass
class BilevelMDP:
    """A finite bi-level configurable MDP (seed 000).

    Attributes:
        kernels: lower-level kernels, one per configuration, ``[m, S, A, S]``.
        r: lower-level reward ``[S, A]`` or ``[m, S, A]``.
        gamma: lower-level discount in [0, 1).
        Q: upper-level kernel ``[m, B, m]`` or deterministic indices ``[m, B]``.
        lam: upper-level discount lambda in [0, 1).
        cost: C(P, b) ``[m, B]``; zero when None.
        mu0: lower-level initial distribution ``[S]``; uniform when None.
        names: optional labels of the configurations (for printing).
        info: free-form description of the instance (grid cells, shift names).
    """

    kernels: Tensor
    r: Tensor
    gamma: float
    Q: Tensor
    lam: float
    cost: Tensor | None = None
    mu0: Tensor | None = None
    names: list[str] | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.kernels = check_kernel(self.kernels, "kernels")
        if self.kernels.ndim != 4:
            raise ValueError(f"kernels: must have shape [m, S, A, S], got "
                             f"{list(self.kernels.shape)}")
        m, S, A, _ = self.kernels.shape
        dt, dev = self.kernels.dtype, self.kernels.device
        self.r = _reward(self.r, m, S, A, dt, dev)
        self.gamma = check_discount(self.gamma, "gamma")
        self.lam = check_discount(self.lam, "lam")
        self.Q, _ = _upper_kernel(self.Q, m=m, dtype=dt, device=dev)
        B = self.Q.shape[1]
        if self.cost is not None:
            self.cost = as_float_tensor(self.cost, "cost", dt, dev)
            check_shape(self.cost, "cost", [(m, B)])
        self.mu0 = _distribution(self.mu0, m, S, "mu0", dt, dev)
        if self.names is not None and len(self.names) != m:
            raise ValueError(f"names: expected {m} labels, got {len(self.names)}")

    @property
    def num_configs(self) -> int:
        return self.kernels.shape[0]

    @property
    def num_shifts(self) -> int:
        return self.Q.shape[1]


@dataclass
class BilevelResult:
    lower: LowerLevelResult
    upper: UpperLevelResult


def bilevel_value_iteration(mdp: BilevelMDP, lower_iters: int = 1000, upper_iters: int = 1000,
                            tol: float | None = 1e-10) -> BilevelResult:
    """Part I on every configuration, then Part II on the returns J it produced."""
    lower = lower_level_vi(mdp.kernels, mdp.r, mdp.gamma, lower_iters, mu0=mdp.mu0, tol=tol)
    upper = upper_level_vi(mdp.Q, lower.returns, mdp.lam, upper_iters, cost=mdp.cost, tol=tol)
    return BilevelResult(lower=lower, upper=upper)
