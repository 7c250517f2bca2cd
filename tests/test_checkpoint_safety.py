"""Checkpoints are data, not code: weights-only loading everywhere, clear refusals, versions."""

import hashlib
import io
import json
import os
import random
import sys

import _script  # tests/_script.py: scripts as forked processes
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from bilevel_torchrl.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    NewerFormatError,
    UnsafeCheckpointError,
    load_any,
    load_checkpoint,
    load_data,
    load_latest,
    save_checkpoint,
    save_run_checkpoint,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class _System:
    """Unpickling this runs ``os.system(command)`` (the module ``posix`` is on torch's blocklist)."""

    def __init__(self, command):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


class _Exec:
    """Unpickling this runs ``exec(code)`` (``builtins``: refused as not allowlisted)."""

    def __init__(self, code):
        self.code = code

    def __reduce__(self):
        return (exec, (self.code,))


def record(state, version=1) -> dict:
    """A record as save_checkpoint lays it out, around any ``torch.save``-able state."""
    buf = io.BytesIO()
    torch.save(state, buf)
    payload = buf.getvalue()
    return {"format_version": version, "sha256": hashlib.sha256(payload).hexdigest(),
            "payload": payload}


def craft(path, marker, kind="system"):
    """A valid record (correct SHA-256) whose payload writes ``marker`` when unpickled."""
    evil = _System(f"touch {marker}") if kind == "system" else _Exec(f"open({str(marker)!r}, 'w')")
    torch.save(record({"kind": "bilevel_torchrl.NestedTrainer", "config": {}, "x": evil}), path)
    return str(path)


def script(name, *args):
    return _script.run([sys.executable, os.path.join(ROOT, "scripts", name), *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)


@pytest.mark.parametrize("kind,refused", [("system", "posix.system"), ("exec", "builtins.exec")])
def test_crafted_record_is_refused_in_process_and_runs_nothing(tmp_path, kind, refused):
    marker = tmp_path / "MARKER"
    path = craft(tmp_path / "evil.pt", marker, kind)
    for load in (load_checkpoint, load_any, load_latest):
        with pytest.raises(UnsafeCheckpointError, match=rf"evil\.pt: refused to load {refused}"):
            load(path)
    assert not marker.exists()


@pytest.mark.parametrize("how", ["resume", "inner_init", "evaluate"])
def test_crafted_checkpoint_through_the_scripts_runs_nothing_and_exits_2(tmp_path, how):
    marker = tmp_path / "MARKER"
    path = craft(tmp_path / "evil.pt", marker)
    if how == "evaluate":
        r = script("evaluate.py", path, "--no-plot")
    else:
        r = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={tmp_path / 'run'}",
                   f"{how}={path}")
    assert r.returncode == 2, r.stderr
    assert not marker.exists()
    last = r.stderr.strip().splitlines()[-1]
    assert f"{path}: refused to load posix.system" in last, r.stderr
    assert "Traceback" not in r.stderr and "HYDRA_FULL_ERROR" not in r.stderr


def test_a_refused_newest_checkpoint_stops_a_resume_rather_than_falling_back(tmp_path):
    save_run_checkpoint({"i": 1}, str(tmp_path), 1)
    marker = tmp_path / "MARKER"
    craft(tmp_path / "checkpoints" / "ckpt_00000002.pt", marker, "exec")
    with pytest.raises(UnsafeCheckpointError, match="ckpt_00000002.pt: refused to load"):
        load_latest(str(tmp_path))
    assert not marker.exists()


def test_plain_data_files_are_read_weights_only(tmp_path):
    from bilevel_torchrl.inner.hurl import load_offline

    marker = tmp_path / "MARKER"
    bad = tmp_path / "offline.pt"
    torch.save({"observation": torch.zeros(2, 3), "x": _Exec(f"open({str(marker)!r}, 'w')")}, bad)
    for load in (load_data, load_any, load_offline):  # MC/BC data, policy snapshots
        with pytest.raises(UnsafeCheckpointError, match=r"offline\.pt: refused to load builtins\.exec"):
            load(str(bad))
    assert not marker.exists()
    good = tmp_path / "good.pt"
    torch.save({"observation": torch.zeros(2, 3), "action": torch.zeros(2, 1),
                "mc_return": torch.zeros(2), "gamma": torch.tensor(0.9)}, good)
    assert load_offline(str(good))["observation"].shape == (2, 3)


def test_the_state_a_run_needs_round_trips_as_plain_data(tmp_path):
    from torch import nn

    random.seed(3)
    np.random.seed(3)
    bn = nn.BatchNorm1d(2).state_dict()  # an OrderedDict with _metadata (module versions)
    state = {"rng": {"numpy": np.random.get_state(), "python": random.getstate(),
                     "torch": torch.get_rng_state()},
             "history": [{"J": 1.5, "n": np.float64(2.0)}],
             "partial": {"steps": [TensorDict({"a": torch.ones(2, 1)}, [2])], "k": 1},
             "module": bn, "empty": np.zeros((0, 3), np.float32)}
    path = save_checkpoint(state, str(tmp_path / "s.pt"))
    raw = torch.load(path, weights_only=True)  # the record itself is plain
    assert raw["format_version"] == FORMAT_VERSION
    # ... and so is the payload: no NumPy global is needed to read it
    torch.load(io.BytesIO(raw["payload"]), weights_only=True)
    got = load_checkpoint(path)
    np_state = got["rng"]["numpy"]
    assert np_state[0] == "MT19937" and np_state[1].dtype == np.uint32
    assert np.array_equal(np_state[1], state["rng"]["numpy"][1])
    assert np_state[2:] == state["rng"]["numpy"][2:] and got["rng"]["python"] == random.getstate()
    assert isinstance(got["history"][0]["n"], np.float64) and got["history"][0]["n"] == 2.0
    assert isinstance(got["partial"]["steps"][0], TensorDict)
    assert got["module"]._metadata == bn._metadata
    assert got["empty"].shape == (0, 3) and got["empty"].dtype == np.float32
    np.random.set_state(np_state)
    assert np.random.rand() == (np.random.seed(3), np.random.rand())[1]


def test_old_format_files_load_with_their_numpy_rng_state_and_nothing_more(tmp_path):
    # Version 1 (written before checkpoints were plain data): the NumPy RNG state pickled as is.
    old = tmp_path / "v1.pt"
    torch.save(record({"rng": {"numpy": np.random.get_state()}, "w": torch.ones(2)}), old)
    got = load_checkpoint(str(old))
    assert got["rng"]["numpy"][1].dtype == np.uint32 and torch.equal(got["w"], torch.ones(2))
    # any other NumPy dtype (or a Python-object array) is refused, even in version 1
    for arr, name in ((np.zeros(2), "Float64DType"), (np.array([None]), "ObjectDType")):
        torch.save(record({"a": arr}), old)
        with pytest.raises(UnsafeCheckpointError, match=f"refused to load numpy.dtypes.{name}"):
            load_checkpoint(str(old))
    # version 2 files get no NumPy allowance at all
    torch.save(record({"rng": np.random.get_state()}, version=2), old)
    with pytest.raises(UnsafeCheckpointError, match="refused to load numpy._core.multiarray"):
        load_checkpoint(str(old))


def test_a_newer_format_version_is_named_and_stops_a_resume(tmp_path):
    save_run_checkpoint({"i": 1}, str(tmp_path), 1)
    newer = tmp_path / "checkpoints" / "ckpt_00000002.pt"
    torch.save(record({"i": 2}, version=FORMAT_VERSION + 1), newer)
    msg = (f"ckpt_00000002.pt: written by a newer format version {FORMAT_VERSION + 1} "
           f"\\(this code reads up to {FORMAT_VERSION}\\)")
    with pytest.raises(NewerFormatError, match=msg):
        load_checkpoint(str(newer))
    with pytest.raises(NewerFormatError, match=msg):
        load_latest(str(tmp_path))  # no silent fall back to the older checkpoint


def test_a_malformed_array_record_is_a_checkpoint_error(tmp_path):
    p = tmp_path / "m.pt"
    torch.save(record({"a": {"__bilevel_torchrl.ndarray__": torch.zeros(3, dtype=torch.uint8),
                             "dtype": "<f8", "shape": (1,)}}, version=2), p)
    with pytest.raises(CheckpointError, match="malformed NumPy array"):
        load_checkpoint(str(p))


def test_a_crafted_lane_group_file_is_refused_on_resume(tmp_path):
    """A run's checkpoint lists its lane groups' files with their SHA-256; a crafted group
    file whose digest the attacker also wrote into the run's checkpoint is still refused."""
    from bilevel_torchrl.checkpoint import file_sha256

    run, marker = tmp_path / "run", tmp_path / "MARKER"
    fast = ["--config-name", "smoke", "inner=analytic", "trainer.outer_iterations=1",
            "trainer.progress=false"]
    assert script("train_bilevel.py", *fast, f"run_dir={run}").returncode == 0
    state, path, _ = load_latest(str(run))
    group = run / state["groups"][0]["file"]
    craft(group, marker)
    state["groups"][0]["sha256"] = file_sha256(str(group))
    save_checkpoint(state, path)
    out = script("train_bilevel.py", *fast, f"resume={run}", "trainer.outer_iterations=2")
    assert out.returncode == 2, out.stderr
    assert "refused to load posix.system" in out.stderr and "group000_" in out.stderr
    assert not marker.exists()


def test_a_plain_pickle_as_the_newest_checkpoint_is_refused_not_taken_for_damage(tmp_path):
    import pickle

    save_run_checkpoint({"i": 1}, str(tmp_path), 1)
    with open(tmp_path / "checkpoints" / "ckpt_00000002.pt", "wb") as f:
        pickle.dump({"i": 2}, f)
    with pytest.raises(UnsafeCheckpointError, match="ckpt_00000002.pt: refused") as err:
        load_latest(str(tmp_path))
    assert "weights_only" not in str(err.value)  # no advice to turn the safety off


def _smoke_run(tmp_path):
    run = tmp_path / "run"
    fast = ["--config-name", "smoke", "inner=analytic", "trainer.outer_iterations=1",
            "trainer.progress=false"]
    assert script("train_bilevel.py", *fast, f"run_dir={run}").returncode == 0
    return run, fast


@pytest.mark.parametrize("where", ["/etc/passwd", "../../outside.pt", "link"])
def test_group_file_paths_read_from_a_checkpoint_stay_inside_its_run_folder(tmp_path, where):
    run, fast = _smoke_run(tmp_path)
    state, path, _ = load_latest(str(run))
    if where == "link":  # a symlink inside the folder to a file outside it
        os.symlink("/etc/passwd", run / "groups" / "link.pt")
        where = "groups/link.pt"
    state["groups"][0]["file"] = where
    save_checkpoint(state, path)
    out = script("train_bilevel.py", *fast, f"resume={run}", "trainer.outer_iterations=2")
    assert out.returncode == 2, out.stderr
    assert "outside the run folder" in out.stderr and "Traceback" not in out.stderr


def test_a_checkpoint_symlinked_out_of_its_run_folder_is_refused(tmp_path):
    run, fast = _smoke_run(tmp_path)
    os.symlink("/etc/passwd", run / "checkpoints" / "ckpt_00000009.pt")
    out = script("train_bilevel.py", *fast, f"resume={run}", "trainer.outer_iterations=2")
    assert out.returncode == 2, out.stderr
    assert "ckpt_00000009.pt" in out.stderr and "outside the run folder" in out.stderr
    assert "Traceback" not in out.stderr


def test_evaluate_ignores_the_executor_and_ray_address_a_checkpoint_names(tmp_path):
    run, _ = _smoke_run(tmp_path)
    state, path, _ = load_latest(str(run))
    # where and how to run, and every path: planted in the file, used by neither script
    state["config"]["executor"] = "ray"
    state["config"]["ray"] = dict(state["config"]["ray"], address="127.0.0.1:9")
    state["config"]["device"] = "cuda:7"
    state["config"]["inner_init"] = str(tmp_path / "planted_inner_init.pt")
    state["config"]["sac"]["hurl"]["mc_path"] = str(tmp_path / "planted_mc.pt")
    save_checkpoint(state, path)
    out = script("evaluate.py", str(run), "--no-plot", "--json")
    assert out.returncode == 0, out.stderr[-2000:]  # serial: no cluster was asked for
    assert "ray.address" not in out.stderr
    json.loads(out.stdout)  # strict JSON (an undefined figure is null, never NaN)
    out = script("robustness.py", str(run), "--out", str(tmp_path / "rob"), "--points", "4",
                 "--episodes", "1")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "ray.address" not in out.stderr and "planted" not in out.stderr
    rows = (tmp_path / "rob" / "robustness.csv").read_text()
    assert "nan" not in rows.lower()  # one episode per point: no standard error, left empty
    # asked for on the command line, an unreachable head is one clear line, exit 2
    out = _script.run([sys.executable, os.path.join(ROOT, "scripts", "evaluate.py"), str(run),
                       "--no-plot", "--executor", "ray", "--ray-address", "127.0.0.1:9"],
                      cwd=ROOT)  # a fork: the probe fails before any Ray would start
    assert out.returncode == 2 and "no Ray cluster answers at '127.0.0.1:9'" in out.stderr
    assert "Traceback" not in out.stderr
