"""The Python entry of a run: :func:`train` does what ``scripts/train_bilevel.py`` does (the
script is a thin shell over it), for the experiment runner and for users' own code."""

from __future__ import annotations

import copy
import errno
import math
import os
from collections.abc import Mapping, Sequence

from . import plugins
from .checkpoint import list_checkpoints
from .config import ConfigError, compose, load_config
from .console import quiet_libraries
from .factory import make_trainer
from .outer import undefined_score_reason
from .records import atomic_write_json, json_safe
from .trainer import final_evaluation, read_checkpoint
from .trainer.run_folder import RunFolderError, next_free

HISTORY = "history.json"  # a finished run's per-iteration records, beside summary.json


def run_folder(cfg, named: bool, job: tuple[int, str] | None = None) -> str:
    """Where this run writes: the resumed run's own folder (a checkpoint file elsewhere starts
    a new folder); a sweep job's
    ``<run_dir>/<number>_<overrides>``; ``run_dir`` as named; or the first free folder of
    the config's ``run_dir`` (``runs/bilevel``, ``runs/bilevel_1``, ...)."""
    if cfg.resume:
        r, own = os.path.abspath(cfg.resume), None
        if os.path.isdir(r):
            own = r
        elif os.path.basename(os.path.dirname(r)) == "checkpoints":  # a run's own checkpoint
            found = list_checkpoints(os.path.dirname(os.path.dirname(r)))
            if found and os.path.abspath(found[-1]) != r:  # going on from it would overwrite
                raise RunFolderError(f"resume: {cfg.resume} is not the newest checkpoint of its "
                                     f"run folder ({found[-1]}); resume the folder, or copy it "
                                     f"and resume the copy from there")
            own = os.path.dirname(os.path.dirname(r))
        if own is not None:
            if named and os.path.realpath(cfg.run_dir) != os.path.realpath(own):
                raise RunFolderError(f"run_dir: a resumed run goes on in its own folder {own}, "
                                     f"not run_dir={cfg.run_dir}; leave run_dir out, or copy the "
                                     f"run there and resume the copy")
            return own
    if job is not None:
        number, overrides = job
        return os.path.join(cfg.run_dir, f"{number}_{overrides}" if overrides else str(number))
    return cfg.run_dir if named else next_free(cfg.run_dir)


#: The errors of a write that failed for want of room or rights (not of a missing file).
WRITE_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)
_RUN_DIR: list[str] = []  # the run folder in use, for the messages of main


def last_checkpoint() -> str:
    """The newest checkpoint of the run in progress (for the messages of a failed run)."""
    found = list_checkpoints(_RUN_DIR[-1]) if _RUN_DIR else []
    return found[-1] if found else "none (no iteration saved)"


def train(config: Mapping | Sequence[str] | None = None, configurator=None, callbacks=(),
          named: bool | None = None, job: tuple[int, str] | None = None, config_name: str = "default",
          config_dirs: Sequence[str] = ()) -> dict:
    """One bi-level run, as ``scripts/train_bilevel.py`` runs it: the run folder claimed (or
    resumed), the outer iterations, the final evaluation, then ``summary.json`` and
    ``history.json`` written atomically into the folder. Returns the summary.

    ``config``: a plain mapping (as :func:`~.config.compose` gives), or a list of Hydra
    overrides of ``config_name`` (``configs/`` and ``config_dirs``), or None (the defaults).
    The config's ``plugins`` are imported first (docs/extending.md). ``configurator``: an
    object of the configurator protocol to use; the run records it as
    ``"<module>:<class name>"`` (``trainer.configurator``). ``callbacks``: extra
    :class:`~.trainer.Callback` objects. ``named``: ``run_dir`` was named by the user (else
    the first free folder of it; None: whether the overrides name it, and true for a mapping);
    ``job``: a Hydra sweep job's number and overrides."""
    if config is None or (isinstance(config, Sequence) and not isinstance(config, str | bytes)):
        raw = compose(config_name, list(config or []), extra_dirs=config_dirs)
        if named is None:  # run_dir among the overrides, as the script reads its command line
            named = any(str(o).lstrip("+~").startswith("run_dir=") for o in config or [])
    elif isinstance(config, Mapping):
        raw = dict(config)
    else:
        raise TypeError(f"config: a mapping or a list of overrides, got {type(config).__name__}")
    if configurator is not None:
        cls = type(configurator)
        raw["trainer"] = {**(raw.get("trainer") or {}),
                          "configurator": f"{cls.__module__}:{cls.__qualname__}"}
        plugins.load(plugins.check_names(raw.get("plugins")))
    else:
        plugins.load(plugins.requested(raw))
    quiet_libraries()
    named = True if named is None else named
    cfg = load_config(raw)
    cfg.run_dir = run_folder(cfg, named, job)
    _RUN_DIR.append(cfg.run_dir)
    print(f"run folder: {cfg.run_dir}")
    # A resume is read and checked against cfg, and the folder claimed, before anything is
    # built.
    trainer = make_trainer(cfg, resume=cfg.resume or None, configurator=configurator)
    trainer.callbacks.extend(callbacks)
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
            "resumed_from": trainer.resumed_from,
            "stop_signal": trainer.stop_signal,  # SIGINT or SIGTERM stopped it (after a checkpoint)
            "final": {k: val for k, val in last.items() if isinstance(val, int | float)},
            "timings_s": dict(trainer.timings),
        }
        # after the run's own counters are read: the evaluation's inner phases are not the run's
        final = final_evaluation(trainer) if done and cfg.trainer.final_evaluation else None
        summary["final_evaluation"] = final
        # atomically, while the run folder is still this run's
        atomic_write_json(summary, os.path.join(cfg.run_dir, "summary.json"), indent=2)
        if done:  # every iteration's record, for readers without TensorBoard
            atomic_write_json(history, os.path.join(cfg.run_dir, HISTORY), indent=None)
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
                  f"training episode): {_score_text(h)}; wall time "
                  f"{h.get('time/wall_s', float('nan')):.0f} s")
        if "teacher/train_steps" in last:
            t = {k.split("/", 1)[1]: val for k, val in last.items() if k.startswith("teacher/")}
            buf = f", buffer {t['buffer_size']:.0f} of {cfg.teacher.capacity} (scores mean " \
                  f"{t.get('score_mean', float('nan')):.4g})" if "buffer_size" in t else ""
            print(f"teacher {cfg.trainer.configurator}: {t['train_steps']:.0f} training steps, "
                  f"{t.get('eval_only_steps', 0):.0f} evaluation-only steps{buf}; judge it with "
                  f"scripts/robustness.py {cfg.run_dir} --out DIR")
    if final is not None:
        paired = final.get("normalized_score_paired", math.nan)
        print(f"final evaluation (the configurator's deterministic shifts on the final learner): "
              f"S {_score_text(final)}, upper return {final['upper_return']:.3f}" +
              (f"; paired with the oracle's and the fixed episode: S {paired:.3f}"
               if math.isfinite(paired) else ""))
    print(f"checkpoint: {summary['checkpoint']}")
    return json_safe(summary)


def _score_text(rec: dict) -> str:
    """S of a record (a reference's or the final evaluation's), or why it is undefined."""
    why = undefined_score_reason(rec.get("oracle_W_fixed", math.nan),
                                 rec.get("oracle_W_star", math.nan))
    if why or not math.isfinite(rec.get("normalized_score", math.nan)):
        return why or "undefined (no grid reference)"
    fresh = rec.get("normalized_score_fresh", math.nan)
    return (f"{rec['normalized_score']:.3f} (against W*_fresh " +
            (f"{fresh:.3f})" if math.isfinite(fresh) else
             "undefined: on fresh episodes the oracle's path is no better than staying put)"))


def read_run(path: str, plugin_modules: Sequence[str] = (), executor: str = "serial",
             ray_address: str | None = None, device: str = "auto", edit=None):
    """``(point, cfg)`` of a finished (or cut) run, for judging it: its newest good checkpoint
    (or the file ``path``) and the config to rebuild it with. The experiment (env, space,
    learners, upper MDP) is the checkpoint's; where and how it runs (``executor``,
    ``ray_address``, ``device``) and every path (``inner_init``, ``sac.hurl.mc_path``,
    ``resume``) are these arguments' or none, never the file's, and nothing named in the file
    is imported: the modules it names must be in ``plugin_modules`` (this process's command
    line), which are imported here, else :class:`~.config.ConfigError` names them.
    ``edit(raw)``: a script's own changes to the plain config before it is checked."""
    point = read_checkpoint(path)
    raw = copy.deepcopy(dict(point.state.get("config") or {}))
    given = plugins.check_names(list(plugin_modules), "--plugin")
    need = plugins.missing(raw, given)
    if need:
        raise ConfigError([plugins.missing_message(point.path, need, "--plugin ")])
    plugins.load(given, where="--plugin")
    raw.update(plugins=list(given), executor=executor, ray={"address": ray_address},
               device=device, inner_init=None, resume=None, overwrite=False,
               run_dir=point.run_dir)
    sac = dict(raw.get("sac") or {})
    raw["sac"] = {**sac, "hurl": {**(sac.get("hurl") or {}), "mc_path": None}}
    raw["trainer"] = {**(raw.get("trainer") or {}), "progress": False, "tensorboard": False}
    if edit is not None:
        edit(raw)
    return point, load_config(raw, warn_renamed=False)
