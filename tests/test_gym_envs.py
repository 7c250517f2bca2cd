"""The inner learner on any gymnasium MuJoCo env: GymBatchEnv, train_sac.py env.id=Hopper-v5
(training, checkpoints, resume, offline data), and clear errors for bad ids and options."""

import json
import sys
from pathlib import Path

import _script  # tests/_script.py: scripts as forked processes
import pytest
import torch

from bilevel_torchrl.checkpoint import load_any, load_checkpoint
from bilevel_torchrl.envs import InnerEnvConfig, make_gym_env
from bilevel_torchrl.inner import HuRLConfig, SACConfig, sac_for_gym

ROOT = Path(__file__).resolve().parents[1]


def _run(*args, timeout=180, ok=True):
    proc = _script.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)
    if ok:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def test_gym_batch_env_is_seeded_and_ends_episodes_on_termination():
    def roll(seed):
        env = make_gym_env("Hopper-v5", num_envs=2, seed=seed)
        torch.manual_seed(0)
        td = env.rollout(120, break_when_any_done=False)  # random actions: Hopper falls
        env.close()
        return td

    a, b, c = roll(3), roll(3), roll(4)
    assert a["observation"].shape == (2, 120, 11) and a["observation"].dtype == torch.float32
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    assert not torch.equal(a["observation"][:, 0], c["observation"][:, 0])
    term = a["next", "terminated"].squeeze(-1)
    assert term.any(), "random actions should make Hopper fall within 120 steps"
    assert torch.equal(a["next", "done"], a["next", "terminated"] | a["next", "truncated"])
    # After a fall the sub-env starts again: its step counter restarts.
    i, t = map(int, torch.nonzero(term)[0])
    assert int(a["next", "step_count"][i, t + 1]) == 1


def test_hopper_trains_checkpoints_resumes_and_gives_offline_data(tmp_path):
    run = tmp_path / "hopper"
    base = ["scripts/train_sac.py", "--config-name", "sac_smoke", f"run_dir={run}",
            "env.id=Hopper-v5", "env.target=null", "train.progress=false",
            "train.policy_every=200"]
    out = _run(*base).stdout
    assert "final evaluation after 400 frames" in out and "success rate" not in out
    ckpt = load_checkpoint(str(run / "ckpt.pt"))
    assert ckpt["counters"]["frames"] == 400 and ckpt["targets"] is None
    final = json.loads((run / "final_eval.json").read_text())
    assert final["frames"] == 400 and "success_rate" not in final and final["length"] >= 1
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    assert {"train/loss_qvalue", "train/updates", "eval/return", "eval/length",
            "time/frames_per_s"} <= set(acc.Tags()["scalars"])
    out = _run(*base, "train.total_frames=500", "train.resume=auto").stdout
    assert "resumed from" in out and "final evaluation after 500 frames" in out
    snaps = sorted((run / "policies").glob("actor_*.pt"))
    assert snaps and load_any(str(snaps[0]))["env_id"] == "Hopper-v5"
    data_path = tmp_path / "hopper_offline.pt"
    _run("scripts/collect_offline.py", "--env-id", "Hopper-v5", "--policies",
         str(run / "policies"), "--frames-per-policy", "300", "--gamma", "0.999",
         "--out", str(data_path))
    data = torch.load(data_path, weights_only=True)
    assert data["observation"].shape[1] == 11 and data["action"].shape[1] == 3
    assert bool(data["done"][-1]) and float(data["gamma"]) == pytest.approx(0.999)


def test_bad_env_id_fails_before_any_work_naming_it(tmp_path):
    proc = _run("scripts/train_sac.py", "--config-name", "sac_smoke",
                f"run_dir={tmp_path / 'bad'}", "env.id=Hoppr-v5", "env.target=null",
                ok=False)
    assert proc.returncode != 0
    assert "env.id: 'Hoppr-v5' is not a registered gymnasium environment" in proc.stderr
    assert not (tmp_path / "bad" / "ckpt.pt").exists()


def test_reacher_only_options_and_the_distance_heuristic_are_refused_on_other_envs():
    with pytest.raises(ValueError, match=r"env.sparse: applies to the ConfigurableReacher "
                                         r"only .* env.id='Hopper-v5', got True"):
        InnerEnvConfig(id="Hopper-v5", sparse=True)
    with pytest.raises(ValueError, match=r"env.target: applies to the ConfigurableReacher"):
        InnerEnvConfig(id="Hopper-v5", target=(0.1, 0.1))
    with pytest.raises(ValueError, match=r"env.id: must be a gymnasium environment id"):
        InnerEnvConfig(id="")
    cfg = SACConfig(actor_hidden=(16,), critic_hidden=(16,),
                    hurl=HuRLConfig(enabled=True, heuristic="distance"))
    with pytest.raises(ValueError, match=r"hurl.heuristic: 'distance' reads the Reacher"):
        sac_for_gym(cfg, "Hopper-v5")
    L = sac_for_gym(SACConfig(actor_hidden=(16,), critic_hidden=(16,)), "Hopper-v5")
    try:
        with pytest.raises(ValueError, match=r"configure: Hopper-v5 has no target"):
            L.configure([0.1, 0.1])
    finally:
        L.close()
