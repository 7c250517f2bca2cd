"""Train a configurator (PPO or a baseline) over an inner learner (SAC on Reacher, or an oracle).

    python scripts/train_bilevel.py                                  # configs/default.yaml
    python scripts/train_bilevel.py --config-name smoke run_dir=/tmp/smoke
    python scripts/train_bilevel.py --config-name smoke resume=/tmp/smoke trainer.outer_iterations=4
    python scripts/train_bilevel.py trainer.configurator=grid_oracle run_dir=runs/oracle
    python scripts/train_bilevel.py inner_init=runs/sac/ckpt.pt       # warm-start the inner SAC

Writes under run_dir: tb/outer and tb/inner (TensorBoard), checkpoints/ckpt_*.pt
(one per outer iteration, atomic), groups/ (the lane groups' files), summary.json and
history.json (every iteration's record). The run itself is ``bilevel_torchrl.api.train``.

A run folder holds one run: a run_dir that holds another stops the run (exit 2) unless
resumed (resume=DIR continues in DIR) or overwrite=true; a run_dir not named on the command
line is the first free of the config's, its _1, _2, ...; a -m sweep gives each job its own
folder, <run_dir>/<job number>_<the job's overrides>.
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from bilevel_torchrl._structured import field_names, override_errors, unknown_keys
from bilevel_torchrl.api import WRITE_ERRORS, last_checkpoint, train
from bilevel_torchrl.checkpoint import CheckpointError
from bilevel_torchrl.config import RENAMED_UPPER, BilevelConfig, ConfigError
from bilevel_torchrl.guards import NonFiniteError
from bilevel_torchrl.trainer.run_folder import RunFolderError


@hydra.main(version_base=None, config_path="../configs", config_name="default")
def main(cfg: DictConfig) -> None:
    hc = HydraConfig.get()
    named = any(o.split("=", 1)[0].lstrip("+~") == "run_dir" for o in hc.overrides.task)
    job = (hc.job.num, hc.job.override_dirname) if hc.mode == RunMode.MULTIRUN else None
    try:
        summary = train(OmegaConf.to_container(cfg, resolve=True), named=named, job=job)
    except (ConfigError, RunFolderError) as err:
        print(f"train_bilevel.py: {err}", file=sys.stderr)
        sys.exit(2)
    except (CheckpointError, FileNotFoundError, ConnectionError) as err:  # resume / inner_init / ray
        print(f"train_bilevel.py: error: {err}", file=sys.stderr)
        sys.exit(2)
    except OSError as err:  # a write outside the checkpoints (TensorBoard's events, the summary)
        if err.errno not in WRITE_ERRORS:
            raise
        where = err.filename or "a file of the run"
        print(f"train_bilevel.py: error: cannot write {where} ({err.strerror or err}); the "
              f"last good checkpoint is {last_checkpoint()}", file=sys.stderr)
        sys.exit(2)
    except NonFiniteError as err:  # the last checkpoint on disk is the last good state
        print(f"train_bilevel.py: stopped: {err}", file=sys.stderr)
        if not err.names_last_good:
            print(f"train_bilevel.py: the last good checkpoint is {last_checkpoint()}",
                  file=sys.stderr)
        sys.exit(3)
    if summary.get("stop_signal"):  # stopped by a signal after its clean checkpoint: as shells expect
        sys.exit(128 + summary["stop_signal"])


if __name__ == "__main__":
    # Unknown keys, each with the nearest field, before Hydra's own one-key error.
    bad = unknown_keys(sys.argv[1:], field_names(BilevelConfig) + [f"upper.{k}" for k in RENAMED_UPPER],
                       also=("env", "inner", "inner_sharing", "envs_per_lane"))
    bad += override_errors(sys.argv[1:], BilevelConfig)
    if bad:
        print("train_bilevel.py: invalid config:\n  - " + "\n  - ".join(bad), file=sys.stderr)
        sys.exit(2)
    main()
