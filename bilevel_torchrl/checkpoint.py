"""Checkpoints: one aggregated state dict per file, written atomically, verified on load.

File layout: ``torch.save({"format_version", "sha256", "payload"})`` where
``payload`` is the ``torch.save`` bytes of the state and ``sha256`` their
digest. A write goes to a temporary file in the same folder, is fsynced, then
renamed over the target (and the folder fsynced), so a crash leaves either the
old file or the new one, never half of one.

Checkpoints are data, not code: every file is read with PyTorch's weights-only
unpickler, which builds tensors, TensorDicts and plain containers (dicts, lists,
tuples, numbers, strings, bytes) and refuses any other global *before* calling
anything, so a crafted file cannot run code. NumPy arrays (the NumPy RNG state)
are written as marked plain dicts of bytes (:func:`encode`) and rebuilt on load.
Version 1 files, written before that, held the NumPy RNG key as a pickled
``uint32`` array: for them, and them only, exactly the globals that rebuild such an
array are allowed. The SHA-256 proves that the payload is intact, not who wrote it.
"""

from __future__ import annotations

import glob
import hashlib
import io
import os
import pickle
import re
import tempfile

import numpy as np
import tensordict  # noqa: F401  (registers TensorDict with the weights-only unpickler)
import torch

FORMAT_VERSION = 2
"""1: NumPy arrays pickled as such; 2: NumPy arrays encoded as plain data (:func:`encode`)."""
_NAME = "ckpt_{:08d}.pt"
_PARTIAL = "ckpt_{:08d}p.pt"  # an iteration in progress: sorts after ckpt_<same>.pt
_PATTERN = re.compile(r"ckpt_(\d{8})p?\.pt$")
_NDARRAY = "__bilevel_torchrl.ndarray__"  # marks an encoded NumPy array or scalar

# Version 1 only: what rebuilds the uint32 key of a pickled NumPy RNG state (NumPy 2
# names, and NumPy 1's name of the same function); no other dtype, no object arrays.
_V1_NUMPY = [np._core.multiarray._reconstruct,
             (np._core.multiarray._reconstruct, "numpy.core.multiarray._reconstruct"),
             np.ndarray, np.dtype, np.dtypes.UInt32DType]


class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be used (truncated, corrupted, wrong format)."""


class CheckpointWriteError(CheckpointError):
    """A file could not be written (a full disk, a read-only folder): nothing half-written
    is left, and the files written before it are as they were."""


class UnsafeCheckpointError(CheckpointError):
    """A file that needs a type the weights-only unpickler refuses (nothing of it ran)."""


class NewerFormatError(CheckpointError):
    """A checkpoint written by a newer format version than this code reads."""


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


def atomic_write(path: str, write, binary: bool = True) -> str:
    """``write(f)`` into a temporary file in ``path``'s folder, fsynced, then renamed over
    ``path`` (and the folder fsynced): a reader sees the old file or the new one, never half
    of one. Returns ``path``."""
    folder = os.path.dirname(os.path.abspath(path))
    tmp = None
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=os.path.splitext(path)[1], dir=folder)
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:  # ENOSPC, EROFS, EACCES, ...
        _drop(tmp)
        raise CheckpointWriteError(f"{path}: cannot write it ({err.strerror or err})") from None
    except BaseException:
        _drop(tmp)
        raise
    _fsync_dir(folder)
    return path


def _drop(tmp: str | None) -> None:
    if tmp is not None and os.path.exists(tmp):
        os.unlink(tmp)


def _torch_bytes(obj) -> bytes:
    """``torch.save(obj)`` in memory: writing the bytes then reports a full disk as the
    OSError it is (torch's own writer turns it into an opaque RuntimeError)."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def save_data(obj, path: str) -> str:
    """``torch.save(obj)`` to ``path`` atomically (plain format, for data files read with
    ``load_data``); returns ``path``."""
    data = _torch_bytes(obj)
    return atomic_write(path, lambda f: f.write(data))


# ------------------------------------------------------------------ plain data
def encode(obj):
    """``obj`` with every NumPy array or scalar inside dicts, lists and tuples replaced by
    a marked dict of its bytes, dtype and shape (plain data); containers without one are
    returned as they are (a module's state dict keeps its ``_metadata``)."""
    if isinstance(obj, np.ndarray | np.generic):
        a = np.asarray(obj)
        if a.dtype.hasobject:
            raise TypeError(f"checkpoint: cannot store a NumPy array of Python objects ({a.dtype})")
        raw = a.tobytes()
        raw = torch.frombuffer(bytearray(raw), dtype=torch.uint8) if raw else \
            torch.zeros(0, dtype=torch.uint8)
        return {_NDARRAY: raw, "dtype": a.dtype.str, "shape": tuple(a.shape),
                "scalar": isinstance(obj, np.generic)}
    return _map_children(obj, encode)


def decode(obj):
    """The inverse of :func:`encode`."""
    if isinstance(obj, dict) and _NDARRAY in obj:
        dtype = np.dtype(obj["dtype"])
        if dtype.hasobject:
            raise ValueError(f"a NumPy array of dtype {dtype} (Python objects)")
        a = np.frombuffer(obj[_NDARRAY].numpy().tobytes(), dtype=dtype)
        a = a.reshape(obj["shape"]).copy()
        return a[()] if obj.get("scalar") else a
    return _map_children(obj, decode)


def _map_children(obj, fn):
    if type(obj) in (list, tuple):
        new = [fn(x) for x in obj]
        if any(n is not o for n, o in zip(new, obj, strict=True)):
            return type(obj)(new)
        return obj
    if isinstance(obj, dict):
        new = {k: fn(x) for k, x in obj.items()}
        if any(new[k] is not x for k, x in obj.items()):
            out = obj.copy()  # keeps the dict's type (OrderedDict) and attributes' absence
            out.update(new)
            if hasattr(obj, "_metadata"):
                out._metadata = obj._metadata
            return out
        return obj
    return obj


def _refused(err: Exception) -> str | None:
    """The global or type that the weights-only unpickler refused, from its message."""
    msg = str(err)
    if "WeightsUnpickler error" not in msg and "Weights only load failed" not in msg:
        return None
    for pattern in (r"GLOBAL (\S+)", r"but got <class '([^']+)'>",
                    r"unrecognized function (.+?)(?: which belongs to|$)"):
        m = re.search(pattern, msg, re.MULTILINE)
        if m:
            name = m.group(1).rstrip(".")
            return name if "." in name else f"builtins.{name}"  # torch drops "builtins."
    return None  # another unpickling failure (damage): not a refusal


def _is_raw_pickle(source) -> bool:
    """Whether ``source`` (a path or a binary buffer) starts like a pickle stream (its PROTO
    opcode, protocol 2 to 5) rather than torch's zip format or garbage."""
    try:
        if isinstance(source, str | os.PathLike):
            with open(source, "rb") as f:
                head = f.read(2)
        else:
            pos = source.tell()
            source.seek(0)
            head = source.read(2)
            source.seek(pos)
    except (OSError, AttributeError, ValueError):
        return False
    return len(head) == 2 and head[0] == 0x80 and 2 <= head[1] <= 5


def _weights_only_load(source, path: str, map_location, allow=()):
    """``torch.load(source, weights_only=True)``; a refused type gives
    :class:`UnsafeCheckpointError` naming ``path`` and the type, other failures
    :class:`CheckpointError`."""
    try:
        with torch.serialization.safe_globals(list(allow)):
            return torch.load(source, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as err:  # refused globals; truncated zip, garbage bytes, ...
        name = _refused(err) if isinstance(err, pickle.UnpicklingError) else None
        if name is not None:
            raise UnsafeCheckpointError(
                f"{path}: refused to load {name}: a checkpoint may hold only tensors and plain "
                f"data, and nothing in this file was run") from None
        if _is_raw_pickle(source):
            # a pickle stream, not torch's format (a plain pickle.dump file, say): refused as
            # unsafe, never read as damage that an older checkpoint could stand in for
            raise UnsafeCheckpointError(
                f"{path}: refused: the weights-only loader cannot read it as tensors and plain "
                f"data (not a file this project wrote), and nothing in this file was run"
            ) from None
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(err).__name__}: "
                              f"{str(err).strip().splitlines()[0] if str(err).strip() else ''})"
                              ) from None


def load_data(path: str, map_location="cpu"):
    """A plain ``torch.save`` data file (offline data, a policy snapshot), read weights-only."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    return _weights_only_load(path, path, map_location)


# ------------------------------------------------------------------ checkpoints
def save_checkpoint(state: dict, path: str) -> str:
    """Write ``state`` to ``path`` atomically as a verified checkpoint; returns ``path``."""
    buf = io.BytesIO()
    torch.save(encode(state), buf)
    payload = buf.getvalue()
    record = {"format_version": FORMAT_VERSION, "sha256": hashlib.sha256(payload).hexdigest(),
              "payload": payload}
    return save_data(record, path)


def _is_record(obj) -> bool:
    return isinstance(obj, dict) and "format_version" in obj and "payload" in obj


def _unwrap(record, path: str, map_location):
    """The state of a checkpoint record: version checked, checksum verified, decoded."""
    got = record.get("format_version") if isinstance(record, dict) else type(record).__name__
    if isinstance(got, int) and not isinstance(got, bool) and got > FORMAT_VERSION:
        raise NewerFormatError(f"{path}: written by a newer format version {got} (this code "
                               f"reads up to {FORMAT_VERSION})")
    if got not in range(1, FORMAT_VERSION + 1) or isinstance(got, bool):
        raise CheckpointError(f"{path}: unknown checkpoint format {got!r} "
                              f"(expected version 1 to {FORMAT_VERSION})")
    payload = record.get("payload")
    if not isinstance(payload, bytes) or hashlib.sha256(payload).hexdigest() != record.get("sha256"):
        raise CheckpointError(f"{path}: checksum mismatch, the file is corrupted")
    state = _weights_only_load(io.BytesIO(payload), path, map_location,
                               allow=_V1_NUMPY if got == 1 else ())
    try:
        return decode(state)
    except (ValueError, TypeError, KeyError) as err:
        raise CheckpointError(f"{path}: a malformed NumPy array record ({err})") from None


def load_checkpoint(path: str, map_location="cpu") -> dict:
    """Read and verify a checkpoint; raises :class:`CheckpointError` naming the file."""
    return _unwrap(_weights_only_load(path, path, "cpu"), path, map_location)


def load_any(path: str, map_location="cpu"):
    """A verified checkpoint (checked and unwrapped) or a plain ``torch.save`` file as is;
    both read weights-only."""
    record = _weights_only_load(path, path, map_location)
    if _is_record(record):
        return _unwrap(record, path, map_location)
    return record


def file_sha256(path: str) -> str:
    """SHA-256 of a whole file (the digest a run's checkpoint lists for each group file)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def inside(run_dir: str, rel, what: str = "a file") -> str:
    """``run_dir/rel`` when it resolves (symlinks included) inside the run folder ``run_dir``;
    a path read from a file is data, and may not lead out of its run folder."""
    if not isinstance(rel, str) or not rel:
        raise CheckpointError(f"{run_dir}: {what} path must be a non-empty string, got {rel!r}")
    root = os.path.realpath(run_dir)
    path = os.path.realpath(os.path.join(run_dir, rel))
    if os.path.commonpath([root, path]) != root or path == root:
        raise CheckpointError(f"{run_dir}: refused {what} {rel!r}: it resolves to {path}, outside "
                              f"the run folder")
    return path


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
    path = save_checkpoint(state, checkpoint_path(run_dir, iteration, partial))
    # never the one just written, whatever sorts after it
    for old in [f for f in (list_checkpoints(run_dir)[:-keep] if keep > 0 else []) if f != path]:
        try:
            os.unlink(old)
        except OSError:
            pass
    return path


def load_latest(run_dir: str, map_location="cpu") -> tuple[dict, str, list[str]]:
    """The newest good checkpoint of a run folder (or a checkpoint file itself).

    Falls back to older ones when the newest is damaged (not when it holds a refused
    type or comes from a newer format version: those stop). Returns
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
        inside(run_dir, os.path.relpath(path, run_dir), "checkpoint")  # a symlink out: refused
        try:
            return load_checkpoint(path, map_location), path, skipped
        except (UnsafeCheckpointError, NewerFormatError):
            raise  # not damage: an older checkpoint would hide it
        except CheckpointError as err:
            skipped.append(str(err))
    raise CheckpointError(f"{run_dir}: no usable checkpoint; " + "; ".join(skipped))
