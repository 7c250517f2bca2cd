"""Every field of docs/config.md is settable from the command line without "+", and a
mistyped key is refused before any work with the nearest valid name."""

import dataclasses
import os
import sys

import _script  # tests/_script.py: scripts as forked processes
import pytest

from bilevel_torchrl._structured import field_names, unknown_keys
from bilevel_torchrl.config import BilevelConfig, compose, load_config
from bilevel_torchrl.experiments.inner_init import hydra_value
from bilevel_torchrl.inner.run_config import SACRunConfig, load_sac_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def defaults(cls, prefix=""):
    """Each field's default value, by dotted name."""
    out = {}
    obj = cls()
    for f in dataclasses.fields(cls):
        val = getattr(obj, f.name)
        if dataclasses.is_dataclass(val):
            out.update(defaults(type(val), f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = val
    return out


@pytest.mark.parametrize("config,cls,load", [("default", BilevelConfig, load_config),
                                             ("sac", SACRunConfig, load_sac_config)])
def test_every_documented_field_is_settable_without_a_plus(config, cls, load):
    with open(os.path.join(ROOT, "docs", "config.md")) as f:
        doc = f.read()
    values = defaults(cls)
    assert set(values) == set(field_names(cls))
    undocumented = [n for n in values if f"`{n}`" not in doc]
    assert not undocumented
    overrides = [f"{name}={hydra_value(val)}" for name, val in values.items()]
    raw = compose(config, overrides)  # Hydra refuses a key it does not know
    cfg = load(raw)
    assert cfg is not None


def test_documented_examples_set_their_fields():
    cfg = load_config(compose("smoke", ["sac.actor_lr=1e-4", "sac.tau=0.01",
                                        "sac.hurl.enabled=true", "sac.hurl.heuristic=zero"]))
    assert (cfg.sac.actor_lr, cfg.sac.tau, cfg.sac.hurl.enabled) == (1e-4, 0.01, True)


def test_a_mistyped_key_names_the_nearest_field():
    bad = unknown_keys(["--config-name", "smoke", "sac.actr_lr=1", "+new.key=2",
                        "hydra.run.dir=.", "env=hopper_physics", "upper.lambda_cost=3"],
                       field_names(BilevelConfig), also=("env",))
    assert bad == ["sac.actr_lr: not a config field (did you mean 'sac.actor_lr'?); "
                   "docs/config.md lists them"]


@pytest.mark.parametrize("script,args,field", [
    ("train_bilevel.py", ["--config-name", "smoke", "upper.lambda_cst=3"], "upper.lambda_cost"),
    ("train_sac.py", ["--config-name", "sac_smoke", "train.totl_frames=3"], "train.total_frames")])
def test_the_scripts_refuse_a_mistyped_key_before_any_work(tmp_path, script, args, field):
    run = tmp_path / "run"
    r = _script.run([sys.executable, os.path.join(ROOT, "scripts", script), *args,
                     f"run_dir={run}"], cwd=ROOT)
    assert r.returncode == 2 and f"did you mean {field!r}?" in r.stderr
    assert "Traceback" not in r.stderr and not run.exists()


def test_counts_and_learning_rates_are_bounded_before_any_work():
    from bilevel_torchrl import _structured, _validate
    from bilevel_torchrl.config import ConfigError, load_config

    assert _structured.MAX_COUNT == _validate.MAX_COUNT
    for over, said in (({"trainer": {"lanes": 1e308}}, "trainer.lanes: must be <= 1000000000, "
                                                        "got 1e+308"),
                       ({"trainer": {"lanes": 5000}}, "trainer.lanes: must be <= 4096, got 5000"),
                       ({"ppo": {"lr": 1e308}}, "ppo.lr: must be <= 1.0, got 1e+308"),
                       ({"sac": {"critic_lr": 2}}, "sac.critic_lr: must be <= 1.0"),
                       ({"upper": {"phase_frames": 10**12}}, "upper.phase_frames: must be <= ")):
        with pytest.raises(ConfigError) as err:
            load_config(over)
        assert any(e.startswith(said) for e in err.value.errors), err.value.errors
