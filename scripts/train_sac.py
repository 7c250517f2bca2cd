"""Train the inner SAC learner (optionally with HuRL) on ConfigurableReacher.

    python scripts/train_sac.py                                   # configs/sac.yaml
    python scripts/train_sac.py --config-name sac_smoke run_dir=/tmp/smoke
    python scripts/train_sac.py env.sparse=true sac.hurl.enabled=true \\
        sac.hurl.heuristic=distance sac.gamma=0.9 sac.hurl.lam0=0.5
    python scripts/train_sac.py train.resume=auto run_dir=runs/sac  # resume

Writes under ``run_dir``: TensorBoard events (``train/``, ``eval/``, ``time/``
tags against inner frames), ``ckpt.pt`` (atomic), optional ``policies/``
snapshots for ``scripts/collect_offline.py``, and ``final_eval.json``.
"""

from __future__ import annotations

import json
import os
import sys
import time

import hydra
from omegaconf import DictConfig, OmegaConf
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from bilevel_torchrl.checkpoint import CheckpointError
from bilevel_torchrl.envs import ReacherConfig
from bilevel_torchrl.inner import SACConfig, SACLearner, atomic_save, behavior_clone
from bilevel_torchrl.inner.hurl import load_offline

TRAIN_KEYS = ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy", "lam",
              "episode_return")


def _int_field(tcfg, name: str, low: int = 0) -> int:
    v = tcfg[name]
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise ValueError(f"train.{name}: must be an int >= {low}, got {v!r}")
    return v


def build(cfg: DictConfig) -> tuple[SACLearner, dict]:
    """The learner and the validated ``train`` settings of a Hydra config."""
    sac_cfg = SACConfig.from_dict(OmegaConf.to_container(cfg.sac, resolve=True))
    e = cfg.env
    target = None if e.target is None else [float(x) for x in e.target]
    rc = ReacherConfig(sparse=bool(e.sparse), success_radius=float(e.success_radius),
                       max_episode_steps=int(e.max_episode_steps), num_envs=sac_cfg.num_envs)
    t = cfg.train
    tcfg = {
        "total_frames": _int_field(t, "total_frames", 1),
        "eval_every": _int_field(t, "eval_every", 0),
        "eval_episodes": _int_field(t, "eval_episodes", 1),
        "log_every": _int_field(t, "log_every", 1),
        "checkpoint_every": _int_field(t, "checkpoint_every", 0),
        "policy_every": _int_field(t, "policy_every", 0),
        "bc_epochs": _int_field(t, "bc_epochs", 1),
        "save_buffer": bool(t.save_buffer),
        "resume": t.resume,
        "bc_path": t.bc_path,
        "progress": bool(t.progress),
    }
    learner = SACLearner.for_reacher(sac_cfg, rc, target=target)
    return learner, tcfg


def _save_policy(learner: SACLearner, folder: str) -> None:
    atomic_save({"config": learner.cfg.to_dict(), "actor": learner.actor_net.state_dict(),
                 "frames": learner.frames},
                os.path.join(folder, f"actor_{learner.frames:09d}.pt"))


@hydra.main(version_base=None, config_path="../configs", config_name="sac")
def main(cfg: DictConfig) -> dict:
    try:
        return train(cfg)
    except CheckpointError as err:  # train.resume, train.bc_path, sac.hurl.mc_path
        print(f"train_sac.py: error: {err}", file=sys.stderr)
        sys.exit(2)


def train(cfg: DictConfig) -> dict:
    run_dir = str(cfg.run_dir)
    learner, t = build(cfg)
    os.makedirs(run_dir, exist_ok=True)
    ckpt = os.path.join(run_dir, "ckpt.pt")
    resume = t["resume"]
    if resume == "auto":
        resume = ckpt if os.path.exists(ckpt) else None
    if resume:
        if not os.path.exists(str(resume)):
            raise ValueError(f"train.resume: no checkpoint at {resume!r}")
        learner.load(str(resume))
        print(f"resumed from {resume} at {learner.frames} frames")
    elif t["bc_path"]:
        data = load_offline(str(t["bc_path"]))
        sp = learner.action_spec.space
        losses = behavior_clone(learner.actor_net, data["observation"], data["action"],
                                sp.low.reshape(-1, learner.act_dim)[0],
                                sp.high.reshape(-1, learner.act_dim)[0], epochs=t["bc_epochs"])
        print(f"BC warm start: loss {losses[0]:.4f} -> {losses[-1]:.4f}")
    writer = SummaryWriter(log_dir=os.path.join(run_dir, "tb"))
    policy_dir = os.path.join(run_dir, "policies")
    if t["policy_every"]:
        os.makedirs(policy_dir, exist_ok=True)
    total = t["total_frames"]
    t0 = time.perf_counter()
    eval_s = 0.0
    next_eval = _next(learner.frames, t["eval_every"])
    next_ckpt = _next(learner.frames, t["checkpoint_every"])
    next_pol = _next(learner.frames, t["policy_every"])
    bar = tqdm(total=total, initial=min(learner.frames, total), disable=not t["progress"],
               unit="frame", dynamic_ncols=True)
    last = {}
    while learner.frames < total:
        chunk = min(t["log_every"], total - learner.frames)
        m = learner.train(chunk)
        step = learner.frames
        bar.update(min(step, total) - bar.n)
        for k in TRAIN_KEYS:
            if k in m:
                writer.add_scalar(f"train/{k}", m[k], step)
        writer.add_scalar("time/frames_per_s", m["fps"], step)
        writer.add_scalar("time/updates_per_s", m["ups"], step)
        writer.add_scalar("time/collect_s", m["collect_s"], step)
        writer.add_scalar("time/update_s", m["update_s"], step)
        writer.add_scalar("time/elapsed_s", time.perf_counter() - t0, step)
        postfix = {"fps": f"{m['fps']:.0f}"}
        if "episode_return" in m:
            postfix["ep_ret"] = f"{m['episode_return']:.1f}"
        if next_eval is not None and step >= next_eval:
            te = time.perf_counter()
            last = learner.evaluate(t["eval_episodes"])
            eval_s += time.perf_counter() - te
            writer.add_scalar("eval/return", last["return"], step)
            writer.add_scalar("eval/success_rate", last["success_rate"], step)
            writer.add_scalar("eval/reach_rate", last["reach_rate"], step)
            writer.add_scalar("time/train_s_excl_eval", time.perf_counter() - t0 - eval_s, step)
            postfix["eval"] = f"{last['return']:.2f}"
            next_eval = _next(step, t["eval_every"])
        if next_ckpt is not None and step >= next_ckpt:
            learner.save(ckpt, include_buffer=t["save_buffer"])
            next_ckpt = _next(step, t["checkpoint_every"])
        if next_pol is not None and step >= next_pol:
            _save_policy(learner, policy_dir)
            next_pol = _next(step, t["policy_every"])
        bar.set_postfix(postfix)
    bar.close()
    final = learner.evaluate(t["eval_episodes"])
    writer.add_scalar("eval/return", final["return"], learner.frames)
    writer.add_scalar("eval/success_rate", final["success_rate"], learner.frames)
    writer.flush()
    writer.close()
    learner.save(ckpt, include_buffer=t["save_buffer"])
    if t["policy_every"]:
        _save_policy(learner, policy_dir)
    final = {**final, "frames": learner.frames, "updates": learner.updates,
             "wall_s": time.perf_counter() - t0}
    with open(os.path.join(run_dir, "final_eval.json"), "w") as f:
        json.dump(final, f, indent=2)
    print(
        f"final evaluation after {learner.frames} frames: return {final['return']:.2f} "
        f"+- {final['return_std']:.2f}, success rate {final['success_rate']:.2f} "
        f"({final['episodes']} episodes, {final['wall_s']:.1f} s)"
    )
    learner.close()
    return final


def _next(frames: int, every: int) -> int | None:
    return None if every <= 0 else (frames // every + 1) * every


if __name__ == "__main__":
    main()
