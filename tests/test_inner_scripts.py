"""scripts/train_sac.py (smoke config, resume) and scripts/collect_offline.py end to end."""

import json
import sys
from pathlib import Path

import _script  # tests/_script.py: scripts as forked processes
import torch

from bilevel_torchrl.checkpoint import load_checkpoint
from bilevel_torchrl.inner import discounted_returns

ROOT = Path(__file__).resolve().parents[1]


def _run(*args, timeout=120):
    proc = _script.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_smoke_run_writes_events_checkpoint_and_resumes(tmp_path):
    run = tmp_path / "smoke"
    out = _run("scripts/train_sac.py", "--config-name", "sac_smoke", f"run_dir={run}",
               "train.progress=false")
    assert "final evaluation after 400 frames" in out
    assert list((run / "tb").glob("events.out.tfevents*"))
    ckpt = load_checkpoint(str(run / "ckpt.pt"))
    assert ckpt["counters"]["frames"] == 400
    final = json.loads((run / "final_eval.json").read_text())
    assert final["frames"] == 400 and final["episodes"] == 4

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"train/loss_qvalue", "eval/return", "time/frames_per_s"} <= tags

    out = _run("scripts/train_sac.py", "--config-name", "sac_smoke", f"run_dir={run}",
               "train.progress=false", "train.total_frames=500", "train.resume=auto")
    assert "resumed from" in out and "final evaluation after 500 frames" in out
    assert load_checkpoint(str(run / "ckpt.pt"))["counters"]["frames"] == 500

    # Offline data from the saved policy: the MC returns are the discounted returns-to-go.
    data_path = tmp_path / "offline.pt"
    _run("scripts/collect_offline.py", "--policies", str(run / "ckpt.pt"),
         "--frames-per-policy", "120", "--gamma", "0.9", "--out", str(data_path))
    data = torch.load(data_path, weights_only=True)
    assert data["observation"].shape == (100, 10)  # two whole 50-step episodes of 120 frames
    expect = discounted_returns(data["reward"], data["done"], 0.9)
    torch.testing.assert_close(data["mc_return"], expect)
    assert data["done"].sum() == 2 and bool(data["done"][-1])


def test_bad_value_fails_before_training(tmp_path):
    proc = _script.run(
        [sys.executable, "scripts/train_sac.py", "--config-name", "sac_smoke",
         f"run_dir={tmp_path / 'bad'}", "sac.hurl.lam0=2.0"],
        cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert "hurl.lam0: must be in [0, 1], got 2.0" in proc.stderr
    assert not (tmp_path / "bad" / "ckpt.pt").exists()
