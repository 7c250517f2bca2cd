"""Config sections are OmegaConf structured configs of their dataclasses: types checked and
converted by OmegaConf, values by the dataclasses, every bad field listed at once."""

import os
import sys

import _script  # tests/_script.py: scripts as forked processes
import pytest
from omegaconf import OmegaConf

from bilevel_torchrl._structured import ConfigError, build
from bilevel_torchrl.config import compose, load_config
from bilevel_torchrl.envs import InnerEnvConfig
from bilevel_torchrl.inner import SACConfig
from bilevel_torchrl.inner.run_config import InnerTrainConfig, load_sac_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _errors(fn, *args) -> list[str]:
    with pytest.raises(ConfigError) as info:
        fn(*args)
    return info.value.errors


def test_every_bad_field_of_every_section_is_listed_once():
    errs = _errors(load_config, {
        "executor": "gpu",
        "bogus": 1,
        "trainer": {"lanes": "abc", "lans": 2},
        "sac": {"actor_hidden": [64, "x"], "gamma": 2.0,
                "hurl": {"lam0": 3, "heuristic": "foo", "zz": 1}},
        "upper": {"horizon": 0},
    })
    heads = sorted(e.split(":")[0] for e in errs)
    assert heads == sorted(["bogus", "executor", "trainer.lans", "trainer.lanes",
                            "sac.actor_hidden[1]", "sac.gamma", "sac.hurl.zz", "sac.hurl.lam0",
                            "sac.hurl.heuristic", "upper.horizon"]), errs
    msg = dict(e.split(": ", 1) for e in errs)
    assert "'abc'" in msg["trainer.lanes"] and "Integer" in msg["trainer.lanes"]  # OmegaConf's
    assert msg["sac.hurl.lam0"] == "must be in [0, 1], got 3.0"                   # the dataclass'
    assert msg["trainer.lans"].startswith("unknown field (known: configurator,")


def test_types_are_converted_as_the_dataclass_declares():
    cfg = load_config({"sac": {"actor_hidden": [32, 16], "gamma": 0, "buffer_size": 1e5,
                               "batch_size": "64"},
                       "upper": {"max_shift": [0.05, 0.1], "low": [-0.2, -0.1],
                                 "high": [0.2, 0.1]},
                       "inner": {"kind": "analytic"}})
    assert cfg.sac.actor_hidden == (32, 16) and isinstance(cfg.sac.actor_hidden, tuple)
    assert cfg.sac.gamma == 0.0 and isinstance(cfg.sac.gamma, float)
    assert cfg.sac.buffer_size == 100_000 and isinstance(cfg.sac.buffer_size, int)  # Hydra's 1e5
    assert cfg.sac.batch_size == 64
    assert cfg.upper.max_shift == (0.05, 0.1) and cfg.upper.low == (-0.2, -0.1)
    assert _errors(load_config, {"sac": {"buffer_size": 2.5}})[0].startswith("sac.buffer_size:")


def test_fields_checked_against_each_other_are_judged_together():
    # Alone, num_envs = 20 fails against the default frames_per_batch = 50; with 100 it is fine.
    sac = SACConfig.from_dict({"num_envs": 20, "frames_per_batch": 100})
    assert (sac.num_envs, sac.frames_per_batch) == (20, 100)
    errs = _errors(SACConfig.from_dict, {"num_envs": 20, "frames_per_batch": 50, "tau": -1})
    assert any(e.startswith("sac.tau:") for e in errs) and len(errs) == 2, errs
    # env.config needs env.space, whatever the order of the keys.
    env = InnerEnvConfig.from_dict({"config": [6.0, 0.5], "space": "hopper_physics",
                                    "id": "Hopper-v5"})
    assert env.config == (6.0, 0.5)
    assert _errors(InnerEnvConfig.from_dict, {"config": [6.0, 0.5]}) == [
        "env.config: needs env.space, got [6.0, 0.5]"]


def test_a_config_round_trips_through_its_dict():
    for over in ([], ["env=hopper_physics"], ["env=halfcheetah_friction", "sac.hurl.enabled=true"]):
        cfg = load_config(compose("default", over))
        assert load_config(cfg.to_dict()) == cfg
    errors = []
    assert build(InnerTrainConfig, "train", OmegaConf.create({"total_frames": 7}), errors) \
        == InnerTrainConfig(total_frames=7) and not errors


def test_train_sac_config_lists_every_bad_field_of_its_sections():
    run = load_sac_config(compose("sac", ["env=hopper_physics", "train.total_frames=500"]))
    assert run.env.id == "Hopper-v5" and run.train.total_frames == 500  # upper: the bi-level's
    errs = _errors(load_sac_config, {"run_dir": "", "env": {"id": "Nope-v0"},
                                     "sac": {"tau": 2}, "train": {"eval_every": -1, "x": 1},
                                     "extra": 1})
    assert sorted(e.split(":")[0] for e in errs) == sorted(
        ["extra", "run_dir", "env.id", "sac.tau", "train.eval_every", "train.x"]), errs
    # A check across fields names its field once: sac_smoke's fixed Reacher target on Hopper.
    assert _errors(load_sac_config, compose("sac_smoke", ["env=hopper_physics"])) == [
        "env.target: applies to the ConfigurableReacher only (env.id=null), not to "
        "env.id='Hopper-v5', got (0.1, 0.1)"]


def test_train_sac_script_reports_every_bad_field_before_any_work(tmp_path):
    proc = _script.run(
        [sys.executable, "scripts/train_sac.py", f"run_dir={tmp_path}/r", "train.log_every=0",
         "sac.gamma=1.5", "+train.typo=1"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    for needle in ("train.log_every: must be >= 1, got 0", "sac.gamma:", "train.typo: unknown"):
        assert needle in proc.stderr, proc.stderr[-2000:]
    assert not (tmp_path / "r").exists()  # a failed start writes nothing, not even a log


def test_the_train_sections_defaults_are_configs_sac_yaml():
    assert load_sac_config(compose("sac")).train == InnerTrainConfig()


@pytest.mark.parametrize("over, expected", [
    # a value that only fits the default 2-D box cannot crowd out the 1-D box it belongs to
    (["env=halfcheetah_friction", "upper.cost_weights=[1,1]"],
     ["upper.cost_weights: must have 1 entries (one per configuration dimension), got 2: "
      "[1.0, 1.0]"]),
    (["env=hopper_physics", "upper.start_config=[9.0,0.5]"],
     ["upper.start_config[0]: must be <= 7.5, got 9.0"]),       # Hopper's bound, not Reacher's
    (["env=hopper_physics", "+env.config=[100.0,0.5]"],
     ["env.config: torso_mass must lie in [1.5, 7.5], got [100.0, 0.5]"]),
])
def test_fields_checked_against_the_box_or_the_space_get_their_own_error(over, expected):
    assert _errors(load_config, compose("default", over)) == expected


def test_scalars_keep_their_meaning():
    assert SACConfig.from_dict({"target_entropy": -3}).target_entropy == -3.0  # Hydra's int
    errs = _errors(load_config, {"reacher": {"device": 0, "sparse": "on"}, "ray": {"address": 5},
                                 "sac": {"fixed_alpha": 1}})
    assert sorted(errs) == ["ray.address: must be a string, got 5",
                            "reacher.device: must be a string, got 0",
                            "reacher.sparse: must be true or false, got 'on'",
                            "sac.fixed_alpha: must be true or false, got 1"]
    # a cross-field message is filed under the field it names
    assert _errors(SACConfig.from_dict, {"num_envs": 3}) == [
        "sac.frames_per_batch: must be a multiple of num_envs=3, got 50"]
