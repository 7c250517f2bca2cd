"""Checkpoints: one aggregated state dict per file, written atomically, verified on load.

File layout: ``torch.save({"format_version", "sha256", "payload"})`` where
``payload`` is the ``torch.save`` bytes of the state and ``sha256`` their
digest. A write goes to a temporary file in the same folder, is fsynced, then
renamed over the target (and the folder fsynced), so a crash leaves either the
old file or the new one, never half of one.
"""

from __future__ import annotations

import glob
import hashlib
import io
import os
import re
import tempfile

import torch

FORMAT_VERSION = 1
_NAME = "ckpt_{:08d}.pt"
_PARTIAL = "ckpt_{:08d}p.pt"  # an iteration in progress: sorts after ckpt_<same>.pt
_PATTERN = re.compile(r"ckpt_(\d{8})p?\.pt$")


class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be used (truncated, corrupted, wrong format)."""


def _fsync_dir(path: str) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_torch_save(obj, path: str) -> str:
    """``torch.save(obj)`` to ``path`` through a fsynced temporary file and a rename (plain
    format, for data files read with ``torch.load``); returns ``path``."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=".pt", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)
    return path


def save_atomic(state: dict, path: str) -> str:
    """Write ``state`` to ``path`` atomically as a verified checkpoint; returns ``path``."""
    buf = io.BytesIO()
    torch.save(state, buf)
    payload = buf.getvalue()
    record = {"format_version": FORMAT_VERSION, "sha256": hashlib.sha256(payload).hexdigest(),
              "payload": payload}
    return atomic_torch_save(record, path)


def load_checkpoint(path: str, map_location="cpu") -> dict:
    """Read and verify a checkpoint; raises :class:`CheckpointError` naming the file."""
    try:
        record = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise
    except Exception as err:  # truncated zip, garbage bytes, ...
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(err).__name__}: {err})"
                              ) from None
    if not isinstance(record, dict) or record.get("format_version") != FORMAT_VERSION:
        got = record.get("format_version") if isinstance(record, dict) else type(record).__name__
        raise CheckpointError(f"{path}: unknown checkpoint format {got!r} "
                              f"(expected version {FORMAT_VERSION})")
    payload = record.get("payload")
    if not isinstance(payload, bytes) or hashlib.sha256(payload).hexdigest() != record.get("sha256"):
        raise CheckpointError(f"{path}: checksum mismatch, the file is corrupted")
    return torch.load(io.BytesIO(payload), map_location=map_location, weights_only=False)


def load_any(path: str, map_location="cpu"):
    """A verified checkpoint (checked and unwrapped) or a plain ``torch.save`` file as is."""
    try:
        record = torch.load(path, map_location=map_location, weights_only=False)
    except FileNotFoundError:
        raise
    except Exception as err:
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(err).__name__}: {err})"
                              ) from None
    if isinstance(record, dict) and "format_version" in record and "payload" in record:
        return load_checkpoint(path, map_location)
    return record


def file_sha256(path: str) -> str:
    """SHA-256 of a whole file (the digest a run's checkpoint lists for each group file)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def checkpoint_path(run_dir: str, iteration: int, partial: bool = False) -> str:
    return os.path.join(run_dir, "checkpoints", (_PARTIAL if partial else _NAME).format(iteration))


def list_checkpoints(run_dir: str) -> list[str]:
    """Checkpoints of a run folder, oldest first."""
    files = glob.glob(os.path.join(run_dir, "checkpoints", "ckpt_*.pt"))
    return sorted(f for f in files if _PATTERN.search(f))


def save_run_checkpoint(state: dict, run_dir: str, iteration: int, keep: int = 3,
                        partial: bool = False) -> str:
    """Write ``ckpt_<iteration>.pt`` (``...p.pt`` when ``partial``) under ``run_dir/checkpoints``
    and keep the last ``keep``."""
    path = save_atomic(state, checkpoint_path(run_dir, iteration, partial))
    for old in list_checkpoints(run_dir)[:-keep] if keep > 0 else []:
        try:
            os.unlink(old)
        except OSError:
            pass
    return path


def load_latest(run_dir: str, map_location="cpu") -> tuple[dict, str, list[str]]:
    """The newest good checkpoint of a run folder (or a checkpoint file itself).

    Falls back to older ones when the newest is corrupted. Returns
    ``(state, path, skipped)`` where ``skipped`` lists the unusable files with
    their error. Raises ``FileNotFoundError`` when there is none, and
    :class:`CheckpointError` when none is usable.
    """
    if os.path.isfile(run_dir):
        return load_checkpoint(run_dir, map_location), run_dir, []
    files = list_checkpoints(run_dir)
    if not files:
        raise FileNotFoundError(f"{run_dir}: no checkpoints (expected {run_dir}/checkpoints/ckpt_*.pt)")
    skipped = []
    for path in reversed(files):
        try:
            return load_checkpoint(path, map_location), path, skipped
        except CheckpointError as err:
            skipped.append(str(err))
    raise CheckpointError(f"{run_dir}: no usable checkpoint; " + "; ".join(skipped))
