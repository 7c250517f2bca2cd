"""The tasks a run of the experiment runner (:mod:`.runner`) may name, each a plain function of
JSON data that resumes from its own folder.

- :func:`bilevel`: one bi-level run (:func:`bilevel_torchrl.api.train`, what
  ``scripts/train_bilevel.py`` runs) of a config name and overrides, in its folder;
- :func:`curve`: one inner-learner curve (:func:`.curves.run_curve`, the HuRL experiments);
- :func:`offline_data`: offline data of a set of policies (:func:`.inner_init.make_offline_data`).
"""

from __future__ import annotations

import hashlib
import json
import os

from .. import plugins
from ..api import HISTORY, train
from ..checkpoint import list_checkpoints
from ..config import CONFIG_DIR, compose, load_config
from ..records import read_json
from .curves import run_curve
from .inner_init import make_offline_data

SUMMARY = "summary.json"


class RunStopped(RuntimeError):
    """A run that stopped before its last iteration (a stop signal): its checkpoint is kept,
    and the grid it belongs to stops too."""


def read_summary(folder: str) -> dict | None:
    """The ``summary.json`` of a run folder, or None."""
    return read_json(os.path.join(folder, SUMMARY))


def finished(folder: str) -> bool:
    """Whether the run in ``folder`` ran all its iterations (a stopped run writes its summary
    too, with ``stopped_early``)."""
    s = read_summary(folder)
    return s is not None and not s.get("stopped_early") and s.get("partial") is None


def read_history(folder: str) -> list[dict]:
    """A finished run's per-iteration records: its ``history.json``, else (a run from before
    that file) the history in its newest checkpoint."""
    path = os.path.join(folder, HISTORY)
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    from ..checkpoint import load_checkpoint

    found = list_checkpoints(folder)
    return load_checkpoint(found[-1])["history"] if found else []


def check_bilevel(folder: str, config_name: str, overrides: list[str],
                  config_dir: str | None = None, placement: str = "local") -> str:
    """The config of a :func:`bilevel` run, composed and checked (its plugins imported) as the
    run will be: raises ``ConfigError`` (a ValueError) before any work. Returns its digest,
    which changes with any field of the composed config: the run's arguments name a config
    file, and an edit of that file makes another run of the same arguments."""
    raw = compose(config_name, [*overrides, f"run_dir={folder}"], config_dir or CONFIG_DIR)
    plugins.load(plugins.requested(raw))
    load_config(raw)
    return config_digest(raw)


#: Where a run keeps its files, not what it computes: left out of its digest, so that the same
#: run in another folder or on another machine (a CSV's row, :func:`.runner.run_grid`'s
#: ``recorded``) has the same digest.
PLACE_KEYS = ("run_dir", "resume", "overwrite")


def config_digest(raw: dict) -> str:
    """16 hex digits of the sha256 of a composed config, less :data:`PLACE_KEYS`; a warm
    start (``inner_init``) counts by its file name (its folder is the machine's)."""
    data = {k: v for k, v in raw.items() if k not in PLACE_KEYS}
    if data.get("inner_init"):
        data["inner_init"] = os.path.basename(str(data["inner_init"]))
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def bilevel(folder: str, config_name: str, overrides: list[str], config_dir: str | None = None,
            placement: str = "local") -> dict:
    """One bi-level run of ``configs/<config_name>.yaml`` (or ``config_dir``'s) with
    ``overrides``, in ``folder``: resumed when the folder has checkpoints, skipped when it has
    finished (its summary is returned). Inside a Ray task (``placement="ray"``) the run's lane
    groups run in the task's process (``executor=serial``, the same numbers): the grid's
    tasks are what fill the CPUs. Returns the run's summary."""
    extra = [f"run_dir={folder}", "trainer.progress=false"]
    if placement == "ray":
        extra.append("executor=serial")
    raw = compose(config_name, [*overrides, *extra], config_dir or CONFIG_DIR)
    have = read_summary(folder)
    saved = list_checkpoints(folder)
    asked_again = os.path.exists(os.path.join(folder, "run_result.json"))  # with other kwargs
    if finished(folder) and not asked_again and \
            have["iterations"] >= load_config(raw).trainer.outer_iterations:
        return have  # finished before the runner recorded it
    if saved:  # a cut run, or one asked again: the resume checks what may change
        raw["resume"] = folder
    elif asked_again:
        raise RuntimeError(f"{folder}: finished with other arguments and its checkpoints are "
                           f"gone; run the new ones in another folder")
    elif have is not None:  # stopped before its first checkpoint: nothing of it to go on from
        raw["overwrite"] = True
    summary = train(raw)
    if summary["stopped_early"] or summary["partial"] is not None:
        raise RunStopped(f"{folder}: stopped at outer iteration {summary['iterations']}; "
                         f"rerun to resume it")
    return summary


def curve(**kwargs) -> dict:
    """:func:`.curves.run_curve` of ``kwargs``."""
    return run_curve(**kwargs)


def offline_data(**kwargs) -> dict:
    """:func:`.inner_init.make_offline_data` of ``kwargs``."""
    return make_offline_data(**kwargs)
