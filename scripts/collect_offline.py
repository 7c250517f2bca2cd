"""Collect offline trajectories from saved policies (for the MC heuristic and BC).

    python scripts/collect_offline.py --policies runs/sac/policies \\
        --frames-per-policy 2000 --gamma 0.99 --out runs/offline.pt [--sparse] [--target X Y]
    python scripts/collect_offline.py --env-id Hopper-v5 --policies runs/hopper/policies \\
        --frames-per-policy 10000 --gamma 0.999 --out runs/hopper_offline.pt

``--policies`` takes checkpoint files (``ckpt.pt``) and/or folders of policy
snapshots (``train.policy_every`` of ``scripts/train_sac.py``). Each policy acts
stochastically (as a behaviour policy) for ``--frames-per-policy`` frames; the
discounted return-to-go of every visited state is computed along its own
trajectory (the last, unfinished episode of each policy is dropped). The
output file (``torch.save``) holds ``observation``, ``action``, ``reward``,
``done``, ``mc_return``, ``policy_index`` and ``gamma``; it is what
``hurl.mc_path`` and ``train.bc_path`` read. ``--env-id`` (default: the
ConfigurableReacher) names any gymnasium env the policies were trained on.
"""

from __future__ import annotations

import argparse
import sys

from bilevel_torchrl.checkpoint import CheckpointError, save_data
from bilevel_torchrl.console import count, path_arg, real
from bilevel_torchrl.envs import ReacherConfig, check_env_id, make_gym_env, make_reacher_env
from bilevel_torchrl.inner.offline import collect, policy_files


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policies", nargs="+", required=True)
    ap.add_argument("--env-id", default=None,
                    help="a gymnasium id (e.g. Hopper-v5); default: the ConfigurableReacher")
    ap.add_argument("--max-episode-steps", type=count(1), default=None)
    ap.add_argument("--frames-per-policy", type=count(1), default=2000)
    ap.add_argument("--gamma", type=real(0.0, 1.0, high_open=True), default=0.99)
    ap.add_argument("--sparse", action="store_true")
    ap.add_argument("--success-radius", type=real(0.0), default=0.01)
    ap.add_argument("--target", type=real(), nargs=2, default=None)
    ap.add_argument("--seed", type=count(), default=0)
    ap.add_argument("--out", type=path_arg, required=True)
    a = ap.parse_args(argv)
    if a.frames_per_policy < 1:
        raise ValueError(f"--frames-per-policy: must be >= 1, got {a.frames_per_policy}")
    if not 0 <= a.gamma < 1:
        raise ValueError(f"--gamma: must be in [0, 1), got {a.gamma}")
    if a.env_id is None:
        kw = {} if a.max_episode_steps is None else {"max_episode_steps": a.max_episode_steps}
        rc = ReacherConfig(sparse=a.sparse, success_radius=a.success_radius, **kw)

        def make_env(seed):
            return make_reacher_env(rc, target=a.target, seed=seed)
    else:
        check_env_id(a.env_id, "--env-id")
        if a.sparse or a.target is not None:
            raise ValueError(f"--sparse/--target: apply to the ConfigurableReacher only, not "
                             f"to --env-id {a.env_id}")

        def make_env(seed):
            return make_gym_env(a.env_id, seed=seed, max_episode_steps=a.max_episode_steps)
    try:
        data = collect(policy_files(a.policies), make_env, a.frames_per_policy, a.gamma, a.seed)
    except CheckpointError as err:
        print(f"collect_offline.py: error: {err}", file=sys.stderr)
        sys.exit(2)
    save_data(data, a.out)
    n = data["observation"].shape[0]
    print(f"wrote {n} transitions from {int(data['policy_index'].max()) + 1} policies to {a.out}; "
          f"mean MC return {data['mc_return'].mean():.3f}")


if __name__ == "__main__":
    main()
