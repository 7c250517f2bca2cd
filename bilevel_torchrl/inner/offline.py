"""Offline data from saved behaviour policies: what the ``mc`` heuristic and BC read.

``collect`` rolls each policy stochastically (as a behaviour policy) for a number of
frames and keeps, per visited state, the discounted return-to-go along its own
trajectory; the last, unfinished episode of each policy is dropped. The result is the
dict that ``scripts/collect_offline.py`` writes and ``hurl.load_offline`` reads:
``observation``, ``action``, ``reward``, ``done``, ``mc_return``, ``policy_index``,
``gamma``.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Callable

import torch
from tensordict import TensorDict
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from ..checkpoint import load_any
from .config import SACConfig
from .hurl import discounted_returns
from .networks import make_actor, make_actor_net


def policy_files(paths: list[str]) -> list[str]:
    """Checkpoint files named directly or found in folders, in sorted order."""
    out = []
    for p in paths:
        if os.path.isdir(p):
            out += sorted(glob.glob(os.path.join(p, "*.pt")))
        elif os.path.isfile(p):
            out.append(p)
        else:
            raise ValueError(f"--policies: no file or folder at {p!r}")
    if not out:
        raise ValueError(f"--policies: no .pt files in {paths!r}")
    return out


def load_actor(path: str, env: EnvBase):
    """The TanhNormal actor of a ``train_sac.py`` checkpoint or policy snapshot, for ``env``."""
    sd = load_any(path)
    cfg = SACConfig.from_dict(sd["config"])
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    net = make_actor_net(obs_dim, act_dim, cfg.actor_hidden, cfg.activation, "cpu")
    try:
        net.load_state_dict(sd["actor"])
    except RuntimeError as err:
        raise ValueError(f"--policies: {path!r} is a policy of another env (obs dim "
                         f"{obs_dim}, action dim {act_dim} here): {str(err).splitlines()[0]}"
                         ) from None
    return make_actor(net, env.action_spec[0])


@torch.no_grad()
def collect(paths: list[str], make_env: Callable[[int], EnvBase], frames_per_policy: int,
            gamma: float, seed: int) -> dict:
    """Roll every policy in ``paths`` for ``frames_per_policy`` frames on ``make_env(seed)``
    (one sub-env) and return the offline data dict."""
    if frames_per_policy < 1:
        raise ValueError(f"frames_per_policy: must be >= 1, got {frames_per_policy}")
    if not 0 <= gamma < 1:
        raise ValueError(f"gamma: must be in [0, 1), got {gamma}")
    torch.manual_seed(seed)  # the behaviour policies' action noise
    env = make_env(seed)
    chunks = []
    for i, path in enumerate(paths):
        actor = load_actor(path, env)
        steps = -(-frames_per_policy // env.batch_size[0])
        with set_exploration_type(ExplorationType.RANDOM):
            td = env.rollout(steps, actor, break_when_any_done=False)
        td = td.reshape(-1) if td.ndim == 1 else td[0]
        done = td["next", "done"].reshape(-1)
        reward = td["next", "reward"].reshape(-1)
        ends = torch.nonzero(done).flatten()
        if ends.numel() == 0:
            continue
        keep = int(ends[-1]) + 1  # drop the unfinished last episode
        g = discounted_returns(reward[:keep], done[:keep], gamma)
        chunks.append(TensorDict({
            "observation": td["observation"][:keep],
            "action": td["action"][:keep],
            "reward": reward[:keep],
            "done": done[:keep],
            "mc_return": g,
            "policy_index": torch.full((keep,), i, dtype=torch.long),
        }, batch_size=[keep]))
    env.close()
    if not chunks:
        raise ValueError("--frames-per-policy: too few frames to finish any episode")
    data = torch.cat(chunks)
    out = {k: data[k] for k in data.keys()}
    out["gamma"] = torch.tensor(gamma)
    return out
