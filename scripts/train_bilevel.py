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


def run(raw: dict) -> dict:
    cfg = load_config(raw)
    if cfg.resume and os.path.isdir(cfg.resume) and raw.get("run_dir") in (None, "runs/bilevel"):
        cfg.run_dir = cfg.resume  # resume=DIR continues the run in DIR
    trainer = make_trainer(cfg)
    if cfg.resume:
        used = trainer.resume(cfg.resume)
        print(f"resumed from {used} at outer iteration {trainer.iteration}")
    history = trainer.run()
    last = history[-1] if history else {}
    summary = {
        "run_dir": cfg.run_dir,
        "iterations": trainer.iteration,
        "outer_steps": trainer.outer_steps,
        "inner_frames": trainer.inner_frames,
        "stopped_early": trainer.iteration < cfg.trainer.outer_iterations,
        "checkpoint": getattr(trainer, "last_checkpoint", None),
        "final": {k: val for k, val in last.items() if isinstance(val, int | float)},
        "timings_s": trainer.timings,
    }
    with open(os.path.join(cfg.run_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(f"outer iterations: {trainer.iteration}, episode return "
          f"{last.get('episode_return', float('nan')):.4f}, J_final {last.get('J_final', float('nan')):.4f}")
    print(f"checkpoint: {summary['checkpoint']}")
    return summary


@hydra.main(version_base=None, config_path="../configs", config_name="default")
def main(cfg: DictConfig) -> None:
    try:
        run(OmegaConf.to_container(cfg, resolve=True))
    except ConfigError as err:
        print(f"train_bilevel.py: {err}", file=sys.stderr)
        sys.exit(2)
    except (CheckpointError, FileNotFoundError) as err:  # resume / inner_init
        print(f"train_bilevel.py: error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
