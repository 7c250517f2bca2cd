"""Config validation of the inner learner: bad values fail early and say what is wrong."""

import pytest

from bilevel_torchrl.inner import HuRLConfig, SACConfig, SACLearner


@pytest.mark.parametrize(
    ("kwargs", "field", "shown"),
    [
        ({"gamma": 1.0}, "gamma", "1.0"),
        ({"gamma": -0.1}, "gamma", "-0.1"),
        ({"tau": 0.0}, "tau", "0.0"),
        ({"actor_lr": -1e-3}, "actor_lr", "-0.001"),
        ({"critic_lr": float("nan")}, "critic_lr", "nan"),
        ({"batch_size": 0}, "batch_size", "0"),
        ({"batch_size": 2.5}, "batch_size", "2.5"),
        ({"utd_ratio": -1}, "utd_ratio", "-1"),
        ({"backend": "jax"}, "backend", "'jax'"),
        ({"activation": "gelu"}, "activation", "'gelu'"),
        ({"actor_hidden": ()}, "actor_hidden", "()"),
        ({"critic_hidden": (64, 0)}, "critic_hidden", "(64, 0)"),
        ({"device": "tpu"}, "device", "'tpu'"),
        ({"num_envs": 3, "frames_per_batch": 50}, "frames_per_batch", "50"),
        ({"target_entropy": "high"}, "target_entropy", "'high'"),
        ({"loss_function": "huber"}, "loss_function", "'huber'"),
        ({"fixed_alpha": "yes"}, "fixed_alpha", "'yes'"),
        ({"seed": -1}, "seed", "-1"),
    ],
)
def test_bad_sac_values_name_field_and_value(kwargs, field, shown):
    with pytest.raises(ValueError) as err:
        SACConfig(**kwargs)
    msg = str(err.value)
    assert msg.startswith(f"{field}:"), msg
    assert shown in msg, msg


@pytest.mark.parametrize(
    ("kwargs", "field", "shown"),
    [
        ({"lam0": 1.5}, "hurl.lam0", "1.5"),
        ({"lam0": -0.1}, "hurl.lam0", "-0.1"),
        ({"schedule": "cosine"}, "hurl.schedule", "'cosine'"),
        ({"heuristic": "oracle"}, "hurl.heuristic", "'oracle'"),
        ({"alpha": 0.0}, "hurl.alpha", "0.0"),
        ({"num_iters": 0}, "hurl.num_iters", "0"),
        ({"iter_frames": 0}, "hurl.iter_frames", "0"),
        ({"enabled": True, "heuristic": "mc"}, "hurl.mc_path", "None"),
        ({"tanh_constant": "atan"}, "hurl.tanh_constant", "'atan'"),
        ({"distance_scale": -1.0}, "hurl.distance_scale", "-1.0"),
    ],
)
def test_bad_hurl_values_name_field_and_value(kwargs, field, shown):
    with pytest.raises(ValueError) as err:
        HuRLConfig(**kwargs)
    msg = str(err.value)
    assert msg.startswith(f"{field}:"), msg
    assert shown in msg, msg


def test_from_dict_rejects_unknown_keys_and_builds_nested():
    with pytest.raises(ValueError, match="unknown field"):
        SACConfig.from_dict({"gama": 0.9})
    with pytest.raises(ValueError, match=r"sac.hurl.lam: unknown field"):
        SACConfig.from_dict({"hurl": {"lam": 0.5}})
    cfg = SACConfig.from_dict({"actor_hidden": [32, 32], "hurl": {"enabled": True, "lam0": 0.5}})
    assert cfg.actor_hidden == (32, 32)
    assert isinstance(cfg.hurl, HuRLConfig) and cfg.hurl.lam0 == 0.5
    assert SACConfig.from_dict(cfg.to_dict()) == cfg


def test_learner_rejects_bad_arguments_before_building_envs():
    built = []

    def make_env(**kw):
        built.append(kw)
        raise AssertionError("must not be called")

    with pytest.raises(ValueError, match="cfg: must be a SACConfig"):
        SACLearner({"gamma": 0.9}, make_env)
    with pytest.raises(ValueError, match="max_episode_steps: must be an int >= 1, got 0"):
        SACLearner(SACConfig(), make_env, max_episode_steps=0)
    with pytest.raises(ValueError, match="success_radius: must be > 0, got -1"):
        SACLearner(SACConfig(), make_env, success_radius=-1)
    assert built == []
