"""A run's checkpoints: written after the lane groups have written theirs, read back for a
resume (the one reading of a run's checkpoint: ``NestedTrainer.resume``,
``factory.make_trainer(cfg, resume=...)`` and the scripts all come through here)."""

from __future__ import annotations

import glob
import os
import sys
from dataclasses import dataclass

from .._validate import MAX_COUNT
from ..checkpoint import (
    CheckpointError,
    CheckpointWriteError,
    list_checkpoints,
    load_latest,
    save_run_checkpoint,
)
from ..guards import NonFiniteError, nonfinite_entries

#: The ``kind`` of ``NestedTrainer.state_dict``.
TRAINER_KIND = "bilevel_torchrl.NestedTrainer"


@dataclass
class ResumePoint:
    """A run checkpoint read back: its state, its file, and the run folder it lives in."""

    state: dict
    path: str
    run_dir: str


def read_checkpoint(path: str) -> ResumePoint:
    """The newest good checkpoint of a run folder (or a checkpoint file): read as data,
    verified, and checked to be a bi-level trainer's; skipped damaged ones are reported."""
    state, used, skipped = load_latest(path)
    for s in skipped:
        print(f"warning: skipped checkpoint: {s}", file=sys.stderr)
    if not isinstance(state, dict) or state.get("kind") != TRAINER_KIND:
        raise CheckpointError(f"{used}: not a train_bilevel.py checkpoint")
    return ResumePoint(state, used, run_folder_of(used))


def run_folder_of(path: str) -> str:
    """The run folder of a checkpoint file: ``RUN/checkpoints/ckpt_*.pt`` is RUN's; a file
    anywhere else is its own folder's (the paths it lists stay inside that)."""
    folder = os.path.dirname(os.path.abspath(path))
    return os.path.dirname(folder) if os.path.basename(folder) == "checkpoints" else folder


def write_checkpoint(trainer, partial: bool = False) -> str | None:
    """Each lane group writes its file (atomically, in its own process), then the trainer's
    checkpoint lists those files with their SHA-256; files no kept checkpoint lists go."""
    if not trainer.run_dir:
        return None
    run_dir, it = trainer.run_dir, trainer.iteration
    tag = f"{it:08d}" + ("p" if partial else "")
    last = f"the last good checkpoint is {trainer.last_checkpoint or 'none (no iteration saved)'}"
    bad = nonfinite_entries(trainer.configurator.state_dict())
    if bad:  # never saved as a good checkpoint: the last one stands
        raise NonFiniteError(f"outer iteration {it}: the configurator's {', '.join(bad[:4])} hold "
                             f"NaN or inf, so they are not saved; {last}", names_last_good=True)
    try:
        files = trainer.executor.save(run_dir, tag)
        path = save_run_checkpoint(trainer.state_dict(files), run_dir, it,
                                   trainer.cfg.keep_checkpoints, partial=partial)
    except (CheckpointWriteError, NonFiniteError) as err:  # the last good checkpoint stands
        _prune_group_files(run_dir)  # no group file without its checkpoint
        kw = {"names_last_good": True} if isinstance(err, NonFiniteError) else {}
        raise type(err)(f"outer iteration {it}: {err}; {last}", **kw) from None
    trainer.group_files = files
    _prune_group_files(run_dir)
    trainer.last_checkpoint = path
    return path


#: The errors of a checkpoint entry that does not fit the run (a reshaped tensor, a missing
#: key, a wrong type): reported as one line naming the entry.
_ENTRY_ERRORS = (RuntimeError, KeyError, TypeError, ValueError, IndexError, AttributeError)


def load_entry(name: str, load, *args) -> None:
    """``load(*args)``: one entry of a checkpoint into the run; an entry that does not fit
    the run's config is a :class:`CheckpointError` naming it."""
    try:
        load(*args)
    except CheckpointError:
        raise
    except _ENTRY_ERRORS as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(f"checkpoint entry {name}: does not fit this run's config "
                              f"({first[:300]})") from None


def counter(state: dict, name: str) -> int:
    """A counter of a checkpoint: an int in [0, MAX_COUNT], else a :class:`CheckpointError`."""
    val = state.get(name)
    if isinstance(val, bool) or not isinstance(val, int) or not 0 <= val <= MAX_COUNT:
        raise CheckpointError(f"checkpoint entry {name}: must be a count in [0, {MAX_COUNT}], "
                              f"got {val!r}")
    return val


def _prune_group_files(run_dir: str) -> None:
    kept = {os.path.basename(c)[len("ckpt_"):-len(".pt")] for c in list_checkpoints(run_dir)}
    for f in glob.glob(os.path.join(run_dir, "groups", "group*_*.pt")):
        tag = os.path.basename(f).rsplit("_", 1)[-1][:-len(".pt")]
        if tag not in kept:
            try:
                os.unlink(f)
            except OSError:
                pass
