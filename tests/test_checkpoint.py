"""Checkpoints: atomic writes, verification, clear errors, fallback to the previous good one."""

import os

import pytest
import torch

from bilevel_torchrl.checkpoint import (
    CheckpointError,
    CheckpointWriteError,
    list_checkpoints,
    load_checkpoint,
    load_latest,
    save_checkpoint,
    save_run_checkpoint,
)


def test_round_trip_and_no_temporary_files_left(tmp_path):
    state = {"w": torch.arange(5.0), "n": 3, "nested": {"s": "x"}}
    p = save_checkpoint(state, str(tmp_path / "a.pt"))
    got = load_checkpoint(p)
    assert torch.equal(got["w"], state["w"]) and got["n"] == 3 and got["nested"] == {"s": "x"}
    assert os.listdir(tmp_path) == ["a.pt"]


def test_keep_last_n(tmp_path):
    for i in range(1, 6):
        save_run_checkpoint({"i": i}, str(tmp_path), i, keep=2)
    names = [os.path.basename(p) for p in list_checkpoints(str(tmp_path))]
    assert names == ["ckpt_00000004.pt", "ckpt_00000005.pt"]
    assert load_latest(str(tmp_path))[0] == {"i": 5}


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage", "empty"])
def test_damaged_file_names_itself_and_resume_falls_back(tmp_path, damage):
    for i in (1, 2):
        save_run_checkpoint({"i": i, "blob": torch.randn(1000)}, str(tmp_path), i, keep=3)
    newest = list_checkpoints(str(tmp_path))[-1]
    raw = open(newest, "rb").read()
    if damage == "truncate":
        raw = raw[: len(raw) // 2]
    elif damage == "flip":
        raw = bytearray(raw)
        i = len(raw) // 2
        raw[i] ^= 0xFF
        raw = bytes(raw)
    elif damage == "garbage":
        raw = b"not a checkpoint at all"
    else:
        raw = b""
    open(newest, "wb").write(raw)
    with pytest.raises(CheckpointError, match="ckpt_00000002.pt"):
        load_checkpoint(newest)
    state, used, skipped = load_latest(str(tmp_path))
    assert state["i"] == 1 and used.endswith("ckpt_00000001.pt")
    assert len(skipped) == 1 and "ckpt_00000002.pt" in skipped[0]


def test_wrong_format_and_missing(tmp_path):
    p = tmp_path / "old.pt"
    torch.save({"format_version": 0, "payload": b"x", "sha256": ""}, p)
    with pytest.raises(CheckpointError, match="unknown checkpoint format 0"):
        load_checkpoint(str(p))
    with pytest.raises(FileNotFoundError, match="no checkpoints"):
        load_latest(str(tmp_path / "nothing"))


def test_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    p = str(tmp_path / "c.pt")
    save_checkpoint({"v": 1}, p)

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(CheckpointWriteError, match=r"c\.pt: cannot write it \(disk full\)"):
        save_checkpoint({"v": 2}, p)
    monkeypatch.undo()
    assert load_checkpoint(p) == {"v": 1}
    assert sorted(os.listdir(tmp_path)) == ["c.pt"]
