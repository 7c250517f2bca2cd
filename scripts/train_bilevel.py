"""Train a configurator (PPO or a baseline) over an inner learner (SAC on Reacher, or an oracle).

    python scripts/train_bilevel.py                                  # configs/default.yaml
    python scripts/train_bilevel.py --config-name smoke run_dir=/tmp/smoke
    python scripts/train_bilevel.py --config-name smoke resume=/tmp/smoke trainer.outer_iterations=4
    python scripts/train_bilevel.py trainer.configurator=grid_oracle run_dir=runs/oracle
    python scripts/train_bilevel.py inner_init=runs/sac/ckpt.pt       # warm-start the inner SAC

Writes under run_dir: tb/outer and tb/inner (TensorBoard), checkpoints/ckpt_*.pt
(one per outer iteration, atomic), summary.json.
"""

from __future__ import annotations

import json
import os
import sys

import hydra
from omegaconf import DictConfig, OmegaConf

from bilevel_torchrl.checkpoint import CheckpointError
from bilevel_torchrl.config import ConfigError, load_config
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.guards import NonFiniteError


def run(raw: dict) -> dict:
    cfg = load_config(raw)
    if cfg.resume and os.path.isdir(cfg.resume) and raw.get("run_dir") in (None, "runs/bilevel"):
        cfg.run_dir = cfg.resume  # resume=DIR continues the run in DIR
    # A resume is read and checked against cfg before anything is built.
    trainer = make_trainer(cfg, resume=cfg.resume or None)
    try:
        if trainer.resumed_from:
            print(f"resumed from {trainer.resumed_from} at outer iteration {trainer.iteration}")
        history = trainer.run()
    finally:
        trainer.close()
    last = history[-1] if history else {}
    summary = {
        "run_dir": cfg.run_dir,
        "iterations": trainer.iteration,
        "outer_steps": trainer.outer_steps,
        "inner_frames": trainer.inner_frames,
        "stopped_early": trainer.iteration < cfg.trainer.outer_iterations,
        "partial": None if trainer.partial is None else
        {k: trainer.partial[k] for k in ("k", "frames_done")},
        "checkpoint": getattr(trainer, "last_checkpoint", None),
        "final": {k: val for k, val in last.items() if isinstance(val, int | float)},
        "timings_s": trainer.timings,
    }
    with open(os.path.join(cfg.run_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    if trainer.partial is not None:
        p = trainer.partial
        print(f"stopped during outer iteration {trainer.iteration + 1}: outer step {p['k'] + 1} of "
              f"{cfg.upper.horizon}, {p['frames_done']} of {cfg.upper.phase_frames} inner frames "
              f"per lane done; continue with resume={cfg.run_dir}")
    if history:
        print(f"outer iterations: {trainer.iteration}, episode return "
              f"{last['episode_return']:.4f}, J_final {last['J_final']:.4f}")
    print(f"checkpoint: {summary['checkpoint']}")
    return summary


@hydra.main(version_base=None, config_path="../configs", config_name="default")
def main(cfg: DictConfig) -> None:
    try:
        run(OmegaConf.to_container(cfg, resolve=True))
    except ConfigError as err:
        print(f"train_bilevel.py: {err}", file=sys.stderr)
        sys.exit(2)
    except (CheckpointError, FileNotFoundError, ConnectionError) as err:  # resume / inner_init / ray
        print(f"train_bilevel.py: error: {err}", file=sys.stderr)
        sys.exit(2)
    except NonFiniteError as err:  # the last checkpoint on disk is the last good state
        print(f"train_bilevel.py: stopped: {err}", file=sys.stderr)
        print(f"train_bilevel.py: the last good checkpoint is in {cfg.get('run_dir')}/checkpoints",
              file=sys.stderr)
        sys.exit(3)


if __name__ == "__main__":
    main()
