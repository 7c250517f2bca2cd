"""Train a configurator (PPO or a baseline) over an inner learner (SAC on Reacher, or an oracle).

    python scripts/train_bilevel.py                                  # configs/default.yaml
    python scripts/train_bilevel.py --config-name smoke run_dir=/tmp/smoke
    python scripts/train_bilevel.py --config-name smoke resume=/tmp/smoke trainer.outer_iterations=4
    python scripts/train_bilevel.py trainer.configurator=grid_oracle run_dir=runs/oracle
    python scripts/train_bilevel.py inner_init=runs/sac/ckpt.pt       # warm-start the inner SAC

Writes under run_dir: tb/outer and tb/inner (TensorBoard), checkpoints/ckpt_*.pt
(one per outer iteration, atomic), groups/ (the lane groups' files), summary.json.

A run folder holds one run: a run_dir that holds another stops the run (exit 2) unless
resumed (resume=DIR continues in DIR) or overwrite=true; a run_dir not named on the command
line is the first free of the config's, its _1, _2, ...; a -m sweep gives each job its own
folder, <run_dir>/<job number>_<the job's overrides>.
"""

from __future__ import annotations

import errno
import json
import math
import os
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from bilevel_torchrl._structured import field_names, unknown_keys
from bilevel_torchrl.checkpoint import CheckpointError, atomic_write, list_checkpoints
from bilevel_torchrl.config import RENAMED_UPPER, BilevelConfig, ConfigError, load_config
from bilevel_torchrl.console import quiet_libraries
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.guards import NonFiniteError
from bilevel_torchrl.trainer import final_evaluation
from bilevel_torchrl.trainer.run_folder import RunFolderError, next_free


def run_folder(cfg, named: bool, job: tuple[int, str] | None = None) -> str:
    """Where this run writes: the resumed run's own folder (a checkpoint file elsewhere starts
    a new folder); a sweep job's
    ``<run_dir>/<number>_<overrides>``; ``run_dir`` as named; or the first free folder of
    the config's ``run_dir`` (``runs/bilevel``, ``runs/bilevel_1``, ...)."""
    if cfg.resume:
        r = os.path.abspath(cfg.resume)
        if os.path.isdir(r):
            return r
        if os.path.basename(os.path.dirname(r)) == "checkpoints":  # a run's own checkpoint
            found = list_checkpoints(os.path.dirname(os.path.dirname(r)))
            if found and os.path.abspath(found[-1]) != r:  # going on from it would overwrite
                raise RunFolderError(f"resume: {cfg.resume} is not the newest checkpoint of its "
                                     f"run folder ({found[-1]}); resume the folder, or copy it "
                                     f"and resume the copy from there")
            return os.path.dirname(os.path.dirname(r))
    if job is not None:
        number, overrides = job
        return os.path.join(cfg.run_dir, f"{number}_{overrides}" if overrides else str(number))
    return cfg.run_dir if named else next_free(cfg.run_dir)


def _json_safe(x):
    """NaN and infinities as null: summary.json is strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    return x


#: The errors of a write that failed for want of room or rights (not of a missing file).
WRITE_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)
_RUN_DIR: list[str] = []  # the run folder in use, for the messages of main


def _last_checkpoint() -> str:
    found = list_checkpoints(_RUN_DIR[-1]) if _RUN_DIR else []
    return found[-1] if found else "none (no iteration saved)"


def run(raw: dict, named: bool = True, job: tuple[int, str] | None = None) -> dict:
    cfg = load_config(raw)
    cfg.run_dir = run_folder(cfg, named, job)
    _RUN_DIR.append(cfg.run_dir)
    print(f"run folder: {cfg.run_dir}")
    # A resume is read and checked against cfg, and the folder claimed, before anything is
    # built.
    trainer = make_trainer(cfg, resume=cfg.resume or None)
    try:
        if trainer.resumed_from:
            print(f"resumed from {trainer.resumed_from} at outer iteration {trainer.iteration}")
        history = trainer.run()
        last = history[-1] if history else {}
        done = trainer.iteration >= cfg.trainer.outer_iterations and trainer.partial is None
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
            "timings_s": dict(trainer.timings),
        }
        # after the run's own counters are read: the evaluation's inner phases are not the run's
        final = final_evaluation(trainer) if done and cfg.trainer.final_evaluation else None
        summary["final_evaluation"] = final
        # atomically, while the run folder is still this run's
        atomic_write(os.path.join(cfg.run_dir, "summary.json"),
                     lambda f: json.dump(_json_safe(summary), f, indent=2, allow_nan=False),
                     binary=False)
    finally:
        trainer.close()
    if trainer.partial is not None:
        p = trainer.partial
        print(f"stopped during outer iteration {trainer.iteration + 1}: outer step {p['k'] + 1} of "
              f"{cfg.upper.horizon}, {p['frames_done']} of {cfg.upper.phase_frames} inner frames "
              f"per lane done; continue with resume={cfg.run_dir}")
    elif trainer.iteration < cfg.trainer.outer_iterations:  # stopped between iterations
        print(f"stopped before outer iteration {trainer.iteration + 1}; continue with "
              f"resume={cfg.run_dir}")
    if history:
        print(f"outer iterations: {trainer.iteration}, episode return "
              f"{last['episode_return']:.4f}, J_final {last['J_final']:.4f}")
        scored = [h for h in history if "normalized_score" in h]
        if scored:
            h = scored[-1]
            print(f"normalized score S at the last reference (iteration {h['iteration']}, its "
                  f"training episode): {h['normalized_score']:.3f} (against W*_fresh "
                  f"{h.get('normalized_score_fresh', float('nan')):.3f}); wall time "
                  f"{h.get('time/wall_s', float('nan')):.0f} s")
        if "teacher/train_steps" in last:
            t = {k.split("/", 1)[1]: val for k, val in last.items() if k.startswith("teacher/")}
            buf = f", buffer {t['buffer_size']:.0f} of {cfg.teacher.capacity} (scores mean " \
                  f"{t.get('score_mean', float('nan')):.4g})" if "buffer_size" in t else ""
            print(f"teacher {cfg.trainer.configurator}: {t['train_steps']:.0f} training steps, "
                  f"{t.get('eval_only_steps', 0):.0f} evaluation-only steps{buf}; judge it with "
                  f"scripts/robustness.py {cfg.run_dir} --out DIR")
    if final is not None:
        print(f"final evaluation (the configurator's deterministic shifts on the final learner): "
              f"S {final['normalized_score']:.3f} (against W*_fresh "
              f"{final['normalized_score_fresh']:.3f}), upper return {final['upper_return']:.3f}")
    print(f"checkpoint: {summary['checkpoint']}")
    return summary


@hydra.main(version_base=None, config_path="../configs", config_name="default")
def main(cfg: DictConfig) -> None:
    quiet_libraries()
    hc = HydraConfig.get()
    named = any(o.split("=", 1)[0].lstrip("+~") == "run_dir" for o in hc.overrides.task)
    job = (hc.job.num, hc.job.override_dirname) if hc.mode == RunMode.MULTIRUN else None
    try:
        run(OmegaConf.to_container(cfg, resolve=True), named=named, job=job)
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
              f"last good checkpoint is {_last_checkpoint()}", file=sys.stderr)
        sys.exit(2)
    except NonFiniteError as err:  # the last checkpoint on disk is the last good state
        print(f"train_bilevel.py: stopped: {err}", file=sys.stderr)
        print(f"train_bilevel.py: the last good checkpoint is {_last_checkpoint()}",
              file=sys.stderr)
        sys.exit(3)


if __name__ == "__main__":
    # Unknown keys, each with the nearest field, before Hydra's own one-key error.
    bad = unknown_keys(sys.argv[1:], field_names(BilevelConfig) + [f"upper.{k}" for k in RENAMED_UPPER],
                       also=("env", "inner", "inner_sharing", "envs_per_lane"))
    if bad:
        print("train_bilevel.py: invalid config:\n  - " + "\n  - ".join(bad), file=sys.stderr)
        sys.exit(2)
    main()
