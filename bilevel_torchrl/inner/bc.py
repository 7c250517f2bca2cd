"""Behaviour cloning (BC) warm start of the actor from offline data (seed 001).

The seed warm-starts SAC with BC under an l2 loss on the same batch data
that the Monte-Carlo heuristic is fitted to. Here the loss is the squared
error between the actor's deterministic action (the squashed mean of its
TanhNormal) and the data's action.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


def squashed_mean(actor_net: nn.Module, obs: Tensor, low: Tensor, high: Tensor) -> Tensor:
    """The deterministic action ``mid + half * tanh(loc)`` of a (loc, scale) actor net."""
    loc, _ = actor_net(obs)
    return (high + low) / 2 + (high - low) / 2 * torch.tanh(loc)


def behavior_clone(
    actor_net: nn.Module,
    obs: Tensor,
    actions: Tensor,
    low: Tensor,
    high: Tensor,
    *,
    epochs: int = 10,
    lr: float = 1e-3,
    batch_size: int = 256,
    generator: torch.Generator | None = None,
) -> list[float]:
    """Fit ``actor_net``'s deterministic action to ``actions`` (l2); returns per-epoch losses.

    Actions outside the open interval (low, high) are clipped slightly inside
    it, where tanh can reach them.
    """
    if obs.shape[0] != actions.shape[0] or obs.shape[0] == 0:
        raise ValueError(
            f"obs/actions: need equal, non-zero lengths, got {obs.shape[0]} and {actions.shape[0]}"
        )
    for name, v in (("epochs", epochs), ("batch_size", batch_size)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name}: must be an int >= 1, got {v!r}")
    if not lr > 0:
        raise ValueError(f"lr: must be > 0, got {lr!r}")
    dev = next(actor_net.parameters()).device
    obs, actions = obs.to(dev).float(), actions.to(dev).float()
    low, high = low.to(dev), high.to(dev)
    margin = (high - low) * 1e-3
    actions = torch.maximum(torch.minimum(actions, high - margin), low + margin)
    opt = torch.optim.Adam(actor_net.parameters(), lr=lr)
    losses = []
    for _ in range(epochs):
        perm = torch.randperm(obs.shape[0], generator=generator).to(dev)
        total = 0.0
        for i in range(0, obs.shape[0], batch_size):
            idx = perm[i : i + batch_size]
            loss = (squashed_mean(actor_net, obs[idx], low, high) - actions[idx]).pow(2).sum(-1)
            loss = loss.mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.item() * idx.numel()
        losses.append(total / obs.shape[0])
    return losses
