"""Closed-form stand-ins of one lane's lower level.

A lane's lower level, seen from above: given a configuration (a target), it trains the
agent for some inner frames and reports J, the agent's expected return in that
configuration. :class:`SingleLane` is the protocol of one lane (``lower.PerLane`` lays
several side by side; a SAC learner serves many lanes at once, ``lower.SACLanes``). Two
stand-ins here need no deep learning:

- :class:`AnalyticLane`: J in closed form (by default minus the distance from
  the fingertip's start to the target), for fast, exact tests of the upper level.
- :class:`TabularLane`: J from exact lower-level value iteration
  (:func:`bilevel_torchrl.tabular.lower_level_vi`) on a finite MDP whose
  configurations are the points of a grid over the target box. With
  ``upper.grid_upper_mdp`` it gives the matching finite upper MDP, so a PPO
  configurator can be checked against exact bi-level value iteration.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import torch
from torch import Tensor

from ..box import nearest
from ..tabular import lower_level_vi
from .config import _int, _real
from .reacher import check_xy

__all__ = [
    "AnalyticLane",
    "FINGERTIP_START",
    "SingleLane",
    "TabularLane",
    "grid_points",
    "reacher_episode_lane",
    "reacher_grid_mdp",
]

#: Where Reacher's fingertip starts (both joints at 0): links 0.1 + 0.11 along x.
FINGERTIP_START = (0.21, 0.0)


@runtime_checkable
class SingleLane(Protocol):
    """The lower level, as the configurator env uses it.

    One outer step calls ``configure`` with the requested target, then
    ``train(frames)``, then ``evaluate()``; ``configure`` alone is called at an
    outer reset.
    """

    def configure(self, target: Tensor) -> Tensor:
        """Move the lower-level env(s) to ``target`` ``[2]``; return the realized target ``[2]``."""
        ...

    def train(self, frames: int) -> dict:
        """Run an inner phase of ``frames`` inner frames; return scalars to log."""
        ...

    def evaluate(self) -> float:
        """J: the agent's expected return in the current configuration."""
        ...


def _clip_box(xy: Tensor, bounds: float) -> Tensor:
    return xy.clamp(-bounds, bounds)


class AnalyticLane:
    """J in closed form, no learning: ``J = j_fn(realized target)``.

    Args:
        bounds: targets are clipped to [-bounds, bounds]^2.
        j_fn: maps a target ``[2]`` (float64) to J; by default
            ``-||FINGERTIP_START - target||_2`` (the fingertip's start at (0.21, 0)).
        config_noise: std of Gaussian noise added to the clipped target (noise on the
            realized target, not seed 000's TV bound delta_c).
        seed: seed of the noise.

    ``train`` does nothing but count frames (in ``frames_trained``).

    Any configuration space: with ``box`` (a ``box.ConfigBox`` of d dimensions) the
    configuration is a d-vector clipped to that box (``bounds`` is then unused) and ``j_fn``
    maps a d-vector to J; its default is then minus the distance to the box's center.
    """

    def __init__(self, bounds: float = 0.25, j_fn: Callable[[Tensor], float] | None = None,
                 config_noise: float = 0.0, seed: int | None = None, box=None):
        o = "AnalyticLane"
        self.box = box
        self.dim = 2 if box is None else box.dim
        self.bounds = _real(o, "bounds", bounds, low=0.0, low_open=True)
        self.config_noise = _real(o, "config_noise", config_noise, low=0.0)
        if j_fn is not None and not callable(j_fn):
            raise ValueError(f"{o}.j_fn: must be callable or None, got {j_fn!r}")
        if j_fn is None:
            j_fn = self.distance_to_start if box is None else self.distance_to_center
        self.j_fn = j_fn
        self._gen = torch.Generator()
        # Unseeded: from torch's global generator (torch.manual_seed repeats runs).
        self._gen.manual_seed(_int(o, "seed", seed, 0) if seed is not None
                              else int(torch.randint(2**62, ())))
        self.target = torch.zeros(self.dim, dtype=torch.float64)
        self.frames_trained = 0

    @staticmethod
    def distance_to_start(target: Tensor) -> float:
        """Default J: minus the distance from the fingertip's start to the target."""
        start = torch.tensor(FINGERTIP_START, dtype=torch.float64)
        return -float(torch.linalg.vector_norm(target.to(torch.float64) - start))

    def distance_to_center(self, theta: Tensor) -> float:
        """Default J of a box: minus the distance to its center, in half-widths."""
        z = self.box.normalize(theta.to(torch.float64))
        return -float(torch.linalg.vector_norm(z))

    def _clip(self, xy: Tensor) -> Tensor:
        return _clip_box(xy, self.bounds) if self.box is None else self.box.clip(xy)

    def configure(self, target: Tensor) -> Tensor:
        if self.box is None:
            xy = torch.as_tensor(check_xy(target, "target"))
        else:
            xy = self.box.check(self.box.clip(torch.as_tensor(target, dtype=torch.float64)),
                                "target").reshape(self.dim)
        xy = self._clip(xy)
        if self.config_noise > 0:
            xy = xy + self.config_noise * torch.randn(self.dim, generator=self._gen, dtype=xy.dtype)
        self.target = xy
        return xy.clone()

    def train(self, frames: int) -> dict:
        frames = _int("AnalyticLane.train", "frames", frames, 0)
        self.frames_trained += frames
        return {"frames": frames}

    def evaluate(self) -> float:
        return float(self.j_fn(self.target.clone()))

    def evaluate_at(self, targets: Tensor) -> Tensor:
        """J at each target ``[n, d]`` (clipped to the box, no noise), ``[n]``."""
        xy = self._clip(torch.as_tensor(targets, dtype=torch.float64).reshape(-1, self.dim))
        return torch.tensor([float(self.j_fn(t)) for t in xy], dtype=torch.float64)


# ------------------------------------------------------------------------ tabular
def grid_points(n: int, bounds: float) -> Tensor:
    """The ``n x n`` grid over [-bounds, bounds]^2, ``[n*n, 2]`` float64, x-major."""
    n = _int("grid_points", "n", n, 2)
    bounds = _real("grid_points", "bounds", bounds, low=0.0, low_open=True)
    axis = torch.linspace(-bounds, bounds, n, dtype=torch.float64)
    gx, gy = torch.meshgrid(axis, axis, indexing="ij")
    return torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1)


def reacher_grid_mdp(n: int = 5, bounds: float = 0.25, reach: tuple[float, float] = (0.0, 0.21),
                     slip: float = 0.1, gamma: float = 0.9, start: tuple[float, float] | None = None):
    """A finite stand-in for configurable Reacher: one lower-level MDP per grid target.

    The fingertip lives on the cells of the ``n x n`` grid over the box; cells
    whose distance to the arm's base lies outside ``reach`` cannot be entered
    (the arm's reach is about 0.21, so the box's corners are out of reach).
    Actions: stay, +x, -x, +y, -y; a move into an unreachable cell, or a slip
    (probability ``slip``), leaves the fingertip where it is. Reward: minus the
    fingertip-target distance, as Reacher's dense reward. mu0: uniform over
    the reachable cells, or with ``start`` a point mass on the reachable cell
    nearest it (``start=FINGERTIP_START``: where Reacher's fingertip starts).
    Configuration m puts the target on grid point m; the kernel is the same for
    every target, the reward differs.

    Returns:
        ``(kernels [m, S, A, S], r [m, S, A], mu0 [S], points [m, 2])`` with
        ``m = S = n * n``, float64.
    """
    o = "reacher_grid_mdp"
    points = grid_points(n, bounds)
    r_lo = _real(o, "reach[0]", reach[0], low=0.0)
    r_hi = _real(o, "reach[1]", reach[1], low=r_lo, low_open=True)
    slip = _real(o, "slip", slip, low=0.0, high=1.0)
    _real(o, "gamma", gamma, low=0.0, high=1.0, high_open=True)
    S = points.shape[0]
    radius = torch.linalg.vector_norm(points, dim=-1)
    reachable = (radius >= r_lo - 1e-12) & (radius <= r_hi + 1e-12)
    if not bool(reachable.any()):
        raise ValueError(f"{o}: no grid cell lies within reach={reach} (n={n}, bounds={bounds})")
    ix = torch.arange(S) // n
    iy = torch.arange(S) % n
    moves = [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)]
    A = len(moves)
    P = torch.zeros(S, A, S, dtype=torch.float64)
    for a, (dx, dy) in enumerate(moves):
        jx, jy = ix + dx, iy + dy
        inside = (jx >= 0) & (jx < n) & (jy >= 0) & (jy < n)
        dest = torch.where(inside, jx.clamp(0, n - 1) * n + jy.clamp(0, n - 1), torch.arange(S))
        ok = inside & reachable[dest] & reachable
        dest = torch.where(ok, dest, torch.arange(S))
        p_move = torch.where(ok, 1.0 - slip, 0.0).to(torch.float64)
        P[torch.arange(S), a, dest] += p_move
        P[torch.arange(S), a, torch.arange(S)] += 1.0 - p_move
    dist = torch.cdist(points, points)  # [target m, fingertip s]
    r = (-dist).unsqueeze(-1).expand(S, S, A).contiguous()
    kernels = P.unsqueeze(0).expand(S, S, A, S)
    if start is None:
        mu0 = reachable.to(torch.float64) / reachable.sum()
    else:
        xy = torch.as_tensor(check_xy(start, "start"))
        cells = torch.nonzero(reachable).flatten()
        cell = int(cells[nearest(points[cells], xy)])
        mu0 = torch.zeros(S, dtype=torch.float64)
        mu0[cell] = 1.0
    return kernels, r, mu0, points


class TabularLane:
    """J from exact lower-level value iteration on a finite configurable MDP.

    Args:
        points: the configurations' targets ``[m, 2]``.
        returns: J per configuration ``[m]`` (e.g. ``lower_level_vi(...).returns``).
        bounds: targets are clipped to [-bounds, bounds]^2 before snapping.

    ``configure`` snaps a target to the nearest point (its realized target);
    ``train`` is a no-op (J is exact at once); ``evaluate`` returns J of the
    current point. Build the Reacher-like instance with :meth:`reacher_grid`.
    """

    def __init__(self, points: Tensor, returns: Tensor, bounds: float = 0.25):
        o = "TabularLane"
        points = torch.as_tensor(points, dtype=torch.float64)
        returns = torch.as_tensor(returns, dtype=torch.float64)
        if points.ndim != 2 or points.shape[-1] != 2 or points.shape[0] < 1:
            raise ValueError(f"{o}.points: must have shape [m, 2], got {list(points.shape)}")
        if returns.shape != (points.shape[0],):
            raise ValueError(f"{o}.returns: must have shape [{points.shape[0]}], got "
                             f"{list(returns.shape)}")
        for name, t in (("points", points), ("returns", returns)):
            if not bool(torch.isfinite(t).all()):
                raise ValueError(f"{o}.{name}: must be finite, got {t.tolist()}")
        self.bounds = _real(o, "bounds", bounds, low=0.0, low_open=True)
        self.points = points
        self.returns = returns
        self.index = 0
        self.frames_trained = 0
        # The LowerLevelResult and the MDP it solved, when built by reacher_grid.
        self.lower = None
        self.mdp: dict | None = None

    @classmethod
    def reacher_grid(cls, n: int = 5, bounds: float = 0.25, gamma: float = 0.9,
                     slip: float = 0.1, reach: tuple[float, float] = (0.0, 0.21),
                     iters: int = 1000, tol: float = 1e-10,
                     start: tuple[float, float] | None = None) -> TabularLane:
        """The lane of :func:`reacher_grid_mdp`, solved by ``lower_level_vi``.

        ``gamma = 1 - 1 / reacher.max_episode_steps`` (0.98 for Reacher's 50 frames) with
        ``start=FINGERTIP_START`` gives J on the scale of a Reacher episode's return: an
        effective horizon of 50 steps of -distance from where the fingertip starts
        (:func:`reacher_episode_lane`)."""
        kernels, r, mu0, points = reacher_grid_mdp(n, bounds, reach, slip, gamma, start)
        lower = lower_level_vi(kernels, r, gamma, iters, mu0=mu0, tol=tol)
        lane = cls(points, lower.returns, bounds=bounds)
        lane.lower = lower
        lane.mdp = dict(kernels=kernels, r=r, mu0=mu0, gamma=gamma)
        return lane

    def snap(self, target) -> int:
        """Index of the configuration nearest ``target`` (after clipping to the box)."""
        xy = _clip_box(torch.as_tensor(check_xy(target, "target")), self.bounds)
        return int(nearest(self.points, xy))

    def configure(self, target: Tensor) -> Tensor:
        self.index = self.snap(target)
        return self.points[self.index].clone()

    def train(self, frames: int) -> dict:
        frames = _int("TabularLane.train", "frames", frames, 0)
        self.frames_trained += frames
        return {"frames": frames}

    def evaluate(self) -> float:
        return float(self.returns[self.index])

    def evaluate_at(self, targets: Tensor) -> Tensor:
        """J of the configuration nearest each target ``[n, 2]``, ``[n]``."""
        xy = _clip_box(torch.as_tensor(targets, dtype=torch.float64).reshape(-1, 2), self.bounds)
        return self.returns[nearest(self.points, xy)]


def reacher_episode_lane(n: int, bounds: float = 0.25, max_episode_steps: int = 50,
                           tol: float = 1e-12) -> TabularLane:
    """The exact J landscape of :func:`reacher_grid_mdp` on the scale of a Reacher episode.

    The fingertip starts at :data:`FINGERTIP_START` and J is the optimal discounted sum of
    -distance with ``gamma = 1 - 1 / max_episode_steps``: the weights sum to
    ``max_episode_steps``, as those of one Reacher episode's undiscounted return do. This
    is the stand-in used to size ``upper.lambda_cost`` against J (docs/bilevel.md, "The
    change cost"). Same values as ``TabularLane.reacher_grid(n, bounds, gamma,
    start=FINGERTIP_START)``, solved faster: the kernel is the same for every target, so
    one value-iteration sweep of all targets is one matrix product.
    """
    o = "reacher_episode_lane"
    steps = _int(o, "max_episode_steps", max_episode_steps, 2)
    tol = _real(o, "tol", tol, low=0.0, low_open=True)
    gamma = 1.0 - 1.0 / steps
    kernels, r, mu0, points = reacher_grid_mdp(n, bounds, gamma=gamma, start=FINGERTIP_START)
    m, S, A = r.shape
    PT = kernels[0].reshape(S * A, S).T  # [S, S*A], shared by every configuration
    rc = r.reshape(m, S * A)
    V = torch.zeros(m, S, dtype=torch.float64)
    # Value iteration contracts by gamma: this many sweeps bring the error below tol.
    sweeps = int(math.log(tol * (1 - gamma) / (float(r.abs().max()) + 1e-300)) / math.log(gamma)) + 2
    for _ in range(sweeps):
        V_new = torch.addmm(rc, V, PT, alpha=gamma).view(m, S, A).amax(-1)
        done = float((V_new - V).abs().max()) <= tol * (1 - gamma)
        V = V_new
        if done:
            break
    return TabularLane(points, V @ mu0, bounds=bounds)
