"""Configurable physics beyond the Reacher target: the Hydra env groups (env=hopper_physics,
...), GymBatchEnv's configuration, SAC lanes on a configuration space, and both levels of
train_bilevel.py on Hopper from the command line."""

import os
import sys

import _script  # tests/_script.py: scripts as forked processes
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from bilevel_torchrl.config import ConfigError, compose, load_config
from bilevel_torchrl.envs import hopper_physics_space, make_gym_env, set_env_config
from bilevel_torchrl.envs.spaces import as_data, build_space, space_label
from bilevel_torchrl.factory import make_box, make_lanes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_hopper_group_sets_the_env_and_the_upper_box():
    cfg = load_config(compose("smoke", ["env=hopper_physics"]))
    assert (cfg.env.id, space_label(cfg.env.space), cfg.env.max_episode_steps) == \
        ("Hopper-v5", "hopper_physics", 200)
    # the YAML's inline space is the shipped one, parameter by parameter
    assert as_data(build_space(cfg.env.space)) == as_data(hopper_physics_space())
    assert cfg.upper.low == (1.5, 0.3) and cfg.upper.high == (7.5, 2.0)
    box = make_box(cfg)
    assert box.names == ("torso_mass", "friction") and box.grid_sizes() == (7, 6)
    # the default group is Reacher's target: the flagship's config is unchanged
    base = load_config(compose("smoke"))
    assert base.env.id is None and base.env.space is None and base.upper.low is None
    assert make_box(base).bounds == 0.25
    one = load_config(compose("smoke", ["env=halfcheetah_friction"]))
    assert make_box(one).dim == 1 and make_box(one).names == ("friction",)


@pytest.mark.parametrize("overrides, match", [
    (["env.id=Hopper-v5", "env.space=nope"], r"\n  - env.space: must be one of"),
    (["env.space=hopper_physics"], "needs a gymnasium env.id"),
    (["env=hopper_physics", "env.id=Reacher-v5"], "torso"),  # Reacher has no body named torso
    (["env=hopper_physics", "upper.high=[9.0,2.0]"], r"upper.low/upper.high\[0\] \(torso_mass\)"),
    (["env=hopper_physics", "inner.kind=tabular"], "inner.kind: 'tabular'"),
    (["env=hopper_physics", "env.config=[3.0,1.0]"], "env.config: a bi-level run's configuration"),
    (["inner.kind=sac", "upper.low=[0.0,0.0]", "upper.high=[1.0,1.0]", "upper.start_config=[0.5,0.5]"],
     "needs env.space"),
])
def test_bad_env_configs_name_the_field_before_any_work(overrides, match):
    with pytest.raises(ConfigError, match=match):
        load_config(compose("smoke", overrides))


def test_gym_batch_env_configures_each_sub_env_and_rejects_bad_rows_unchanged():
    space = hopper_physics_space()
    env = make_gym_env("Hopper-v5", num_envs=2, seed=0, max_episode_steps=20, space=space)
    real = set_env_config(env, [[6.0, 0.5], [2.0, 1.5]])
    assert torch.allclose(real, torch.tensor([[6.0, 0.5], [2.0, 1.5]]))
    env.reset()
    base = env.base_env
    assert torch.allclose(base.get_config(), torch.tensor([[6.0, 0.5], [2.0, 1.5]]))
    torso = base.envs[0].unwrapped.model.body("torso").id
    assert float(base.envs[0].unwrapped.model.body_mass[torso]) == pytest.approx(6.0)
    assert float(base.envs[1].unwrapped.model.geom_friction[0, 0]) == pytest.approx(1.5)
    for bad, match in (([[6.0, 0.5]], r"must have shape \[2\] or \[2, 2\]"),
                       ([[6.0, 0.5], [float("nan"), 1.0]], r"config\[1\]")):
        with pytest.raises(ValueError, match=match):
            set_env_config(env, bad)
    env.reset()
    assert torch.allclose(base.get_config(), torch.tensor([[6.0, 0.5], [2.0, 1.5]]))  # unchanged
    env.close()


def test_sac_lanes_on_hopper_configure_and_evaluate_at_the_configuration():
    cfg = load_config(compose("smoke", ["env=hopper_physics", "env.max_episode_steps=10"]))
    lanes = make_lanes(cfg, 0)
    try:
        assert lanes.dim == 2 and lanes.learner.config_dim == 2
        real = lanes.configure(torch.tensor([[6.5, 0.64], [2.5, 1.66]]))
        assert torch.allclose(real, torch.tensor([[6.5, 0.64], [2.5, 1.66]]), atol=1e-6)
        lanes.train(20)
        model = lanes.learner.env.base_env.envs[0].unwrapped.model
        assert float(model.body_mass[model.body("torso").id]) == pytest.approx(6.5)
        J, se = lanes.evaluate_at_stats(torch.tensor([[7.5, 0.3]]), episodes=2)
        assert J.shape == (1,) and bool(torch.isfinite(J).all()) and bool(torch.isfinite(se).all())
        ev = lanes._eval_env.base_env
        assert ev.get_config()[0].tolist() == pytest.approx([7.5, 0.3])  # J at that physics
    finally:
        lanes.close()


def test_train_bilevel_on_hopper_physics_logs_both_levels(tmp_path):
    run = tmp_path / "hop"
    r = _script.run([sys.executable, os.path.join(ROOT, "scripts", "train_bilevel.py"),
                        "--config-name", "smoke", "env=hopper_physics", f"run_dir={run}",
                        "env.max_episode_steps=20"],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    outer = EventAccumulator(str(run / "tb" / "outer"))
    outer.Reload()
    inner = EventAccumulator(str(run / "tb" / "inner"))
    inner.Reload()
    otags, itags = outer.Tags()["scalars"], inner.Tags()["scalars"]
    for tag in ("outer/episode_return", "outer/config_final/torso_mass", "outer/config_final/friction",
                "outer/oracle_W_star", "outer/oracle_W_fixed"):
        assert tag in otags, tag
    # S is drawn where it is defined, and left out where W* = W_fixed (never NaN)
    W = {t: [e.value for e in outer.Scalars(f"outer/oracle_{t}")] for t in ("W_star", "W_fixed")}
    defined = [a - b > 1e-9 * max(1.0, abs(a), abs(b)) for a, b in
               zip(W["W_star"], W["W_fixed"], strict=True)]
    S = outer.Scalars("outer/normalized_score") if "outer/normalized_score" in otags else []
    assert len(S) == sum(defined)
    assert any(t.startswith("inner/") for t in itags)
    assert "outer/targets_over_J" in outer.Tags()["images"]  # the J heatmap over mass x friction


def test_J_of_a_terminating_env_is_the_return_of_one_episode():
    """A Hopper that falls ends its episode: J sums its rewards up to the fall, not the
    rewards of the episode the rollout starts after it (checked against a gymnasium rollout
    of the same policy, physics and seed)."""
    import gymnasium as gym
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from bilevel_torchrl.envs import ConfigurableMujocoEnv

    cfg = load_config(compose("smoke", ["env=hopper_physics", "env.max_episode_steps=200"]))
    lanes = make_lanes(cfg, 0)
    try:
        J, _ = lanes.evaluate_at_stats(torch.tensor([[7.5, 0.3]]), episodes=1)
        seed = lanes.seed + 104729 + 7919 * lanes.evaluations  # the evaluation's own seed
        env = ConfigurableMujocoEnv(gym.make("Hopper-v5", max_episode_steps=200),
                                    hopper_physics_space(), [7.5, 0.3])
        obs, _ = env.reset(seed=seed)
        total, steps, done = 0.0, 0, False
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            while not done:
                td = TensorDict({"observation": torch.as_tensor(obs, dtype=torch.float32)[None]},
                                batch_size=[1])
                action = lanes.learner.actor(td)["action"][0].numpy()
                obs, r, term, trunc, _ = env.step(action)
                total, steps, done = total + r, steps + 1, term or trunc
        assert steps < 200  # the untrained agent falls before the time limit
        assert float(J[0]) == pytest.approx(total, rel=1e-4, abs=1e-3)
    finally:
        lanes.close()
