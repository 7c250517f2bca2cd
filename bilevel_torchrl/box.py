"""The upper level's configuration space: a box of d configuration parameters.

Seed 000's configuration P is here a vector theta in the box ``[low, high]`` (d dims:
Reacher's target (x, y), or any model parameters of a ``envs.config_space.ConfigSpace``).
A :class:`ConfigBox` is everything the upper level needs to know of it:

- the step: ``requested = clip(theta + clip(b, -max_shift, max_shift), low, high)``;
- the cost of a change ``C(b) = lambda_cost * ||w * b||_2`` (``weights`` w put the
  dimensions' units on one scale; None is w = 1);
- the configurator's view of theta, ``(theta - center) / half_width`` in [-1, 1]^d;
- uniform reset draws, the grid oracle's grid of configurations and its shift set.

Reacher's box is :meth:`ConfigBox.symmetric` (``[-bounds, bounds]^2``, one scalar
``max_shift``); in that case every operation is the very one the 2-D code did, so a
seeded Reacher run gives the same numbers.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from . import _validate as v
from .objective import change_cost, next_target

__all__ = ["ConfigBox", "GRID_ORACLE_MAX_DIM", "nearest"]

#: Up to this many dimensions the grid oracle solves the discretized upper MDP exactly
#: (a grid of n^d configurations and 3^d shifts); above it the trainer's reference is the
#: sampling oracle (cross-entropy search), a reference and not an optimum.
GRID_ORACLE_MAX_DIM = 3


def _vector(name: str, value, d: int | None) -> tuple[float, ...]:
    """``value`` as a tuple of finite floats (a scalar is broadcast to ``d``)."""
    if isinstance(value, Tensor):
        value = value.tolist()
    if isinstance(value, int | float) and not isinstance(value, bool):
        if d is None:
            raise ValueError(f"{name}: a scalar needs the dimension, got {value!r}")
        value = [value] * d
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise ValueError(f"{name}: must be a number or a list of numbers, got {value!r}")
    out = tuple(v.real(f"{name}[{i}]", x) for i, x in enumerate(value))
    if d is not None and len(out) != d:
        raise ValueError(f"{name}: must have {d} entries (one per configuration dimension), "
                         f"got {len(out)}: {list(value)!r}")
    if not out:
        raise ValueError(f"{name}: needs at least one entry, got {list(value)!r}")
    return out


class ConfigBox:
    """theta in ``[low, high]`` (``d`` dims), shifts in ``[-max_shift, max_shift]``.

    Args:
        low, high: the box's bounds, ``d`` numbers each (``low < high``).
        max_shift: bound of each component of a shift: a number (every dimension) or ``d``.
        weights: per-dimension weights of the change cost (``d`` numbers >= 0), or None.
        names: the dimensions' names (default ``theta0 .. theta{d-1}``).

    ``symmetric(bounds, max_shift)`` (Reacher's ``[-bounds, bounds]^2``) keeps ``bounds``
    and ``max_shift`` as Python floats, so that the 2-D arithmetic is unchanged.
    """

    def __init__(self, low, high, max_shift, weights=None, names: Sequence[str] | None = None,
                 where: str = "upper"):
        lo = _vector(f"{where}.low", low, None)
        d = len(lo)
        hi = _vector(f"{where}.high", high, d)
        for i, (a, b) in enumerate(zip(lo, hi, strict=True)):
            if not a < b:
                raise ValueError(f"{where}: bounds need low < high in dimension {i}, got "
                                 f"low={a}, high={b}")
        ms = _vector(f"{where}.max_shift", max_shift, d)
        for i, s in enumerate(ms):
            if s <= 0:
                raise ValueError(f"{where}.max_shift[{i}]: must be > 0, got {s}")
        w = None if weights is None else _vector(f"{where}.cost_weights", weights, d)
        if w is not None and any(x < 0 for x in w):
            i = next(i for i, x in enumerate(w) if x < 0)
            raise ValueError(f"{where}.cost_weights[{i}]: must be >= 0, got {w[i]}")
        if names is None:
            names = tuple(f"theta{i}" for i in range(d))
        names = tuple(str(n) for n in names)
        if len(names) != d:
            raise ValueError(f"{where}.names: must have {d} entries, got {list(names)!r}")
        self.dim, self.names = d, names
        self.low = torch.tensor(lo, dtype=torch.float64)
        self.high = torch.tensor(hi, dtype=torch.float64)
        self.max_shift_vec = torch.tensor(ms, dtype=torch.float64)
        self.weights = None if w is None or all(x == 1.0 for x in w) else \
            torch.tensor(w, dtype=torch.float64)
        self.center = (self.low + self.high) / 2
        self.half = (self.high - self.low) / 2
        # Scalars where the box is symmetric with one max_shift (Reacher): the same float
        # arithmetic as before boxes existed.
        sym = bool((self.low == -self.high).all()) and len(set(hi)) == 1
        self.bounds: float | None = hi[0] if sym else None
        self.max_shift: float | Tensor = ms[0] if len(set(ms)) == 1 else self.max_shift_vec

    @classmethod
    def symmetric(cls, bounds: float, max_shift: float, dim: int = 2, weights=None,
                  names: Sequence[str] | None = ("x", "y")) -> ConfigBox:
        """``[-bounds, bounds]^dim`` (Reacher's target box for dim 2)."""
        b = v.real("upper.bounds", bounds, low=0.0, low_open=True)
        names = names if names is not None and len(names) == dim else None
        return cls([-b] * dim, [b] * dim, max_shift, weights, names)

    def __repr__(self) -> str:
        dims = ", ".join(f"{n} in [{a:g}, {b:g}]" for n, a, b in
                         zip(self.names, self.low.tolist(), self.high.tolist(), strict=True))
        return f"ConfigBox({dims}; max_shift={self.max_shift_vec.tolist()})"

    # ------------------------------------------------------------------ helpers
    def _like(self, t: Tensor, x: Tensor) -> Tensor:
        return t.to(dtype=x.dtype, device=x.device)

    def check(self, theta, name: str = "theta") -> Tensor:
        """``theta`` ``[..., d]`` as a finite float64 tensor inside the box, or ValueError."""
        t = torch.as_tensor(theta, dtype=torch.float64)
        if t.ndim < 1 or t.shape[-1] != self.dim:
            raise ValueError(f"{name}: must have shape [..., {self.dim}] {list(self.names)}, "
                             f"got {list(t.shape)}")
        if not bool(torch.isfinite(t).all()):
            raise ValueError(f"{name}: must be finite, got {t.tolist()}")
        out = (t < self.low - 1e-12) | (t > self.high + 1e-12)
        if bool(out.any()):
            i = int(torch.nonzero(out.reshape(-1, self.dim))[0, 1])
            raise ValueError(f"{name}: {self.names[i]} must lie in [{float(self.low[i]):g}, "
                             f"{float(self.high[i]):g}], got {t.tolist()}")
        return t

    # --------------------------------------------------------------- the step
    def clip_shift(self, shift: Tensor) -> Tensor:
        if isinstance(self.max_shift, float):
            return shift.clamp(-self.max_shift, self.max_shift)
        m = self._like(self.max_shift_vec, shift)
        return torch.maximum(torch.minimum(shift, m), -m)

    def clip(self, theta: Tensor) -> Tensor:
        if self.bounds is not None:
            return theta.clamp(-self.bounds, self.bounds)
        return torch.maximum(torch.minimum(theta, self._like(self.high, theta)),
                             self._like(self.low, theta))

    def step(self, theta: Tensor, shift: Tensor) -> tuple[Tensor, Tensor]:
        """``(requested, applied shift)``: the shift clipped to ``max_shift``, then
        ``theta + shift`` clipped to the box."""
        if self.bounds is not None and isinstance(self.max_shift, float):
            return next_target(theta, shift, self.max_shift, self.bounds)
        shift = self.clip_shift(shift)
        return self.clip(theta + shift), shift

    def cost(self, shift: Tensor, lambda_cost: float) -> Tensor:
        """``lambda_cost * ||weights * shift||_2`` over the last dimension."""
        if self.weights is not None:
            shift = shift * self._like(self.weights, shift)
        return change_cost(shift, lambda_cost)

    # --------------------------------------------------------- the observation
    def normalize(self, theta: Tensor) -> Tensor:
        """theta in [-1, 1]^d: ``(theta - center) / half_width``."""
        if self.bounds is not None:
            return theta / self.bounds
        return (theta - self._like(self.center, theta)) / self._like(self.half, theta)

    def uniform(self, n: int, generator: torch.Generator) -> Tensor:
        """``n`` uniform draws over the box, float32 ``[n, d]``."""
        u = torch.rand(n, self.dim, generator=generator) * 2 - 1
        if self.bounds is not None:
            return (u * self.bounds).float()
        return (u * self.half.float() + self.center.float()).float()

    # ------------------------------------------------------- grids (the oracle)
    def grid_sizes(self, n: int = 0) -> tuple[int, ...]:
        """Grid points per axis: ``n`` on every axis, or (0) spacing = ``max_shift`` per
        axis, so that each of the oracle's unit shifts moves one grid cell."""
        n = v.integer("trainer.oracle_grid", n, 0)
        if n == 1:
            raise ValueError("trainer.oracle_grid: must be 0 (auto) or >= 2, got 1")
        if n:
            return (n,) * self.dim
        if self.bounds is not None and isinstance(self.max_shift, float):
            return (int(round(2 * self.bounds / self.max_shift)) + 1,) * self.dim
        width = (self.high - self.low) / self.max_shift_vec
        return tuple(int(round(float(w))) + 1 for w in width)

    def grid(self, sizes: Sequence[int]) -> Tensor:
        """The product grid with ``sizes[i]`` points on axis i, ``[prod(sizes), d]`` float64,
        the first axis slowest (x-major for Reacher)."""
        if len(sizes) != self.dim:
            raise ValueError(f"grid sizes: need {self.dim}, got {list(sizes)}")
        if self.bounds is not None and len(set(sizes)) == 1:
            axis = torch.linspace(-self.bounds, self.bounds, sizes[0], dtype=torch.float64)
            axes = [axis] * self.dim
        else:
            axes = [torch.linspace(float(a), float(b), int(n), dtype=torch.float64)
                    for a, b, n in zip(self.low, self.high, sizes, strict=True)]
        mesh = torch.meshgrid(*axes, indexing="ij")
        return torch.stack([m.reshape(-1) for m in mesh], -1)

    def shift_grid(self, n: int = 3) -> Tensor:
        """The ``n^d`` shifts spanning ``[-max_shift, max_shift]`` per axis, ``[n^d, d]``
        (0 included for odd n), the first axis slowest."""
        axes = [torch.linspace(-float(m), float(m), n, dtype=torch.float64)
                for m in self.max_shift_vec]
        if isinstance(self.max_shift, float):  # one axis for all (the 2-D code's numbers)
            axes = [torch.linspace(-self.max_shift, self.max_shift, n, dtype=torch.float64)] * self.dim
        mesh = torch.meshgrid(*axes, indexing="ij")
        return torch.stack([m.reshape(-1) for m in mesh], -1)


def nearest(points: Tensor, theta: Tensor) -> Tensor:
    """Index of the point of ``points`` ``[m, d]`` nearest each ``theta`` ``[..., d]``
    (lowest index on ties): the grid cell a configuration snaps to. The distances are formed
    for a chunk of ``theta`` at a time, at most :data:`NEAREST_CHUNK` of them, so that a
    fine grid's memory grows with its points rather than with their square."""
    flat = theta.reshape(-1, points.shape[-1]).to(points.dtype)
    rows = max(1, NEAREST_CHUNK // max(1, points.shape[0]))
    out = [torch.cdist(flat[i:i + rows], points).argmin(-1) for i in range(0, len(flat), rows)]
    idx = torch.cat(out) if out else torch.zeros(0, dtype=torch.long)
    return idx.reshape(theta.shape[:-1])


#: The most distances :func:`nearest` holds at once (float64: 128 MiB).
NEAREST_CHUNK = 2**24
