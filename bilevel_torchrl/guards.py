"""Numerical guards: a NaN or inf stops the run with a clear message (or is skipped)."""

from __future__ import annotations

import math

import torch


class NonFiniteError(RuntimeError):
    """A NaN or inf in a loss, an observation, a reward or J."""


def check_finite(where: str, **values) -> None:
    """Raise :class:`NonFiniteError` naming every non-finite value (scalars or tensors)."""
    bad = []
    for name, val in values.items():
        if isinstance(val, torch.Tensor):
            if not bool(torch.isfinite(val).all()):
                bad.append(f"{name}={val.detach().flatten()[~torch.isfinite(val.detach().flatten())][:4].tolist()}")
        elif isinstance(val, int | float) and not math.isfinite(val):
            bad.append(f"{name}={val}")
    if bad:
        raise NonFiniteError(f"{where}: non-finite " + ", ".join(bad))
