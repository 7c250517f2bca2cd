"""Numerical guards: a NaN or inf stops the run with a clear message (or is skipped)."""

from __future__ import annotations

import math

import torch


class NonFiniteError(RuntimeError):
    """A NaN or inf in a loss, an observation, a reward or J. ``names_last_good``: the message
    already names the run's last good checkpoint (raised where a checkpoint was refused)."""

    def __init__(self, *args, names_last_good: bool = False):
        super().__init__(*args)
        self.names_last_good = names_last_good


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


def nonfinite_entries(state, prefix: str = "", skip: tuple[str, ...] = ()) -> list[str]:
    """The names of the floating tensors in a (nested) state dict that hold NaN or inf: what
    must never be saved as a good checkpoint. Entries named in ``skip`` are not read."""
    out = []
    items = state.items() if isinstance(state, dict) else enumerate(state) \
        if isinstance(state, list | tuple) else ()
    for k, val in items:
        name = f"{prefix}{k}"
        if k in skip:
            continue
        if isinstance(val, torch.Tensor):
            if val.is_floating_point() and not bool(torch.isfinite(val).all()):
                out.append(name)
        elif isinstance(val, dict | list | tuple):
            out += nonfinite_entries(val, name + ".", skip)
    return out
