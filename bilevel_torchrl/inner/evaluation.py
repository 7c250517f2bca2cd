"""What the inner learner's evaluation rollouts share: which steps of a rollout belong to
each sub-env's first episode. A rollout of ``T`` steps goes on past an episode's end (the
env resets the sub-env), and what follows is another episode's."""

from __future__ import annotations

import torch
from torch import Tensor
from torchrl.envs import ExplorationType, set_exploration_type


def first_episode_mask(done: Tensor) -> Tensor:
    """``[..., T]`` bool: True at the steps of each row's first episode (up to and including
    its first ``done``; every step when it has none)."""
    d = done.long()
    return (d.cumsum(-1) - d) == 0


@torch.no_grad()
def evaluate_learner(learner, episodes: int) -> dict[str, float]:
    """Mean undiscounted return of ``episodes`` deterministic episodes of a ``SACLearner``.

    Also ``success_rate`` (fingertip within ``success_radius`` of the target at the
    episode's last step, the sparse-Reacher criterion) and ``reach_rate`` (within it at any
    step), unless the learner has no ``distance_fn``; and ``length``, the mean episode
    length. An episode ends at its first ``done`` or after ``max_episode_steps``. Uses the
    evaluation env, so the training env's episodes are not cut.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes: must be an int >= 1, got {episodes!r}")
    rets, succ, reach, lengths = [], [], [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        while sum(r.numel() for r in rets) < episodes:
            td = learner.eval_env.rollout(learner.max_episode_steps, learner.actor,
                                          break_when_any_done=False)
            if td.ndim == 1:
                td = td.unsqueeze(0)
            reward = td.get(("next", "reward")).squeeze(-1).float()
            done = td.get(("next", "done")).squeeze(-1)
            # Only the first episode of each sub-env counts: mask what follows its end.
            before = first_episode_mask(done)
            rets.append((reward * before).sum(-1))
            lengths.append(before.sum(-1).float())
            if learner.distance_fn is None:
                continue
            dist = learner.distance_fn(td.get(("next", "observation")))
            ok = dist <= learner.success_radius
            last = torch.where(done.any(-1), done.float().argmax(-1),
                               torch.full_like(done[:, 0], done.shape[-1] - 1,
                                               dtype=torch.long))
            succ.append(ok.gather(-1, last.unsqueeze(-1)).squeeze(-1))
            reach.append((ok & before).any(-1))
    r = torch.cat(rets)[:episodes]
    out = {
        "return": float(r.mean()),
        "return_std": float(r.std()) if r.numel() > 1 else 0.0,
        "length": float(torch.cat(lengths)[:episodes].mean()),
        "episodes": int(r.numel()),
    }
    if succ:
        out["success_rate"] = float(torch.cat(succ)[:episodes].float().mean())
        out["reach_rate"] = float(torch.cat(reach)[:episodes].float().mean())
    return out
