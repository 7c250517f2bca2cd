"""The upper level's references, the oracles PPO is measured against: the grid oracle
(seed 000's bi-level VI on a grid of configurations, exact for the discretized upper MDP)
and the sampling oracle (cross-entropy search over plans, for boxes of many dimensions);
and the normalized score S = (R - W_fixed) / (W* - W_fixed) they define. Both act like
configurators (``act``), so the trainer can run them in PPO's place."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torch import Tensor

from .. import _validate as v
from ..tabular import upper_level_vi
from ..upper import grid_upper_mdp
from .baselines import FixedConfigurator


def shift_grid(max_shift: float, n: int = 3, dim: int = 2) -> Tensor:
    """The ``n^dim`` shifts spanning [-max_shift, max_shift]^dim, ``[n^dim, dim]`` (0 included
    for odd n), the first axis slowest (per-axis ``max_shift``: ``ConfigBox.shift_grid``)."""
    axis = torch.linspace(-max_shift, max_shift, n, dtype=torch.float64)
    mesh = torch.meshgrid(*([axis] * dim), indexing="ij")
    return torch.stack([m.reshape(-1) for m in mesh], -1)


class GridOracle(FixedConfigurator):
    """Seed 000's bi-level VI as a configurator: the reference PPO is measured against.

    From J on a grid of targets (the current inner learner's, via
    ``GroupLanes.evaluate_at``) it builds the discretized upper MDP: grid points
    as states, ``shifts`` as actions, the same clipping and the same cost
    lambda_cost ||shift||; it solves the K-step problem exactly with
    ``upper_level_vi`` (one sweep per remaining step, from W = 0) and acts with
    the time-dependent greedy policy. ``W_star[p]`` is the optimal discounted
    upper return over K steps from grid point p; ``W_fixed[p]``, computed beside it by
    the same K-step recursion with the zero shift only, is the return of never moving
    (the fixed configuration) under the same J, discounted the same way. The two bound
    the normalized score (:func:`normalized_score`); :meth:`values_at_reset` gives both
    at the upper MDP's reset configuration.

    Any dimension d: ``points`` ``[m, d]`` and ``shifts`` ``[B, d]``; ``box`` (a
    ``box.ConfigBox``), when given, supplies the step and the (weighted) cost in place of
    ``max_shift`` and ``bounds``. The solution is exact for the discretized MDP; the
    trainer uses it up to ``box.GRID_ORACLE_MAX_DIM`` dimensions (n^d grid points).
    """

    def __init__(self, points: Tensor, shifts: Tensor, max_shift: float | None, bounds: float | None,
                 lambda_cost: float, upper_discount: float, horizon: int,
                 objective: str = "cooperative", box=None):
        self.points = torch.as_tensor(points, dtype=torch.float64)
        self.shifts = torch.as_tensor(shifts, dtype=torch.float64)
        self.dim = self.points.shape[-1]
        self.box = box
        self.max_shift = None if max_shift is None else float(max_shift)
        self.bounds = None if bounds is None else float(bounds)
        self.lambda_cost, self.lam = float(lambda_cost), float(upper_discount)
        self.horizon, self.objective = int(horizon), objective
        # The deterministic upper kernel [m, B] and C(P, b) [m, B] of the discretized MDP.
        self.next_index, self.cost = grid_upper_mdp(self.points, self.shifts, self.lambda_cost,
                                                    self.bounds, self.max_shift, box=box)
        # The zero shift as a one-action MDP: where it leads (each point itself, for points
        # in the box) and its cost (0), by the same clipping and snapping as every shift.
        self.fixed_index, self.fixed_cost = grid_upper_mdp(
            self.points, torch.zeros(1, self.dim, dtype=torch.float64), self.lambda_cost,
            self.bounds, self.max_shift, box=box)
        self.J = None
        self.W_star = None
        self.W_fixed = None
        self.policies = None

    def snap(self, xy: Tensor) -> Tensor:
        d = torch.cdist(xy.reshape(-1, self.dim).to(torch.float64), self.points)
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
                        start_config=None) -> tuple[float, float]:
        """``(W*, W_fixed)`` at the upper MDP's reset configuration.

        ``reset_mode="fixed"``: at the grid point nearest ``start_config``; ``"uniform"``:
        the mean over the grid points (uniform resets over the box; draws no random
        numbers). The trainer's ``outer/oracle_W_star`` is the first of the two.
        """
        if self.W_star is None:
            raise RuntimeError("GridOracle.values_at_reset: call refresh(J) first")
        if reset_mode == "fixed":
            if start_config is None:
                raise ValueError("start_config: needed with reset_mode='fixed', got None")
            p = self.snap(torch.as_tensor(start_config, dtype=torch.float64).reshape(1, self.dim))
            return float(self.W_star[p].mean()), float(self.W_fixed[p].mean())
        if reset_mode == "uniform":
            return float(self.W_star.mean()), float(self.W_fixed.mean())
        raise ValueError(f"reset_mode: must be one of ('fixed', 'uniform'), got {reset_mode!r}")

    def reset_indices(self, reset_mode: str = "fixed", start_config=None) -> Tensor:
        """The grid points of the reset configuration: the one nearest ``start_config``
        (``"fixed"``) or all of them (``"uniform"``), ``[n]`` long."""
        if reset_mode == "fixed":
            if start_config is None:
                raise ValueError("start_config: needed with reset_mode='fixed', got None")
            return self.snap(torch.as_tensor(start_config, dtype=torch.float64).reshape(1, self.dim))
        if reset_mode == "uniform":
            return torch.arange(self.points.shape[0])
        raise ValueError(f"reset_mode: must be one of ('fixed', 'uniform'), got {reset_mode!r}")

    def paths(self, starts: Tensor) -> Tensor:
        """The greedy policy's grid points from each start ``[n]``: ``[n, K + 1]`` indices
        (column 0 the start, column k the point after k outer steps)."""
        if self.policies is None:
            raise RuntimeError("GridOracle.paths: call refresh(J) first")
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
            raise RuntimeError("GridOracle.policy_values: call refresh(J) first")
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
            raise RuntimeError("GridOracle.act: call refresh(J) first")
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


class SamplingOracle(FixedConfigurator):
    """A reference for configuration spaces too large to grid (d > ``GRID_ORACLE_MAX_DIM``):
    cross-entropy search over K-step shift plans on the same J. It is a reference, not an
    optimum: its W* is the best plan found, a lower bound on the true optimum (over plans
    of the upper MDP without realization noise) up to J's own noise.

    Per start configuration (the reset one, or ``uniform_starts`` draws over the box for
    uniform resets), each of ``iterations`` rounds samples ``population`` plans
    ``[K, d]`` from a Gaussian (mean 0, std ``init_std`` x max_shift at first), always with
    the zero plan and the current mean among them; rolls each out with the box's step
    (clip the shift, then the box); asks J at every configuration visited (one batched
    ``J_fn`` call a round); scores sum_k lambda^k (+/-J - C) as the grid oracle does; and
    refits the Gaussian to the ``elites`` best. ``W_fixed`` is the zero plan's value, as the
    grid oracle's. Acting, it plays the best plan of the start nearest each lane's reset
    configuration, open loop, step by step.
    """

    learns = False

    def __init__(self, box, lambda_cost: float, upper_discount: float, horizon: int,
                 objective: str = "cooperative", starts: Tensor | None = None,
                 population: int = 128, elites: int = 16, iterations: int = 20,
                 init_std: float = 0.5, seed: int = 0):
        self.box = box
        self.lambda_cost, self.lam = float(lambda_cost), float(upper_discount)
        self.horizon, self.objective = int(horizon), objective
        self.population = v.integer("sampling_oracle.population", population, 2)
        self.elites = v.integer("sampling_oracle.elites", elites, 1)
        if self.elites > self.population:
            raise ValueError(f"sampling_oracle.elites: must be <= population ({self.population}), "
                             f"got {self.elites}")
        self.iterations = v.integer("sampling_oracle.iterations", iterations, 1)
        self.init_std = v.real("sampling_oracle.init_std", init_std, low=0.0, low_open=True)
        self.starts = box.check(starts, "sampling_oracle.starts").reshape(-1, box.dim)
        self.gen = torch.Generator().manual_seed(int(seed))
        self.plans = None  # [S, K, d]: the best plan found from each start
        self.W_star = self.W_fixed = None  # [S]
        self.evaluations = 0  # J evaluations asked of J_fn (points)

    def _rollout(self, plans: Tensor):
        """Visited configurations ``[S, P, K, d]`` and costs ``[S, P, K]`` of plans ``[S, P, K, d]``."""
        S, P, K, d = plans.shape
        theta = self.starts[:, None, :].expand(S, P, d)
        visited, costs = [], []
        for k in range(K):
            theta, applied = self.box.step(theta, plans[:, :, k])
            visited.append(theta)
            costs.append(self.box.cost(applied, self.lambda_cost))
        return torch.stack(visited, 2), torch.stack(costs, 2)

    def _values(self, plans: Tensor, J_fn) -> Tensor:
        """sum_k lambda^k (+/-J - C) of each plan ``[S, P]``, J from ``J_fn``."""
        visited, costs = self._rollout(plans)
        S, P, K, d = visited.shape
        J = torch.as_tensor(J_fn(visited.reshape(-1, d)), dtype=torch.float64).reshape(S, P, K)
        self.evaluations += S * P * K
        sign = 1.0 if self.objective == "cooperative" else -1.0
        disc = self.lam ** torch.arange(K, dtype=torch.float64)
        return ((sign * J - costs) * disc).sum(-1)

    def solve(self, J_fn) -> Tensor:
        """Search plans on ``J_fn(points [n, d]) -> J [n]``; returns ``W_star`` ``[S]`` (sets
        ``W_fixed``, the zero plan's value, and ``plans``)."""
        S, K, d = self.starts.shape[0], self.horizon, self.box.dim
        scale = self.box.max_shift_vec
        mean = torch.zeros(S, K, d, dtype=torch.float64)
        std = (self.init_std * scale).expand(S, K, d).clone()
        best_v = torch.full((S,), -math.inf, dtype=torch.float64)
        best_p = torch.zeros(S, K, d, dtype=torch.float64)
        for it in range(self.iterations):
            noise = torch.randn(S, self.population - 2, K, d, generator=self.gen, dtype=torch.float64)
            raw = torch.cat([torch.zeros(S, 1, K, d, dtype=torch.float64), mean[:, None],
                             mean[:, None] + std[:, None] * noise], 1)
            # The Gaussian is refitted to the raw samples, so that its mean can pass the shift
            # bound and the clipped plans saturate it (moving as fast as allowed).
            plans = self.box.clip_shift(raw)
            vals = self._values(plans, J_fn)
            if it == 0:
                self.W_fixed = vals[:, 0].clone()  # the zero plan: staying put
            top = vals.topk(self.elites, dim=1).indices
            elite = torch.gather(raw, 1, top[:, :, None, None].expand(S, self.elites, K, d))
            mean, std = elite.mean(1), elite.std(1, unbiased=False).clamp_min(1e-3 * float(scale.min()))
            i = vals.argmax(1)
            better = vals[torch.arange(S), i] > best_v
            best_v = torch.where(better, vals[torch.arange(S), i], best_v)
            best_p[better] = plans[torch.arange(S), i][better]
        self.plans, self.W_star = best_p, best_v
        return best_v

    def plan_values(self, J_fn) -> Tensor:
        """The best plans' values under another estimate of J (fresh episodes) ``[S]``."""
        if self.plans is None:
            raise RuntimeError("SamplingOracle.plan_values: call solve(J_fn) first")
        return self._values(self.plans[:, None], J_fn)[:, 0]

    def act(self, td: TensorDictBase, deterministic: bool = False) -> TensorDictBase:
        if self.plans is None:
            raise RuntimeError("SamplingOracle.act: call solve(J_fn) first")
        t = td.get("target").to(torch.float64)
        s = torch.cdist(t.reshape(-1, self.box.dim), self.starts).argmin(-1)
        k = td.get("step").long().clamp(0, self.horizon - 1).reshape(-1)
        td.set("action", self.plans[s, k].to(torch.float32).reshape(t.shape))
        return td

    def state_dict(self) -> dict:
        return {"plans": self.plans, "W_star": self.W_star, "W_fixed": self.W_fixed,
                "gen": self.gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.plans, self.W_star, self.W_fixed = state.get("plans"), state.get("W_star"), \
            state.get("W_fixed")
        if state.get("gen") is not None:
            self.gen.set_state(state["gen"])


def normalized_score(R: float, W_fixed: float, W_star: float) -> float:
    """S = (R - W_fixed) / (W* - W_fixed): 0 for the fixed configuration, 1 for the grid oracle.

    ``R`` is a configurator's discounted upper return, ``W_fixed`` and ``W_star`` the zero
    shift's and the oracle's K-step returns under the same J (``GridOracle``).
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


def undefined_score_reason(W_fixed: float, W_star: float) -> str | None:
    """Why S is undefined (None when it is not): the grid oracle cannot beat staying put."""
    if math.isfinite(W_star) and math.isfinite(W_fixed) and \
            W_star - W_fixed > 1e-9 * max(1.0, abs(W_star), abs(W_fixed)):
        return None
    return (f"S is undefined: W* = W_fixed ({W_fixed:.4g}): on this J no path of the grid "
            f"oracle beats staying put, so there is no gap to normalize by (a change cost "
            f"upper.lambda_cost too large for this env's J, or a J flat over the box)")


def _scalar(x):
    """A one-element tensor as a float; anything else as it is (validated by the caller)."""
    return float(x) if isinstance(x, Tensor) and x.numel() == 1 else x
