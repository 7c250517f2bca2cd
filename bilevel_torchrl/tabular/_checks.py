"""Input validation shared by the tabular functions.

Every check raises ``ValueError`` naming the argument and the offending value
before any computation starts.
"""

from __future__ import annotations

import math
from numbers import Real

import torch
from torch import Tensor

#: Tolerance on ``sum(p) == 1`` for probability vectors.
PROB_ATOL = 1e-6


def as_float_tensor(x, name: str, dtype: torch.dtype | None = None, device=None) -> Tensor:
    """Convert ``x`` to a floating tensor (float64 unless ``x`` already floats)."""
    if isinstance(x, Tensor):
        t = x
        if not torch.is_floating_point(t):
            t = t.to(torch.float64)
    else:
        try:
            t = torch.as_tensor(x, dtype=torch.float64)
        except (TypeError, ValueError, RuntimeError) as err:
            raise ValueError(f"{name}: cannot be read as a tensor ({err})") from None
    if dtype is not None:
        t = t.to(dtype)
    if device is not None:
        t = t.to(device)
    check_finite(t, name)
    return t


def check_finite(t: Tensor, name: str) -> None:
    if not bool(torch.isfinite(t).all()):
        bad = t[~torch.isfinite(t)].flatten()[0].item()
        raise ValueError(f"{name}: must be finite, found {bad}")


def check_discount(value, name: str) -> float:
    """A discount factor in [0, 1)."""
    if isinstance(value, Tensor):
        if value.numel() != 1:
            raise ValueError(f"{name}: must be a scalar, got shape {tuple(value.shape)}")
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name}: must be a real number in [0, 1), got {value!r}")
    value = float(value)
    if math.isnan(value) or not 0.0 <= value < 1.0:
        raise ValueError(f"{name}: must be in [0, 1), got {value}")
    return value


def check_unit_interval(value, name: str) -> float:
    """A mixing coefficient in [0, 1] (closed)."""
    if isinstance(value, Tensor):
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name}: must be a real number in [0, 1], got {value!r}")
    value = float(value)
    if math.isnan(value) or not 0.0 <= value <= 1.0:
        raise ValueError(f"{name}: must be in [0, 1], got {value}")
    return value


def check_nonnegative(value, name: str) -> float:
    if isinstance(value, Tensor):
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name}: must be a real number >= 0, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name}: must be finite and >= 0, got {value}")
    return value


def check_iters(value, name: str, allow_zero: bool = True) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name}: must be an int, got {value!r}")
    low = 0 if allow_zero else 1
    if value < low:
        raise ValueError(f"{name}: must be >= {low}, got {value}")
    return value


def check_tol(value, name: str = "tol") -> float | None:
    if value is None:
        return None
    value = check_nonnegative(value, name)
    return value


def check_simplex(p: Tensor, name: str, atol: float = PROB_ATOL) -> None:
    """The last dimension of ``p`` holds probability vectors."""
    if bool((p < 0).any()):
        raise ValueError(f"{name}: entries must be >= 0, found {p.min().item()}")
    sums = p.sum(-1)
    err = (sums - 1).abs()
    if bool((err > atol).any()):
        idx = tuple(int(i) for i in torch.nonzero(err > atol)[0])
        raise ValueError(
            f"{name}: rows must sum to 1, the row at index {idx} sums to {sums[idx].item():.6g}"
        )


def check_kernel(P, name: str, dtype=None, device=None) -> Tensor:
    """A transition kernel ``[..., S, A, S]`` whose rows are distributions."""
    P = as_float_tensor(P, name, dtype, device)
    if P.ndim < 3:
        raise ValueError(f"{name}: must have shape [..., S, A, S], got {tuple(P.shape)}")
    if P.shape[-1] != P.shape[-3]:
        raise ValueError(
            f"{name}: first and last state dimensions differ, shape {tuple(P.shape)}"
        )
    check_simplex(P, name)
    return P


def check_shape(t: Tensor, name: str, shapes: list[tuple[int, ...]]) -> None:
    if tuple(t.shape) not in [tuple(s) for s in shapes]:
        want = " or ".join(str(list(s)) for s in shapes)
        raise ValueError(f"{name}: expected shape {want}, got {list(t.shape)}")
