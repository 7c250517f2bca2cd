"""Baseline configurators run by the same nested trainer as PPO.

Each has the configurator interface: ``act(td, deterministic=False)`` writes
``action`` ``[L, 2]`` into ``td`` (which holds ``observation``, ``target``
``[L, 2]`` and ``step`` ``[L]``), ``update(batch)`` learns (a no-op here),
``state_dict()`` / ``load_state_dict()``, and ``learns`` tells whether updates
do anything.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor

from ..envs.oracles import grid_upper_mdp
from ..tabular import upper_level_vi


class FixedConfigurator:
    """delta = 0: the configuration never changes."""

    learns = False

    def act(self, td: TensorDictBase, deterministic: bool = False) -> TensorDictBase:
        td.set("action", torch.zeros(*td.batch_size, 2))
        return td

    def update(self, batch) -> dict:
        return {}

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class RandomConfigurator(FixedConfigurator):
    """Shifts drawn uniformly from [-max_shift, max_shift]^2."""

    def __init__(self, max_shift: float, seed: int = 0):
        self.max_shift = float(max_shift)
        self.gen = torch.Generator().manual_seed(int(seed))

    def act(self, td: TensorDictBase, deterministic: bool = False) -> TensorDictBase:
        u = torch.rand(*td.batch_size, 2, generator=self.gen)
        td.set("action", (2 * u - 1) * self.max_shift)
        return td

    def state_dict(self) -> dict:
        return {"gen": self.gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.gen.set_state(state["gen"])


def shift_grid(max_shift: float, n: int = 3) -> Tensor:
    """The ``n x n`` shifts spanning [-max_shift, max_shift]^2, ``[n*n, 2]`` (0 included for odd n)."""
    axis = torch.linspace(-max_shift, max_shift, n, dtype=torch.float64)
    gx, gy = torch.meshgrid(axis, axis, indexing="ij")
    return torch.stack([gx.reshape(-1), gy.reshape(-1)], -1)


class GridOracleConfigurator(FixedConfigurator):
    """Seed 000's bi-level VI as a configurator: the reference PPO is measured against.

    From J on a grid of targets (the current inner learner's, via
    ``LaneOracle.evaluate_at``) it builds the discretized upper MDP: grid points
    as states, ``shifts`` as actions, the same clipping and the same cost
    lambda_cost ||shift||; it solves the K-step problem exactly with
    ``upper_level_vi`` (one sweep per remaining step, from W = 0) and acts with
    the time-dependent greedy policy. ``W_star[p]`` is the optimal discounted
    upper return over K steps from grid point p.
    """

    def __init__(self, points: Tensor, shifts: Tensor, max_shift: float, bounds: float,
                 lambda_cost: float, upper_discount: float, horizon: int,
                 objective: str = "cooperative"):
        self.points = torch.as_tensor(points, dtype=torch.float64)
        self.shifts = torch.as_tensor(shifts, dtype=torch.float64)
        self.max_shift, self.bounds = float(max_shift), float(bounds)
        self.lambda_cost, self.lam = float(lambda_cost), float(upper_discount)
        self.horizon, self.objective = int(horizon), objective
        # The deterministic upper kernel [m, B] and C(P, b) [m, B] of the discretized MDP.
        self.next_index, self.cost = grid_upper_mdp(self.points, self.shifts, self.lambda_cost,
                                                    self.bounds, self.max_shift)
        self.J = None
        self.W_star = None
        self.policies = None

    def snap(self, xy: Tensor) -> Tensor:
        d = torch.cdist(xy.reshape(-1, 2).to(torch.float64), self.points)
        return d.argmin(-1).reshape(xy.shape[:-1])

    def refresh(self, J: Tensor) -> Tensor:
        """Re-solve for J on the grid ``[m]``; returns ``W_star`` ``[m]``."""
        J = torch.as_tensor(J, dtype=torch.float64)
        self.J = J
        sign = 1.0 if self.objective == "cooperative" else -1.0
        W = torch.zeros_like(J)
        policies = [None] * self.horizon
        for remaining in range(1, self.horizon + 1):
            res = upper_level_vi(self.next_index, sign * J, self.lam, 0, cost=self.cost, W0=W)
            policies[self.horizon - remaining] = res.policy
            W = res.q_values.amax(-1)
        self.policies = torch.stack(policies)  # [K, m]
        self.W_star = W
        return W

    def act(self, td: TensorDictBase, deterministic: bool = False) -> TensorDictBase:
        if self.policies is None:
            raise RuntimeError("GridOracleConfigurator.act: call refresh(J) first")
        p = self.snap(td.get("target"))
        k = td.get("step").long().clamp(0, self.horizon - 1)
        b = self.policies[k, p]
        td.set("action", self.shifts[b].to(torch.float32))
        return td

    def state_dict(self) -> dict:
        return {"J": self.J}

    def load_state_dict(self, state: dict) -> None:
        if state.get("J") is not None:
            self.refresh(state["J"])
