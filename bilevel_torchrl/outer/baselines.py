"""Baseline configurators run by the same nested trainer as PPO.

Each has the configurator interface: ``act(td, deterministic=False)`` writes
``action`` ``[L, d]`` into ``td`` (which holds ``observation``, ``target``
``[L, d]``, the realized configuration, and ``step`` ``[L]``), ``update(batch)`` learns (a no-op here),
``state_dict()`` / ``load_state_dict()``, and ``learns`` tells whether updates
do anything.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase


class FixedConfigurator:
    """delta = 0: the configuration never changes."""

    learns = False

    def act(self, td: TensorDictBase, deterministic: bool = False) -> TensorDictBase:
        td.set("action", torch.zeros_like(td.get("target"), dtype=torch.float32))
        return td

    def update(self, batch) -> dict:
        return {}

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class RandomConfigurator(FixedConfigurator):
    """Shifts drawn uniformly from [-max_shift, max_shift]^d (``max_shift``: a number, or
    one per dimension)."""

    def __init__(self, max_shift, seed: int = 0):
        self.max_shift = float(max_shift) if isinstance(max_shift, int | float) else \
            torch.as_tensor(max_shift, dtype=torch.float32)
        self.gen = torch.Generator().manual_seed(int(seed))

    def act(self, td: TensorDictBase, deterministic: bool = False) -> TensorDictBase:
        u = torch.rand(*td.batch_size, td.get("target").shape[-1], generator=self.gen)
        td.set("action", (2 * u - 1) * self.max_shift)
        return td

    def state_dict(self) -> dict:
        return {"gen": self.gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.gen.set_state(state["gen"])
