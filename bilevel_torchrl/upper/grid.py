"""The finite upper MDP of a grid of configurations: what the upper MDP does to a grid
point for each shift of a finite shift set, as the inputs of exact upper-level value
iteration (``tabular.upper_level_vi``; the grid oracle, ``outer.GridOracle``, solves it)."""

from __future__ import annotations

import torch
from torch import Tensor

from .. import _validate as v
from ..box import nearest
from ..objective import change_cost, next_target


def _real(name: str, value, **bounds) -> float:
    return v.real(f"grid_upper_mdp.{name}", value, **bounds)


def grid_upper_mdp(points: Tensor, shifts: Tensor, lambda_cost: float, bounds: float | None = None,
                   max_shift: float | None = None, box=None) -> tuple[Tensor, Tensor]:
    """The finite upper MDP that the upper MDP with a tabular lower level realizes on a grid.

    From configuration i, shift b moves the target to ``clip(points[i] +
    shifts[b])`` snapped to the nearest point (what the env does with the
    action ``shifts[b]``: ``objective.next_target``), at cost
    ``lambda_cost * ||applied shift||_2``; with ``max_shift`` the shifts are first
    clipped to [-max_shift, max_shift]^d as the env clips actions. ``points`` ``[m, d]``
    and ``shifts`` ``[B, d]`` have any d; with ``box`` (a ``box.ConfigBox``) its step
    (bounds, max_shift) and its weighted cost replace ``bounds`` and ``max_shift``.

    Returns:
        ``(Q [m, B] long, cost [m, B])``: the deterministic next-configuration
        indices and C(P, b), ready for ``upper_reward`` / ``upper_level_vi``.
    """
    o = "grid_upper_mdp"
    points = torch.as_tensor(points, dtype=torch.float64)
    shifts = torch.as_tensor(shifts, dtype=torch.float64)
    if points.ndim != 2 or points.shape[0] < 1:
        raise ValueError(f"{o}.points: must have shape [m, d], got {list(points.shape)}")
    d = points.shape[-1]
    if shifts.ndim != 2 or shifts.shape[-1] != d:
        raise ValueError(f"{o}.shifts: must have shape [B, {d}], got {list(shifts.shape)}")
    if not bool(torch.isfinite(shifts).all()):
        raise ValueError(f"{o}.shifts: must be finite, got {shifts.tolist()}")
    lambda_cost = _real("lambda_cost", lambda_cost, low=0.0)
    m, B = points.shape[0], shifts.shape[0]
    src, sh = points[:, None, :].expand(m, B, d), shifts[None].expand(m, B, d)
    if box is not None:
        if box.dim != d:
            raise ValueError(f"{o}.box: has {box.dim} dimensions, the points {d}")
        requested, applied = box.step(src, sh)
        return nearest(points, requested), box.cost(applied, lambda_cost).contiguous()
    bounds = _real("bounds", bounds, low=0.0, low_open=True)
    limit = float("inf") if max_shift is None else _real("max_shift", max_shift, low=0.0)
    requested, applied = next_target(src, sh, limit, bounds)
    return nearest(points, requested), change_cost(applied, lambda_cost).contiguous()
