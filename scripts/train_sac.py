"""Train the inner SAC learner (optionally with HuRL) on ConfigurableReacher or any
gymnasium MuJoCo env (``env.id``).

    python scripts/train_sac.py                                   # configs/sac.yaml
    python scripts/train_sac.py --config-name sac_smoke run_dir=/tmp/smoke
    python scripts/train_sac.py env.sparse=true sac.hurl.enabled=true \\
        sac.hurl.heuristic=distance sac.gamma=0.9 sac.hurl.lam0=0.5
    python scripts/train_sac.py train.resume=auto run_dir=runs/sac  # resume
    python scripts/train_sac.py env.id=Hopper-v5 run_dir=runs/hopper # any gymnasium MuJoCo env
    python scripts/train_sac.py --config-name hurl_sparse_reacher    # seed 001's Table 2

Writes under ``run_dir``: TensorBoard events (``train/``, ``eval/``, ``time/``
tags against inner frames), ``ckpt.pt`` (atomic), optional ``policies/``
snapshots for ``scripts/collect_offline.py``, ``evals.jsonl`` (one line per evaluation:
frames, updates, return, success rate, ...) and ``final_eval.json``.
"""

from __future__ import annotations

import json
import os
import sys
import time

import hydra
from omegaconf import DictConfig
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from bilevel_torchrl._structured import ConfigError, field_names, override_errors, unknown_keys
from bilevel_torchrl.checkpoint import CheckpointError, load_checkpoint, save_data
from bilevel_torchrl.console import quiet_libraries
from bilevel_torchrl.inner import SACLearner, behavior_clone, sac_from_env_config
from bilevel_torchrl.inner.hurl import load_offline
from bilevel_torchrl.inner.memory import check_sac_run
from bilevel_torchrl.inner.run_config import SACRunConfig, load_sac_config
from bilevel_torchrl.signals import StopHandlers
from bilevel_torchrl.trainer import TRAINER_KIND
from bilevel_torchrl.trainer.run_folder import SAC_FILES, SAC_PATTERNS, RunFolderError, claim

TRAIN_KEYS = ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy", "lam",
              "episode_return")


#: SAC fields a resumed run may change (where and how fast it runs, how it is evaluated);
#: every other field of the checkpoint's ``sac`` must be the requested one.
RESUME_ALLOWED = ("device", "num_threads", "eval_episodes")


def resume_state(resume: str, run: SACRunConfig) -> dict:
    """The learner state of a train_sac.py checkpoint, read as data and checked against the
    requested ``sac`` section before anything is built: every changed fixed field is listed
    with both values (one ConfigError)."""
    if not os.path.isfile(resume):
        raise CheckpointError(f"train.resume: no checkpoint file at {resume!r}")
    state = load_checkpoint(resume)
    if state.get("kind") == TRAINER_KIND or not {"actor", "backend", "config"} <= set(state):
        raise CheckpointError(f"train.resume: {resume} is not a train_sac.py checkpoint (a "
                              f"bi-level run resumes with train_bilevel.py resume=...)")
    saved, want = state["config"], run.sac.to_dict()
    errors = [f"sac.{k}: {saved[k]!r} in the checkpoint, {want[k]!r} requested"
              for k in sorted(set(saved) & set(want))
              if k not in RESUME_ALLOWED and _plain(saved[k]) != _plain(want[k])]
    if errors:
        raise ConfigError(errors, title=f"train.resume: {resume} was made with other values of "
                                        f"fields that a resumed run cannot change (start a new "
                                        f"run to change them)")
    return state


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    return list(x) if isinstance(x, list | tuple) else x


def build(cfg: DictConfig):
    """The learner, the validated run config, the resumed state (or None) and the run
    folder's lock of a Hydra config: every bad field of the env, sac and train sections in
    one ConfigError, a resume checked and the folder claimed, before any work."""
    run = load_sac_config(cfg)
    check_sac_run(run)
    ckpt = os.path.join(run.run_dir, "ckpt.pt")
    resume = run.train.resume
    if resume == "auto":
        resume = ckpt if os.path.exists(ckpt) else None
    state = resume_state(str(resume), run) if resume else None
    own = bool(resume) and os.path.realpath(str(resume)) == os.path.realpath(ckpt)
    lock = claim(run.run_dir, resumed=own, overwrite=run.overwrite, patterns=SAC_PATTERNS,
                 files=SAC_FILES, resume_hint="train.resume=auto")
    try:
        return sac_from_env_config(run.sac, run.env), run, state, resume, lock
    except BaseException:
        lock.release()
        raise


def _save_policy(learner: SACLearner, folder: str, env_id: str | None) -> None:
    save_data({"config": learner.cfg.to_dict(), "actor": learner.actor_net.state_dict(),
                 "frames": learner.frames, "env_id": env_id},
                os.path.join(folder, f"actor_{learner.frames:09d}.pt"))


@hydra.main(version_base=None, config_path="../configs", config_name="sac")
def main(cfg: DictConfig) -> dict:
    quiet_libraries()
    try:
        out = train(cfg)
    except (ConfigError, CheckpointError, RunFolderError) as err:  # train.resume, train.bc_path,
        print(f"train_sac.py: error: {err}", file=sys.stderr)  # sac.hurl.mc_path
        sys.exit(2)
    if out.get("stop_signal"):  # stopped by a signal after its checkpoint: as shells expect
        sys.exit(128 + out["stop_signal"])
    return out


def train(cfg: DictConfig) -> dict:
    learner, run, state, resume, lock = build(cfg)
    try:
        return _train(learner, run, state, resume)
    finally:
        lock.release()


def _train(learner: SACLearner, run: SACRunConfig, state: dict | None, resume) -> dict:
    run_dir, t, env_id = run.run_dir, run.train, run.env.id
    ckpt = os.path.join(run_dir, "ckpt.pt")
    if state is not None:
        learner.load_state_dict(state)
        print(f"resumed from {resume} at {learner.frames} frames")
    elif t.bc_path:
        data = load_offline(str(t.bc_path))
        sp = learner.action_spec.space
        losses = behavior_clone(learner.actor_net, data["observation"], data["action"],
                                sp.low.reshape(-1, learner.act_dim)[0],
                                sp.high.reshape(-1, learner.act_dim)[0], epochs=t.bc_epochs)
        print(f"BC warm start: loss {losses[0]:.4f} -> {losses[-1]:.4f}")
    writer = SummaryWriter(log_dir=os.path.join(run_dir, "tb"))
    policy_dir = os.path.join(run_dir, "policies")
    evals_path = os.path.join(run_dir, "evals.jsonl")
    _drop_evals_after(evals_path, learner.frames)  # a resumed run redoes what followed
    if t.policy_every:
        os.makedirs(policy_dir, exist_ok=True)
    total = t.total_frames
    t0 = time.perf_counter()
    eval_s = 0.0
    next_eval = _next(learner.frames, t.eval_every)
    next_ckpt = _next(learner.frames, t.checkpoint_every)
    next_pol = _next(learner.frames, t.policy_every)
    bar = tqdm(total=total, initial=min(learner.frames, total), disable=not t.progress,
               unit="frame", dynamic_ncols=True)
    last, stop = {}, _StopOnSignal()
    while learner.frames < total and not stop.signum:
        chunk = min(t.log_every, total - learner.frames)
        m = learner.train(chunk)
        step = learner.frames
        bar.update(min(step, total) - bar.n)
        for k in TRAIN_KEYS:
            if k in m:
                writer.add_scalar(f"train/{k}", m[k], step)
        writer.add_scalar("train/updates", learner.updates, step)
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
            last = learner.evaluate(t.eval_episodes)
            eval_s += time.perf_counter() - te
            _log_eval(writer, evals_path, learner, last, time.perf_counter() - t0)
            writer.add_scalar("time/train_s_excl_eval", time.perf_counter() - t0 - eval_s, step)
            postfix["eval"] = f"{last['return']:.2f}"
            next_eval = _next(step, t.eval_every)
        if next_ckpt is not None and step >= next_ckpt:
            learner.save(ckpt, include_buffer=t.save_buffer)
            next_ckpt = _next(step, t.checkpoint_every)
        if next_pol is not None and step >= next_pol:
            _save_policy(learner, policy_dir, env_id)
            next_pol = _next(step, t.policy_every)
        bar.set_postfix(postfix)
    bar.close()
    stop.restore()
    if stop.signum:  # a clean checkpoint, and no final evaluation: the run is not over
        writer.flush()
        writer.close()
        learner.save(ckpt, include_buffer=t.save_buffer)
        print(f"stopped by signal {stop.signum} after {learner.frames} frames; checkpoint: "
              f"{ckpt}; continue with train.resume=auto run_dir={run_dir}")
        learner.close()
        return {"frames": learner.frames, "stop_signal": stop.signum}
    if last.get("frames") == learner.frames:  # evaluated at these frames already
        final = dict(last)
    else:
        final = learner.evaluate(t.eval_episodes)
        _log_eval(writer, evals_path, learner, final, time.perf_counter() - t0)
    writer.flush()
    writer.close()
    learner.save(ckpt, include_buffer=t.save_buffer)
    if t.policy_every:
        _save_policy(learner, policy_dir, env_id)
    final = {**final, "frames": learner.frames, "updates": learner.updates,
             "wall_s": time.perf_counter() - t0}
    success = (f", success rate {final['success_rate']:.2f}" if "success_rate" in final
               else "")
    with open(os.path.join(run_dir, "final_eval.json"), "w") as f:
        json.dump(final, f, indent=2)
    print(
        f"final evaluation after {learner.frames} frames: return {final['return']:.2f} "
        f"+- {final['return_std']:.2f}{success} "
        f"({final['episodes']} episodes, {final['wall_s']:.1f} s)"
    )
    learner.close()
    return final


EVAL_KEYS = ("return", "success_rate", "reach_rate", "length")


class _StopOnSignal:
    """SIGINT and SIGTERM end the training loop after the chunk in progress (``signum``)."""

    def __init__(self):
        self.signum = None
        self._hook = StopHandlers(self._handle).install()

    def _handle(self, signum: int) -> None:
        self.signum = self.signum or signum

    def restore(self) -> None:
        self._hook.restore()


def _log_eval(writer, path: str, learner: SACLearner, ev: dict, elapsed: float) -> None:
    """``eval/`` scalars at the learner's frames and one line of ``evals.jsonl``."""
    step = learner.frames
    for k in EVAL_KEYS:
        if k in ev:
            writer.add_scalar(f"eval/{k}", ev[k], step)
    ev["frames"] = step
    line = {"frames": step, "updates": learner.updates, "lam": learner.lam,
            **{k: ev[k] for k in (*EVAL_KEYS, "return_std", "episodes") if k in ev},
            "elapsed_s": elapsed}
    with open(path, "a") as f:
        f.write(json.dumps(line) + "\n")


def _drop_evals_after(path: str, frames: int) -> None:
    if not os.path.exists(path):
        return
    with open(path) as f:
        lines = [ln for ln in f if ln.strip() and json.loads(ln)["frames"] <= frames]
    with open(path, "w") as f:
        f.writelines(lines)


def _next(frames: int, every: int) -> int | None:
    return None if every <= 0 else (frames // every + 1) * every


if __name__ == "__main__":
    bad = unknown_keys(sys.argv[1:], field_names(SACRunConfig), also=("env",))
    bad += override_errors(sys.argv[1:], SACRunConfig)
    if bad:
        print("train_sac.py: invalid config:\n  - " + "\n  - ".join(bad), file=sys.stderr)
        sys.exit(2)
    main()
