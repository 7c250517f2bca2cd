"""Numerical guards and fuzzing: NaN/inf stop the run cleanly (or are skipped); bad configs and
env inputs only ever raise the documented errors."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from bilevel_torchrl.checkpoint import load_latest
from bilevel_torchrl.config import SECTIONS, ConfigError, load_config
from bilevel_torchrl.envs import ConfigurableReacher, ReacherConfig, make_reacher_env
from bilevel_torchrl.guards import NonFiniteError
from bilevel_torchrl.inner import SACConfig, sac_for_reacher
from bilevel_torchrl.outer import FixedConfigurator
from bilevel_torchrl.trainer import NestedTrainer, TrainerConfig
from bilevel_torchrl.upper import UpperConfig


# ------------------------------------------------------------------ SAC updates
def tiny_learner(nonfinite, backend):
    cfg = SACConfig(actor_hidden=(16,), critic_hidden=(16,), batch_size=16, init_random_frames=50,
                    frames_per_batch=50, eval_episodes=1, nonfinite=nonfinite, backend=backend)
    learner = sac_for_reacher(cfg, ReacherConfig(), target=(0.1, 0.1))
    learner.train(50)
    return learner


@pytest.mark.parametrize("backend", ["fused", "torchrl"])
@pytest.mark.parametrize("policy", ["raise", "skip"])
def test_nan_reward_batch_raises_or_is_skipped(backend, policy):
    learner = tiny_learner(policy, backend)
    batch = learner.sample_batch()
    batch.set(("next", "reward"), torch.full_like(batch.get(("next", "reward")), math.nan))
    before = [p.detach().clone() for p in learner.actor_net.parameters()]
    if policy == "raise":
        with pytest.raises(NonFiniteError, match="non-finite loss"):
            learner.update(batch)
    else:
        assert float(learner.update(batch)["skipped_updates"]) == 1.0
    after = list(learner.actor_net.parameters())
    assert all(torch.equal(a, b) for a, b in zip(before, after, strict=True))  # no step taken
    learner.close()


def test_nonfinite_observation_from_the_env_stops_with_a_message(monkeypatch):
    env = make_reacher_env(ReacherConfig(num_envs=2), target=(0.1, 0.1), seed=0)
    env.reset()
    sub = env.base_env.envs[1]
    real_step = sub.step

    def broken(action):
        o, r, te, tr, info = real_step(action)
        o = o.copy()
        o[3] = math.nan
        return o, r, te, tr, info

    monkeypatch.setattr(sub, "step", broken)
    with pytest.raises(NonFiniteError, match=r"sub-env\(s\) \[1\]"):
        env.rand_step()
    assert env.base_env.mujoco_warnings() == 0


class NaNOracle:
    """J turns NaN at the second outer iteration."""

    num_lanes = 2

    def __init__(self):
        self.calls = 0

    def configure(self, targets):
        return targets.clone()

    def train(self, frames):
        return {}

    def evaluate(self):
        self.calls += 1
        return torch.full((2,), math.nan if self.calls > 3 else -1.0)

    def evaluate_at(self, targets):
        return torch.zeros(len(targets))


def test_nonfinite_J_stops_the_trainer_and_keeps_the_last_good_checkpoint(tmp_path):
    up = UpperConfig(horizon=3, phase_frames=0, start_config=(0.0, 0.0))
    tr = NestedTrainer(TrainerConfig(outer_iterations=5, lanes=2, progress=False, oracle_every=0),
                       up, NaNOracle(), FixedConfigurator(), run_dir=str(tmp_path))
    with pytest.raises(NonFiniteError, match="outer iteration 2, outer step 0: non-finite J"):
        tr.run()
    state, path, _ = load_latest(str(tmp_path))
    assert state["iteration"] == 1 and path.endswith("ckpt_00000001.pt")


# ------------------------------------------------------------------ fuzzing
values = st.one_of(st.none(), st.booleans(), st.integers(-10, 10**6),
                   st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                   st.lists(st.integers(-3, 300), max_size=3))
fields_of = {name: [f for f in cls.__dataclass_fields__ if f != "hurl"]
             for name, cls in SECTIONS.items()}


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_config_fuzzing_only_raises_config_error(data):
    raw = {}
    for _ in range(data.draw(st.integers(1, 4))):
        section = data.draw(st.sampled_from(sorted(fields_of)))
        name = data.draw(st.sampled_from(fields_of[section]))
        raw.setdefault(section, {})[name] = data.draw(values)
    try:
        cfg = load_config(raw)
    except ConfigError as err:
        assert err.errors and all(isinstance(e, str) and ": " in e for e in err.errors)
        return
    assert load_config(cfg.to_dict()) == cfg  # whatever is accepted is a valid, stable config


@settings(max_examples=60, deadline=None)
@given(xy=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0,
                   max_size=3))
def test_env_target_fuzzing(xy):
    env = ConfigurableReacher(target=(0.05, -0.05), bounds=0.25)
    env.reset(seed=0)
    before = env.target.copy()
    arr = np.array(xy, dtype=np.float64)
    if arr.shape != (2,) or not np.isfinite(arr).all():
        with pytest.raises(ValueError):
            env.set_target(arr)
        assert np.array_equal(env.target, before)  # left as it was
    else:
        real = env.set_target(arr)
        assert np.all(np.abs(real) <= 0.25 + 1e-12)
        np.testing.assert_allclose(real, np.clip(arr, -0.25, 0.25))
    env.close()
