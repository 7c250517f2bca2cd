"""Baseline configurators run by the same nested trainer as PPO.

Each has the configurator interface: ``act(td, deterministic=False)`` writes
``action`` ``[L, 2]`` into ``td`` (which holds ``observation``, ``target``
``[L, 2]`` and ``step`` ``[L]``), ``update(batch)`` learns (a no-op here),
``state_dict()`` / ``load_state_dict()``, and ``learns`` tells whether updates
do anything.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torch import Tensor

from .. import _validate as v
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
    upper return over K steps from grid point p; ``W_fixed[p]``, computed beside it by
    the same K-step recursion with the zero shift only, is the return of never moving
    (the fixed configuration) under the same J, discounted the same way. The two bound
    the normalized score (:func:`normalized_score`); :meth:`values_at_reset` gives both
    at the upper MDP's reset configuration.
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
        # The zero shift as a one-action MDP: where it leads (each point itself, for points
        # in the box) and its cost (0), by the same clipping and snapping as every shift.
        self.fixed_index, self.fixed_cost = grid_upper_mdp(
            self.points, torch.zeros(1, 2, dtype=torch.float64), self.lambda_cost, self.bounds,
            self.max_shift)
        self.J = None
        self.W_star = None
        self.W_fixed = None
        self.policies = None

    def snap(self, xy: Tensor) -> Tensor:
        d = torch.cdist(xy.reshape(-1, 2).to(torch.float64), self.points)
        return d.argmin(-1).reshape(xy.shape[:-1])

    def refresh(self, J: Tensor) -> Tensor:
        """Re-solve for J on the grid ``[m]``; returns ``W_star`` ``[m]`` (sets ``W_fixed`` too)."""
        J = torch.as_tensor(J, dtype=torch.float64)
        self.J = J
        sign = 1.0 if self.objective == "cooperative" else -1.0
        W = torch.zeros_like(J)
        W_fixed = torch.zeros_like(J)
        policies = [None] * self.horizon
        for remaining in range(1, self.horizon + 1):
            res = upper_level_vi(self.next_index, sign * J, self.lam, 0, cost=self.cost, W0=W)
            policies[self.horizon - remaining] = res.policy
            W = res.q_values.amax(-1)
            fixed = upper_level_vi(self.fixed_index, sign * J, self.lam, 0, cost=self.fixed_cost,
                                   W0=W_fixed)
            W_fixed = fixed.q_values[:, 0]
        self.policies = torch.stack(policies)  # [K, m]
        self.W_star = W
        self.W_fixed = W_fixed
        return W

    def values_at_reset(self, reset_mode: str = "fixed",
                        start_target=None) -> tuple[float, float]:
        """``(W*, W_fixed)`` at the upper MDP's reset configuration.

        ``reset_mode="fixed"``: at the grid point nearest ``start_target``; ``"uniform"``:
        the mean over the grid points (uniform resets over the box; draws no random
        numbers). The trainer's ``outer/oracle_W_star`` is the first of the two.
        """
        if self.W_star is None:
            raise RuntimeError("GridOracleConfigurator.values_at_reset: call refresh(J) first")
        if reset_mode == "fixed":
            if start_target is None:
                raise ValueError("start_target: needed with reset_mode='fixed', got None")
            p = self.snap(torch.as_tensor(start_target, dtype=torch.float64).reshape(1, 2))
            return float(self.W_star[p].mean()), float(self.W_fixed[p].mean())
        if reset_mode == "uniform":
            return float(self.W_star.mean()), float(self.W_fixed.mean())
        raise ValueError(f"reset_mode: must be one of ('fixed', 'uniform'), got {reset_mode!r}")

    def reset_indices(self, reset_mode: str = "fixed", start_target=None) -> Tensor:
        """The grid points of the reset configuration: the one nearest ``start_target``
        (``"fixed"``) or all of them (``"uniform"``), ``[n]`` long."""
        if reset_mode == "fixed":
            if start_target is None:
                raise ValueError("start_target: needed with reset_mode='fixed', got None")
            return self.snap(torch.as_tensor(start_target, dtype=torch.float64).reshape(1, 2))
        if reset_mode == "uniform":
            return torch.arange(self.points.shape[0])
        raise ValueError(f"reset_mode: must be one of ('fixed', 'uniform'), got {reset_mode!r}")

    def paths(self, starts: Tensor) -> Tensor:
        """The greedy policy's grid points from each start ``[n]``: ``[n, K + 1]`` indices
        (column 0 the start, column k the point after k outer steps)."""
        if self.policies is None:
            raise RuntimeError("GridOracleConfigurator.paths: call refresh(J) first")
        p = torch.as_tensor(starts, dtype=torch.long).reshape(-1)
        out = [p]
        for k in range(self.horizon):
            p = self.next_index[p, self.policies[k, p]]
            out.append(p)
        return torch.stack(out, -1)

    def policy_values(self, J: Tensor) -> Tensor:
        """The K-step discounted upper return of the current greedy policy (the one
        :meth:`refresh` chose) under another J ``[m]``, from every grid point ``[m]``.

        Under the J it was chosen on this is ``W_star``. Under an independent estimate
        of J (fresh evaluation episodes) it is an unbiased estimate of the chosen path's
        value, which ``W_star`` overstates: the max over paths also picks the noise."""
        if self.policies is None:
            raise RuntimeError("GridOracleConfigurator.policy_values: call refresh(J) first")
        J = torch.as_tensor(J, dtype=torch.float64)
        sign = 1.0 if self.objective == "cooperative" else -1.0
        idx = torch.arange(self.points.shape[0])
        V = torch.zeros_like(J)
        for k in reversed(range(self.horizon)):
            b = self.policies[k]
            nxt = self.next_index[idx, b]
            V = sign * J[nxt] - self.cost[idx, b] + self.lam * V[nxt]
        return V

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

    def moves(self) -> bool:
        """Whether any of the shifts leads any grid point to another one. False when the
        grid's spacing is too coarse for ``max_shift`` (every shifted target snaps back to
        its own point): then W* is the fixed configuration's W_fixed."""
        own = torch.arange(self.points.shape[0]).unsqueeze(-1)
        return bool((self.next_index != own).any())


def normalized_score(R: float, W_fixed: float, W_star: float) -> float:
    """S = (R - W_fixed) / (W* - W_fixed): 0 for the fixed configuration, 1 for the grid oracle.

    ``R`` is a configurator's discounted upper return, ``W_fixed`` and ``W_star`` the zero
    shift's and the oracle's K-step returns under the same J (``GridOracleConfigurator``).
    Adding a constant to J moves all three by the same amount, so S does not change (a
    ratio of returns, R / W*, does). When ``W_star - W_fixed`` is at most 1e-9 times the
    larger magnitude (at least 1e-9), the oracle cannot beat staying put on this grid, there
    is no gap to normalize by, and S is NaN. Non-finite inputs raise ``ValueError``.
    """
    R, W_fixed, W_star = (v.real(f"normalized_score.{name}", _scalar(x)) for name, x in
                          (("R", R), ("W_fixed", W_fixed), ("W_star", W_star)))
    gap = W_star - W_fixed
    if gap <= 1e-9 * max(1.0, abs(W_star), abs(W_fixed)):
        return math.nan
    return (R - W_fixed) / gap


def _scalar(x):
    """A one-element tensor as a float; anything else as it is (validated by the caller)."""
    return float(x) if isinstance(x, Tensor) and x.numel() == 1 else x
