"""What the experiment scripts share beyond curves: Ray task maps over seed grids, offline
data for HuRL's Monte-Carlo heuristic, and the pretrained inner SAC of a bi-level run's
``inner_init``."""

from __future__ import annotations

import os
from collections.abc import Sequence

from ..checkpoint import load_data, save_data
from ..envs import InnerEnvConfig, ReacherConfig, make_gym_env, make_reacher_env
from ..inner.offline import collect


def make_offline_data(path: str, policies: Sequence[str], env: dict, *,
                      frames_per_policy: int, gamma: float, seed: int) -> dict:
    """Offline data of ``policies`` (``offline.collect``) written to ``path`` (atomic);
    skipped when ``path`` exists. Returns ``{"path", "transitions", "mc_return_mean"}``."""
    if not os.path.exists(path):
        env_cfg = InnerEnvConfig.from_dict(env)
        if env_cfg.is_reacher:
            kw = {} if env_cfg.max_episode_steps is None else \
                {"max_episode_steps": env_cfg.max_episode_steps}
            rc = ReacherConfig(sparse=env_cfg.sparse, success_radius=env_cfg.success_radius,
                               **kw)

            def make_env(s):
                return make_reacher_env(rc, target=env_cfg.target, seed=s)
        else:
            def make_env(s):
                return make_gym_env(env_cfg.id, seed=s,
                                    max_episode_steps=env_cfg.max_episode_steps)
        data = collect(list(policies), make_env, frames_per_policy, gamma, seed)
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        save_data(data, path)
    data = load_data(path)
    return {"path": path, "transitions": int(data["observation"].shape[0]),
            "mc_return_mean": float(data["mc_return"].float().mean())}


# ------------------------------------------------------- a bi-level run's inner start
def hydra_value(x) -> str:
    """``x`` as a Hydra command-line value."""
    if x is None:
        return "null"
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, list | tuple):
        return "[" + ",".join(hydra_value(v) for v in x) + "]"
    return repr(x) if isinstance(x, float) else str(x)


def pretrain_inner(cfg, folder: str, frames: int, root: str, config=None) -> str:
    """An inner SAC for a bi-level run's ``inner_init``, trained by scripts/train_sac.py
    with the run's own SAC settings (so that the weights fit) on the run's env: Reacher's
    random targets (env.id null), or the configurable env of ``env.space`` at ``config``
    (null: the model's own values). Skipped when ``folder`` holds a finished one; resumes a
    cut one. Returns the checkpoint's path."""
    import subprocess
    import sys

    folder = os.path.abspath(folder)  # train_sac.py runs in root, the caller maybe elsewhere
    ckpt = os.path.join(folder, "ckpt.pt")
    if os.path.exists(os.path.join(folder, "final_eval.json")) and os.path.exists(ckpt):
        return ckpt
    skip = {"num_envs", "device", "seed", "hurl", "num_threads"}
    sac = {k: v for k, v in cfg.sac.to_dict().items() if k not in skip}
    if cfg.env.id is None:
        env = [f"env.sparse={hydra_value(cfg.reacher.sparse)}",
               f"env.max_episode_steps={cfg.reacher.max_episode_steps}"]
    else:
        env = [f"env.id={cfg.env.id}", f"env.space={hydra_value(cfg.env.space)}",
               f"env.max_episode_steps={hydra_value(cfg.env.max_episode_steps)}",
               f"env.config={hydra_value(None if config is None else list(config))}"]
    args = [f"++sac.{k}={hydra_value(v)}" for k, v in sac.items()] + [
        f"run_dir={folder}", f"train.total_frames={frames}", "train.resume=auto",
        # a cut run with no checkpoint yet has nothing to keep: start it again
        f"overwrite={hydra_value(not os.path.exists(ckpt))}",
        "train.progress=false", f"train.checkpoint_every={max(1000, frames // 10)}",
        f"train.eval_every={max(1000, frames // 4)}", "sac.num_threads=1", *env]
    print(f"pretraining the inner SAC ({frames} frames) into {folder}", flush=True)
    penv = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    subprocess.run([sys.executable, os.path.join(root, "scripts", "train_sac.py"), *args],
                   check=True, cwd=root, env=penv)
    return ckpt


def inner_init_path(choice: str, cfg, runs: str) -> str | None:
    """The checkpoint :func:`resolve_inner_init` gives for ``choice``, without training it."""
    if choice == "auto":
        return os.path.join(os.path.abspath(runs), "inner_init", "ckpt.pt") \
            if cfg.inner.kind == "sac" else None
    return None if choice == "none" else choice


def resolve_inner_init(choice: str, cfg, runs: str, frames: int, root: str, config=None) -> str | None:
    """The ``--inner-init`` of the experiment scripts: "auto" pretrains once into
    ``<runs>/inner_init`` (:func:`pretrain_inner`; a SAC lower level only, closed-form ones
    have no weights), "none" is None, anything else the checkpoint path given."""
    if choice == "auto" and cfg.inner.kind == "sac":
        return pretrain_inner(cfg, os.path.join(runs, "inner_init"), frames, root, config=config)
    return inner_init_path(choice, cfg, runs)
