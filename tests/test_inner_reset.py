"""upper.inner_reset: per_episode starts every outer episode from the lane group's built learner
(serial, across checkpoints; under Ray: tests/test_ray.py); the "frames_trained" feature shows
the continual learner's progress."""

import dataclasses
import math
import os

import pytest
import torch

from bilevel_torchrl.checkpoint import load_checkpoint
from bilevel_torchrl.config import ConfigError, compose, load_config
from bilevel_torchrl.envs.standins import AnalyticLane
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.lower import LaneGroup, PerLane, SerialExecutor
from bilevel_torchrl.outer import FixedConfigurator
from bilevel_torchrl.trainer import NestedTrainer, TrainerConfig
from bilevel_torchrl.upper import UpperConfig


def smoke(tmp_path, *overrides):
    return load_config(compose("smoke", [f"run_dir={tmp_path}", "trainer.tensorboard=false",
                                         "trainer.figure_every=0", *overrides]))


def weights(group):
    return {k: v.clone() for k, v in group.lower.learner.actor_net.state_dict().items()}


def same(a, b):
    return all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("mode", ["none", "per_episode"])
def test_per_episode_reloads_the_built_learner_at_every_upper_reset(tmp_path, mode):
    tr = make_trainer(smoke(tmp_path, f"upper.inner_reset={mode}"))
    try:
        g = tr.executor.groups[0]
        built, frames0 = weights(g), g.lower.learner.frames
        tr.run()  # 2 outer iterations: the learner trains in each
        trained = weights(g)
        assert not same(built, trained)
        n = g.lower.evaluations
        tr.mdp.reset()
        learner = g.lower.learner
        if mode == "per_episode":
            assert same(built, weights(g)) and learner.frames == frames0 and len(learner.buffer) == 0
        else:
            assert same(trained, weights(g)) and learner.frames > frames0 and len(learner.buffer) > 0
        assert g.lower.evaluations == n  # the re-seeding counters go on either way
        tr.run_iteration()
        tr.reference()  # per_episode: the grid reference is the episodes' starting learner
        assert same(built, weights(g)) == (mode == "per_episode")
    finally:
        tr.close()


def test_per_episode_survives_a_checkpoint_and_resume(tmp_path):
    overrides = ("upper.inner_reset=per_episode",)
    full = make_trainer(smoke(tmp_path / "full", *overrides, "trainer.outer_iterations=3"))
    try:
        h_full = full.run()
    finally:
        full.close()
    part = make_trainer(smoke(tmp_path / "part", *overrides, "trainer.outer_iterations=2"))
    try:
        part.run()
        initial = part.executor.groups[0].initial
        state = load_checkpoint(os.path.join(tmp_path, "part", "groups", "group000_00000002.pt"))
        assert state["initial"] is not None and torch.equal(
            state["initial"]["actor"][next(iter(initial["actor"]))],
            initial["actor"][next(iter(initial["actor"]))])
    finally:
        part.close()
    resumed = make_trainer(smoke(tmp_path / "resumed", *overrides, "trainer.outer_iterations=3"))
    try:
        g = resumed.executor.groups[0]
        for v in g.initial["actor"].values():  # the file's initial state wins over the rebuild
            v.zero_()
        resumed.resume(str(tmp_path / "part"))
        assert not all(bool((v == 0).all()) for v in g.initial["actor"].values())
        h_res = resumed.run()
    finally:
        resumed.close()
    assert [h["episode_return"] for h in h_res] == [h["episode_return"] for h in h_full]


def test_frames_trained_feature_counts_the_learners_frames():
    up = dict(max_shift=0.05, horizon=2, lambda_cost=0.5, start_config=(0.0, 0.0),
              phase_frames=10, features=("time", "frames_trained"))
    # K N = 20 frames per lane per outer episode; before the second episode a continual
    # learner has trained on 20 per lane
    for mode, at_reset in (("none", math.log1p(20 / 20)), ("per_episode", 0.0)):
        cfg = UpperConfig(**up, inner_reset=mode)
        tr = NestedTrainer(TrainerConfig(outer_iterations=2, lanes=2, progress=False,
                                         oracle_every=0), cfg,
                           PerLane([AnalyticLane() for _ in range(2)]), FixedConfigurator())
        tr.run()
        obs = tr.last_batch["observation"][..., -1]  # the second outer episode's
        # k = 0: the frames before the episode; k = 1: one phase (10 frames) more
        assert obs[:, 0].tolist() == pytest.approx([at_reset] * 2)
        frames = (0 if mode == "per_episode" else 20) + 10
        assert obs[:, 1].tolist() == pytest.approx([math.log1p(frames / 20)] * 2)


def test_a_lower_level_built_for_another_inner_reset_is_refused():
    ex = SerialExecutor([LaneGroup(PerLane([AnalyticLane()]), inner_reset="none")])
    up = UpperConfig(inner_reset="per_episode")
    with pytest.raises(ValueError, match="another inner_reset"):
        NestedTrainer(TrainerConfig(lanes=1, progress=False), up, ex, FixedConfigurator())


def test_new_fields_are_validated_and_fixed_on_resume():
    with pytest.raises(ConfigError) as e:
        load_config({"upper": {"inner_reset": "always", "features": ["frames"]},
                     "trainer": {"reference_episodes": -1}})
    msg = str(e.value)
    for field in ("upper.inner_reset", "upper.features", "trainer.reference_episodes"):
        assert field in msg
    from bilevel_torchrl.config import resume_rule

    for field in ("upper.inner_reset", "upper.j_estimator", "upper.features",
                  "trainer.reference_episodes"):
        assert resume_rule(field) == "fixed"
    assert dataclasses.fields(UpperConfig)
