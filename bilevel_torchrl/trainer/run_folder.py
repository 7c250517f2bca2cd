"""A run folder is the user's data: it holds one run, and one process writes to it.

:func:`claim` is called before anything is built: it creates the folder (a clear error when
it cannot be), takes its lock (a second process on the folder stops at once, naming the
process that holds it; a lock of a killed process is released by the system, so it is
taken over), and refuses a folder that already holds a run unless the run is resumed or
``overwrite`` clears it. :func:`next_free` is the habit of Stable-Baselines3's run names
(``runs/bilevel``, ``runs/bilevel_1``, ...) for a run folder the user did not name.
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import os

LOCK = ".lock"
#: What a bi-level run writes into its folder: the files that show it holds a run, and
#: what ``overwrite`` removes (and nothing else).
#: A run is there once it has saved something to continue from (or finished); a folder
#: with only the events of a run cut before its first checkpoint is started again.
RUN_PATTERNS = ("checkpoints/ckpt_*.pt", "groups/*.pt", "summary.json")
#: Every file a bi-level run writes, by name pattern: what a restart of a cut run and
#: ``overwrite`` remove, one file at a time (a folder is removed only once empty).
RUN_FILES = ("checkpoints/ckpt_*.pt", "checkpoints/evaluate_*.png", "groups/group*_*.pt",
             "tb/outer/events.out.tfevents.*", "tb/inner/events.out.tfevents.*",
             "summary.json", "history.json")
#: The same for a stand-alone inner run (scripts/train_sac.py).
SAC_PATTERNS = ("ckpt.pt", "final_eval.json")
SAC_FILES = ("ckpt.pt", "final_eval.json", "evals.jsonl", "tb/events.out.tfevents.*",
             "policies/actor_*.pt")
#: Files a run folder may hold that a restart keeps: the lock, the experiment runner's
#: records of the run (experiments.runner), the records experiment scripts keep beside it,
#: and unfinished atomic writes (``.tmp_*``, removed).
KEPT = (LOCK, "run_spec.json", "run_result.json", "stdout.log", "process_wall.json",
        "final_evaluation*.json", "curve.json")
#: Unfinished atomic writes (``.tmp_*``) in the folder and in its sub-folders.
_TMP = (".tmp_*", "*/.tmp_*", "*/*/.tmp_*")


class RunFolderError(RuntimeError):
    """A run folder cannot be used: it holds another run, another process writes to it, or
    it cannot be created."""


def holds_run(run_dir: str, patterns: tuple[str, ...] = RUN_PATTERNS) -> bool:
    """Whether ``run_dir`` holds a run's files (a bi-level run's checkpoints, lane-group
    files, TensorBoard events or summary; ``patterns``: another kind of run's)."""
    return any(glob.glob(os.path.join(run_dir, p)) for p in patterns)


def next_free(run_dir: str) -> str:
    """``run_dir`` when it holds no run, else the first of ``run_dir_1``, ``run_dir_2``, ...
    that does not."""
    path, n = run_dir.rstrip(os.sep) or run_dir, 0
    candidate = path
    while holds_run(candidate) or _in_use(candidate):
        n += 1
        candidate = f"{path}_{n}"
    return candidate


def _in_use(run_dir: str) -> bool:
    """Whether a live process holds ``run_dir``'s lock (a killed one's is free)."""
    try:
        fd = os.open(os.path.join(run_dir, LOCK), os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing releases a lock taken here


class RunLock:
    """The exclusive lock of a run folder (``flock`` on ``<run_dir>/.lock``, which records
    the holder's process id); released by :meth:`release` or by the process's end. The lock
    file stays: unlinking it would let two processes lock two different files."""

    def __init__(self, run_dir: str, fd: int):
        self.run_dir, self._fd = run_dir, fd

    def release(self) -> None:
        if self._fd is None:
            return
        os.close(self._fd)
        self._fd = None


def _lock(run_dir: str) -> RunLock:
    path = os.path.join(run_dir, LOCK)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = "?"
        with contextlib.suppress(OSError, ValueError):
            holder = os.pread(fd, 32, 0).decode().strip() or "?"
        os.close(fd)
        raise RunFolderError(
            f"run_dir: {run_dir} is in use by process {holder} (one "
            f"process writes to a run folder; wait for it, or give this run another run_dir)"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return RunLock(run_dir, fd)


def claim(run_dir: str, *, resumed: bool = False, overwrite: bool = False,
          patterns: tuple[str, ...] = RUN_PATTERNS, files: tuple[str, ...] = RUN_FILES,
          resume_hint: str = "resume") -> RunLock:
    """Make ``run_dir`` this run's: create it, lock it, and refuse it when it holds another
    run (``resumed``: it is this run's own; ``overwrite``: its run files are removed first).
    ``patterns``, ``files`` and ``resume_hint`` (the key that resumes) are a bi-level run's
    by default. Raises :class:`RunFolderError`, before any work."""
    run_dir = os.path.abspath(run_dir)
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        raise RunFolderError(f"run_dir: {run_dir} is a file, not a folder")
    try:
        os.makedirs(run_dir, exist_ok=True)
        lock = _lock(run_dir)
    except RunFolderError:
        raise
    except OSError as err:
        raise RunFolderError(f"run_dir: cannot write to {run_dir} "
                             f"({err.strerror or err})") from None
    own = _matching(run_dir, files)
    cut = not holds_run(run_dir, patterns) and bool(own)
    if not resumed:  # the run's own folders hold only what a run writes there
        _refuse_others(run_dir, lock, own, {f.split("/")[0] for f in files if "/" in f})
    if holds_run(run_dir, patterns) and not resumed or cut:
        if not overwrite and not cut:
            lock.release()
            how = f"{resume_hint}={run_dir}" if resume_hint == "resume" else resume_hint
            raise RunFolderError(
                f"run_dir: {run_dir} already holds a run; continue it with {how}, "
                f"or give a new run_dir (overwrite=true clears it)")
        # Nothing is removed that a run did not write: a folder that also holds other
        # files stops the run instead, naming them.
        _refuse_others(run_dir, lock, own, None)
        for f in own + _matching(run_dir, _TMP):
            os.unlink(f)
        for d in sorted({os.path.dirname(f) for f in own}, key=len, reverse=True):
            while d != run_dir and os.path.isdir(d) and not os.listdir(d):
                os.rmdir(d)  # only the folders this removal emptied
                d = os.path.dirname(d)
    return lock


def _refuse_others(run_dir: str, lock: RunLock, own: list[str], folders) -> None:
    """Stop (releasing ``lock``) when ``run_dir`` (or only its sub-folders ``folders``)
    holds files other than ``own``, the kept ones and unfinished atomic writes."""
    found = _matching(run_dir, ("**/*",), files=True)
    if folders is not None:
        found = [f for f in found if os.path.relpath(f, run_dir).split(os.sep)[0] in folders]
    other = sorted(set(found) - set(own) - set(_matching(run_dir, (*KEPT, *_TMP))))
    if other:
        lock.release()
        shown = ", ".join(os.path.relpath(f, run_dir) for f in other[:3])
        more = f" and {len(other) - 3} more" if len(other) > 3 else ""
        raise RunFolderError(
            f"run_dir: {run_dir} holds files a run does not write ({shown}{more}); nothing "
            f"of them is removed or mixed with a run's: move them, or give a new run_dir")


def _matching(run_dir: str, patterns, files: bool = False) -> list[str]:
    """The files under ``run_dir`` that match ``patterns`` (``files``: regular files only,
    hidden ones included)."""
    out = []
    for p in patterns:
        for f in glob.glob(os.path.join(run_dir, p), recursive=True, include_hidden=True):
            if not files or os.path.isfile(f) or os.path.islink(f):
                out.append(f)
    return sorted(set(out))
