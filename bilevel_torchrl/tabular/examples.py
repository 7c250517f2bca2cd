"""Example bi-level configurable MDPs: random (Dirichlet) instances and a gridworld
whose model-changing actions move the goal at a cost."""

from __future__ import annotations

import torch

from ._checks import check_discount, check_iters, check_nonnegative, check_unit_interval
from .bilevel import BilevelMDP


def random_bilevel_mdp(m: int = 8, S: int = 6, A: int = 3, B: int = 3, gamma: float = 0.9,
                       lam: float = 0.8, cost_scale: float = 0.5, concentration: float = 1.0,
                       seed: int = 0, dtype=torch.float64) -> BilevelMDP:
    """A random bi-level MDP: Dirichlet kernels P and Q, rewards in [0, 1], costs in [0, cost_scale].

    Shift 0 is free (C = 0), as "leave the configuration alone" is in practice.
    """
    for name, v in (("m", m), ("S", S), ("A", A), ("B", B)):
        check_iters(v, name, allow_zero=False)
    check_discount(gamma, "gamma")
    check_discount(lam, "lam")
    check_nonnegative(cost_scale, "cost_scale")
    if concentration <= 0:
        raise ValueError(f"concentration: must be > 0, got {concentration}")
    gen = torch.Generator().manual_seed(seed)

    def dirichlet(shape):
        # Exponential(1) normalised is Dirichlet(1); a power sharpens or flattens it.
        u = torch.rand(shape, generator=gen, dtype=torch.float64).clamp_min(1e-300)
        e = (-torch.log(u)) ** (1.0 / concentration)
        return (e / e.sum(-1, keepdim=True)).to(dtype)

    kernels = dirichlet((m, S, A, S))
    r = torch.rand(S, A, generator=gen, dtype=torch.float64).to(dtype)
    Q = dirichlet((m, B, m))
    cost = cost_scale * torch.rand(m, B, generator=gen, dtype=torch.float64).to(dtype)
    cost[:, 0] = 0.0
    return BilevelMDP(kernels=kernels, r=r, gamma=gamma, Q=Q, lam=lam, cost=cost,
                      names=[f"P{i}" for i in range(m)])


#: Goal moves of the gridworld's configurator: (d_row, d_col).
GRID_SHIFTS = {"stay": (0, 0), "up": (-1, 0), "down": (1, 0), "left": (0, -1), "right": (0, 1)}
#: Agent moves of the lower level.
GRID_MOVES = [(-1, 0), (1, 0), (0, -1), (0, 1)]


def configurable_gridworld(size: int = 5, slip: float = 0.1, gamma: float = 0.9,
                           lam: float = 0.8, cost_per_move: float = 0.5,
                           config_noise: float = 0.0, walls=((1, 2), (2, 2), (3, 2)),
                           dtype=torch.float64) -> BilevelMDP:
    """A size x size gridworld whose configurations are goal cells.

    Lower level: the agent moves up/down/left/right; with probability ``slip`` it
    moves in a uniformly random direction instead; walls and the border block
    moves. The goal is absorbing and pays 1 per step, so J (uniform mu0) is
    high for goals that most start cells reach quickly.

    Upper level: a configuration is a free goal cell; the configurator moves the
    goal one cell (or leaves it) at cost ``cost_per_move * ||shift||_2``. With
    ``config_noise`` the realized shift is, with that probability, a uniformly
    random one of the five: a stochastic upper kernel Q, which the upper VI solves
    exactly (it is not the lemmas' delta_c, a TV bound between lower kernels);
    without it Q is deterministic and stored as indices.
    """
    check_iters(size, "size", allow_zero=False)
    slip = check_unit_interval(slip, "slip")
    config_noise = check_unit_interval(config_noise, "config_noise")
    check_nonnegative(cost_per_move, "cost_per_move")
    walls = {tuple(w) for w in walls}
    for w in walls:
        if not (0 <= w[0] < size and 0 <= w[1] < size):
            raise ValueError(f"walls: cell {w} is outside the {size}x{size} grid")
    cells = [(i, j) for i in range(size) for j in range(size) if (i, j) not in walls]
    if len(cells) < 2:
        raise ValueError(f"walls: leave at least two free cells, got {len(cells)}")
    index = {c: k for k, c in enumerate(cells)}
    S, A = len(cells), len(GRID_MOVES)

    def step(cell, d):
        nxt = (cell[0] + d[0], cell[1] + d[1])
        return nxt if nxt in index else cell

    base = torch.zeros(S, A, S, dtype=torch.float64)
    for s, c in enumerate(cells):
        for a, d in enumerate(GRID_MOVES):
            base[s, a, index[step(c, d)]] += 1.0 - slip
            for d2 in GRID_MOVES:
                base[s, a, index[step(c, d2)]] += slip / A
    m = S  # one configuration per free goal cell
    kernels = base.expand(m, S, A, S).clone()
    r = torch.zeros(m, S, A, dtype=torch.float64)
    for g in range(m):
        kernels[g, g] = 0.0
        kernels[g, g, :, g] = 1.0
        r[g, g, :] = 1.0
    shifts = list(GRID_SHIFTS.values())
    nxt = torch.tensor([[index[step(c, d)] for d in shifts] for c in cells], dtype=torch.long)
    cost = torch.tensor([[cost_per_move * (d[0] ** 2 + d[1] ** 2) ** 0.5 for d in shifts]] * m,
                        dtype=torch.float64)
    if config_noise > 0:
        onehot = torch.nn.functional.one_hot(nxt, m).to(torch.float64)
        Q = (1 - config_noise) * onehot + config_noise * onehot.mean(1, keepdim=True)
        Q = Q.to(dtype)
    else:
        Q = nxt
    return BilevelMDP(kernels=kernels.to(dtype), r=r.to(dtype), gamma=gamma, Q=Q, lam=lam,
                      cost=cost.to(dtype), names=[f"{c[0]},{c[1]}" for c in cells],
                      info={"size": size, "cells": cells, "walls": sorted(walls),
                            "shift_names": list(GRID_SHIFTS), "shifts": shifts})
