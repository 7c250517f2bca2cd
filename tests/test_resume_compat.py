"""A resume that cannot fit says why, before any work; fields that may change are allowed."""

import dataclasses
import io
import os
import shutil
import sys

import _script  # tests/_script.py: scripts as forked processes
import pytest
import torch

from bilevel_torchrl import compat as config_module
from bilevel_torchrl.checkpoint import load_checkpoint, load_latest
from bilevel_torchrl.config import (
    BilevelConfig,
    ConfigError,
    check_resume,
    load_config,
    resume_rule,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def script(name, *args):
    return _script.run([sys.executable, os.path.join(ROOT, "scripts", name), *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)


def field_names(cls=BilevelConfig, prefix=""):
    for f in dataclasses.fields(cls):
        name = prefix + f.name
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            yield from field_names(type(default), name + ".")
        else:
            yield name


def test_every_config_field_is_classified_for_resume():
    names = list(field_names())
    assert "sac.hurl.mc_hidden" in names and "trainer.lanes" in names
    unclassified = [n for n in names if resume_rule(n) is None]
    assert not unclassified, ("add these to config.RESUME_FIXED or config.RESUME_ALLOWED: "
                              f"{unclassified}")


@pytest.mark.parametrize("name", ["trainer.lanes", "sac.actor_hidden", "sac.critic_hidden",
                                  "ppo.hidden", "upper.horizon", "upper.features",
                                  "upper.objective", "inner.kind", "inner.lane_groups",
                                  "inner.envs_per_lane",
                                  "reacher.sparse", "reacher.max_episode_steps",
                                  "trainer.configurator", "sac.hurl.heuristic"])
def test_fields_that_define_the_run_are_fixed(name):
    assert resume_rule(name) == "fixed"


@pytest.mark.parametrize("name", ["trainer.outer_iterations", "trainer.progress",
                                  "trainer.tensorboard", "trainer.figure_every",
                                  "trainer.keep_checkpoints", "run_dir", "resume", "inner_init",
                                  "device", "sac.num_threads", "executor", "ray.address",
                                  "ray.cpus_per_actor", "trainer.max_group_restarts"])
def test_operational_fields_may_change(name):
    assert resume_rule(name) == "allowed"


def test_check_resume_lists_every_fixed_change_with_both_values_in_one_error():
    saved = load_config({"trainer": {"lanes": 2}}).to_dict()
    requested = load_config({"trainer": {"lanes": 3, "outer_iterations": 99, "progress": False},
                             "sac": {"critic_hidden": [64, 64]},
                             "upper": {"horizon": 4, "features": ["time"]}})
    with pytest.raises(ConfigError) as e:
        check_resume(saved, requested, "ckpt.pt")
    assert e.value.errors == [
        "sac.critic_hidden: [256, 256] in the checkpoint, [64, 64] requested",
        "trainer.lanes: 2 in the checkpoint, 3 requested",
        "upper.features: [] in the checkpoint, ['time'] requested",
        "upper.horizon: 10 in the checkpoint, 4 requested",
    ]
    assert str(e.value).startswith("resume: ckpt.pt was made with other values")
    allowed = check_resume(saved, load_config({"trainer": {"lanes": 2, "outer_iterations": 99,
                                                           "progress": False}}))
    assert allowed == ["trainer.outer_iterations", "trainer.progress"]


def test_fields_only_one_side_has_are_not_compared_and_unclassified_ones_are_fixed(monkeypatch):
    saved = load_config().to_dict()
    saved["removed_field"] = 1
    del saved["trainer"]["seed"]  # a checkpoint written before the field existed
    requested = load_config({"trainer": {"seed": 5}}).to_dict()
    requested["new_field"] = 2
    assert check_resume(saved, requested) == []
    monkeypatch.setattr(config_module, "RESUME_FIXED", ())
    monkeypatch.setattr(config_module, "RESUME_ALLOWED", ())
    with pytest.raises(ConfigError, match="not classified for resume, so treated as fixed"):
        check_resume(load_config().to_dict(), load_config({"trainer": {"lanes": 3}}))


def test_a_run_made_before_the_grid_head_resumes_only_as_continuous():
    """A checkpoint's config without ppo.action was a TanhNormal run: resuming it under
    today's default (the grid head) names the field instead of failing in the state dict."""
    saved = load_config({"ppo": {"action": "continuous"}}).to_dict()
    del saved["ppo"]["action"]
    with pytest.raises(ConfigError) as e:
        check_resume(saved, load_config({"ppo": {"action": "grid"}}), "old.pt")
    assert e.value.errors == ["ppo.action: 'continuous' in the checkpoint, 'grid' requested"]
    assert check_resume(saved, load_config({"ppo": {"action": "continuous"}})) == []


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    """The smoke run (SAC, 2 lanes, replay buffer in the checkpoint), one outer iteration."""
    run_dir = tmp_path_factory.mktemp("sac_smoke")
    r = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run_dir}",
               "trainer.outer_iterations=1", "trainer.figure_every=0")
    assert r.returncode == 0, r.stderr
    return run_dir


def test_a_resume_with_other_lanes_and_networks_stops_before_any_work(sac_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(sac_run, run)
    before = sorted(os.listdir(run / "checkpoints"))
    r = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run}", f"resume={run}",
               "trainer.lanes=3", "sac.critic_hidden=[64,64]", "trainer.outer_iterations=3")
    assert r.returncode == 2, r.stderr
    assert "trainer.lanes: 2 in the checkpoint, 3 requested" in r.stderr
    assert "sac.critic_hidden: [32, 32] in the checkpoint, [64, 64] requested" in r.stderr
    assert "outer_iterations" not in r.stderr  # allowed to change: not listed
    assert "Traceback" not in r.stderr and "HYDRA_FULL_ERROR" not in r.stderr
    assert "Initialized" not in r.stdout + r.stderr  # nothing was built
    assert sorted(os.listdir(run / "checkpoints")) == before


def test_a_resume_that_changes_only_allowed_fields_runs(sac_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(sac_run, run)
    r = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run}", f"resume={run}",
               "trainer.outer_iterations=2", "trainer.tensorboard=false",
               "trainer.keep_checkpoints=5", "trainer.figure_every=0", "device=cpu")
    assert r.returncode == 0, r.stderr
    assert "resumed from" in r.stdout and load_latest(str(run))[0]["iteration"] == 2


def test_a_train_sac_checkpoint_is_not_a_resume(tmp_path):
    from bilevel_torchrl.checkpoint import save_checkpoint

    p = save_checkpoint({"config": {}, "actor": {}, "backend": {}}, str(tmp_path / "ckpt.pt"))
    r = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={tmp_path / 'r'}",
               f"resume={p}", "inner=analytic")
    assert r.returncode == 2 and f"{p}: not a train_bilevel.py checkpoint" in r.stderr


def test_a_checkpoint_of_the_previous_format_resumes(sac_run, tmp_path):
    """Version 1 files (before checkpoints were plain data) hold the NumPy RNG states as
    pickled arrays: they load, and the run goes on from them."""
    import hashlib

    run = tmp_path / "run"
    shutil.copytree(sac_run, run)
    path = load_latest(str(run))[1]
    state = load_checkpoint(path)  # decoded: NumPy arrays again, as version 1 pickled them
    buf = io.BytesIO()
    torch.save(state, buf)
    payload = buf.getvalue()
    assert b"numpy" in payload
    torch.save({"format_version": 1, "sha256": hashlib.sha256(payload).hexdigest(),
                "payload": payload}, path)
    r = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run}", f"resume={run}",
               "trainer.outer_iterations=2", "trainer.figure_every=0")
    assert r.returncode == 0, r.stderr
    assert load_latest(str(run))[0]["iteration"] == 2


def test_lane_groups_cannot_change_but_the_executor_can():
    saved = load_config({"trainer": {"lanes": 4}, "inner": {"lane_groups": 2}}).to_dict()
    with pytest.raises(ConfigError) as e:
        check_resume(saved, load_config({"trainer": {"lanes": 4}, "inner": {"lane_groups": 4}}))
    assert "inner.lane_groups: 2 in the checkpoint, 4 requested" in str(e.value)
    allowed = check_resume(saved, load_config({"trainer": {"lanes": 4}, "executor": "ray",
                                               "inner": {"lane_groups": 2},
                                               "ray": {"address": "auto"}}))
    assert allowed == ["executor", "ray.address"]


def test_a_checkpoint_of_the_older_inner_layout_is_compared_in_todays():
    saved = {"inner": "sac", "inner_sharing": "per_lane", "envs_per_lane": 1,
             "trainer": {"lanes": 2}}
    check_resume(saved, load_config({"trainer": {"lanes": 2}, "inner": {"lane_groups": 2}}))
    with pytest.raises(ConfigError, match="inner.lane_groups: 2 in the checkpoint, 1 requested"):
        check_resume(saved, load_config({"trainer": {"lanes": 2}}))
