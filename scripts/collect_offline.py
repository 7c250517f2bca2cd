"""Collect offline trajectories from saved policies (for the MC heuristic and BC).

    python scripts/collect_offline.py --policies runs/sac/policies \\
        --frames-per-policy 2000 --gamma 0.99 --out runs/offline.pt [--sparse] [--target X Y]

``--policies`` takes checkpoint files (``ckpt.pt``) and/or folders of policy
snapshots (``train.policy_every`` of ``scripts/train_sac.py``). Each policy acts
stochastically (as a behaviour policy) for ``--frames-per-policy`` frames; the
discounted return-to-go of every visited state is computed along its own
trajectory (the last, unfinished episode of each policy is dropped). The
output file (``torch.save``) holds ``observation``, ``action``, ``reward``,
``done``, ``mc_return``, ``policy_index`` and ``gamma``; it is what
``hurl.mc_path`` and ``train.bc_path`` read.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys

import torch
from tensordict import TensorDict
from torchrl.envs import ExplorationType, set_exploration_type

from bilevel_torchrl.checkpoint import CheckpointError, load_any
from bilevel_torchrl.envs import ReacherConfig, make_reacher_env
from bilevel_torchrl.inner import SACConfig, atomic_save, discounted_returns
from bilevel_torchrl.inner.networks import make_actor, make_actor_net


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


def load_actor(path: str, env):
    """The TanhNormal actor of a checkpoint or policy snapshot."""
    sd = load_any(path)  # a train_sac.py checkpoint or a policy snapshot
    cfg = SACConfig.from_dict(sd["config"])
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    net = make_actor_net(obs_dim, act_dim, cfg.actor_hidden, cfg.activation, "cpu")
    net.load_state_dict(sd["actor"])
    return make_actor(net, env.action_spec[0])


@torch.no_grad()
def collect(paths, frames_per_policy: int, gamma: float, reacher: ReacherConfig, target, seed):
    """Roll every policy and return the offline data dict."""
    env = make_reacher_env(reacher, target=target, seed=seed)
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


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policies", nargs="+", required=True)
    ap.add_argument("--frames-per-policy", type=int, default=2000)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--sparse", action="store_true")
    ap.add_argument("--success-radius", type=float, default=0.01)
    ap.add_argument("--target", type=float, nargs=2, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    if a.frames_per_policy < 1:
        raise ValueError(f"--frames-per-policy: must be >= 1, got {a.frames_per_policy}")
    if not 0 <= a.gamma < 1:
        raise ValueError(f"--gamma: must be in [0, 1), got {a.gamma}")
    rc = ReacherConfig(sparse=a.sparse, success_radius=a.success_radius)
    try:
        data = collect(policy_files(a.policies), a.frames_per_policy, a.gamma, rc, a.target, a.seed)
    except CheckpointError as err:
        print(f"collect_offline.py: error: {err}", file=sys.stderr)
        sys.exit(2)
    atomic_save(data, a.out)
    n = data["observation"].shape[0]
    print(f"wrote {n} transitions from {int(data['policy_index'].max()) + 1} policies to {a.out}; "
          f"mean MC return {data['mc_return'].mean():.3f}")


if __name__ == "__main__":
    main()
