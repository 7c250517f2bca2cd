"""PAIRED (outer.paired): the regret against a hand computation, the adversary rewarded by it
(not by -J), its shifts shared by both learners of a pair, the config it needs, a stopped run
resumed to the numbers of an uninterrupted one, the checkpoint holding both learners and the
adversary, and robustness.py judging the protagonist or, on request, the antagonist."""

import os
import sys

import pytest
import torch
from tensordict import TensorDict

from bilevel_torchrl.checkpoint import load_latest
from bilevel_torchrl.config import ConfigError, compose, load_config
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.lower import read_group_states
from bilevel_torchrl.outer import PAIRED, PPOConfig, PPOConfigurator

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import robustness  # noqa: E402  scripts/robustness.py

QUIET = ["trainer.progress=false", "trainer.figure_every=0"]


def smoke(run_dir, *over):
    return load_config(compose("smoke", [*QUIET, f"run_dir={run_dir}",
                                         "trainer.configurator=paired", "trainer.oracle_every=0",
                                         "trainer.final_evaluation=false", *over]))


def made_up_batch(J, J_max, cost, K=3):
    """A ``[lanes, K]`` batch as the trainer gives it, with the given J, J_max and cost."""
    L = J.shape[0]
    obs = torch.zeros(L, K, 3)
    return TensorDict({
        "observation": obs, "action": torch.zeros(L, K, 2),
        "action_log_prob": torch.zeros(L, K),
        "next": TensorDict({"observation": obs.clone(), "J": J, "J_max": J_max, "cost": cost,
                            "raw_reward": J - cost, "reward": 0.1 * (J - cost),
                            "done": torch.zeros(L, K, 1, dtype=torch.bool),
                            "terminated": torch.zeros(L, K, 1, dtype=torch.bool)},
                           batch_size=[L, K]),
    }, batch_size=[L, K])


def test_the_regret_is_the_antagonists_best_episode_minus_the_protagonists_mean():
    adversary = PPOConfigurator(3, 0.05, PPOConfig(action="continuous"))
    paired = PAIRED(adversary, lanes=4, reward_scale=0.1)
    # lanes 0, 1: the protagonist's; 2, 3: the antagonist's, pair i = (i, 2 + i)
    J = torch.tensor([[-5.0, -4.0, -3.0], [-9.0, -8.0, -8.5],
                      [-6.0, -2.0, -3.5], [-7.0, -7.5, -6.0]]).unsqueeze(-1)
    J_max = J + torch.tensor([[0.5], [0.25], [1.0], [2.0]]).unsqueeze(-1)
    cost = torch.tensor([[1.0, 0.5, 0.0], [0.0, 0.0, 0.25],
                         [1.0, 0.5, 0.0], [0.0, 0.0, 0.25]]).unsqueeze(-1)
    by_hand = [[(-6.0 + 1.0) - (-5.0), (-2.0 + 1.0) - (-4.0), (-3.5 + 1.0) - (-3.0)],
               [(-7.0 + 2.0) - (-9.0), (-7.5 + 2.0) - (-8.0), (-6.0 + 2.0) - (-8.5)]]
    out = paired.rewards(made_up_batch(J, J_max, cost))
    assert torch.allclose(out["regret"].squeeze(-1), torch.tensor(by_hand))
    assert torch.allclose(out["reward"].squeeze(-1),
                          torch.tensor(by_hand) - cost[:2].squeeze(-1))
    # the adversary learns from the regret less the cost, scaled, not from J - C (or -J)
    seen = {}

    def spy(sub):
        seen["reward"], seen["raw"] = sub["next", "reward"].clone(), sub["next", "raw_reward"]
        return {}

    adversary.update = spy
    m = paired.update(made_up_batch(J, J_max, cost))
    assert torch.allclose(seen["raw"].squeeze(-1), torch.tensor(by_hand) - cost[:2].squeeze(-1))
    assert torch.allclose(seen["reward"], 0.1 * seen["raw"])
    assert not torch.allclose(seen["raw"], -J[:2]) and not torch.allclose(seen["raw"],
                                                                          J[:2] - cost[:2])
    assert m["regret"] == pytest.approx(sum(map(sum, by_hand)) / 6)
    assert m["J_protagonist"] == pytest.approx(float(J[:2].mean()))
    assert m["J_antagonist"] == pytest.approx(float(J[2:].mean()))


def test_both_learners_of_a_pair_get_the_adversarys_shift():
    torch.manual_seed(0)
    paired = PAIRED(PPOConfigurator(3, 0.05, PPOConfig(action="continuous")), lanes=6)
    td = TensorDict({"observation": torch.randn(6, 3)}, batch_size=[6])
    td = paired.act(td)
    assert torch.equal(td["action"][:3], td["action"][3:])
    assert not torch.equal(td["action"][0], td["action"][1])  # pairs differ from each other
    with pytest.raises(ValueError, match="trainer.lanes: PAIRED pairs .* even, got 3"):
        PAIRED(PPOConfigurator(3, 0.05), lanes=3)


def test_the_teachers_config_runs_paired_with_a_lane_group_per_learner(tmp_path):
    cfg = load_config(compose("teachers", [f"run_dir={tmp_path}", "trainer.configurator=paired"]))
    assert (cfg.trainer.lanes, cfg.inner.lane_groups) == (8, 2)  # 4 lanes each, as the teachers
    own = load_config(compose("teachers", [f"run_dir={tmp_path}"]))
    assert (own.trainer.lanes, own.inner.lane_groups) == (4, 1)
    again = load_config(cfg.to_dict())  # a checkpoint's config is not doubled again
    assert (again.trainer.lanes, again.inner.lane_groups) == (8, 2)
    for over, said in [
        (["inner.lane_groups=4"], "inner.lane_groups: PAIRED trains a protagonist and an "
                                  "antagonist, one lane group each, so it must be 2, got 4"),
        (["upper.reset_mode=uniform"], "upper.reset_mode: both learners of a pair must start on "
                                       "one configuration"),
        (["upper.objective=adversarial"], "upper.objective: PAIRED's adversary is rewarded by "
                                          "the regret"),
        (["trainer.final_evaluation=true"], "trainer.final_evaluation: PAIRED's student is "
                                            "judged by scripts/robustness.py"),
        (["trainer.oracle_every=2"], "trainer.oracle_every: a grid reference would average"),
    ]:
        with pytest.raises(ConfigError, match=said.replace("(", r"\(").replace(")", r"\)")):
            load_config(compose("teachers", [f"run_dir={tmp_path}",
                                             "trainer.configurator=paired", *over]))


def test_a_stopped_paired_run_resumes_to_an_uninterrupted_ones_numbers_and_is_judged(tmp_path):
    from test_teacher_runs import StopAt

    over = ["trainer.outer_iterations=2", "upper.phase_frames=100", "sac.frames_per_batch=50"]
    full = make_trainer(smoke(tmp_path / "full", *over))
    try:
        hist = full.run()
    finally:
        full.close()
    cut = make_trainer(smoke(tmp_path / "cut", *over))
    cut.callbacks.append(StopAt(1, 0))
    try:
        cut.run()
        assert cut.partial is not None and cut.iteration == 1
    finally:
        cut.close()
    again = make_trainer(smoke(tmp_path / "cut", *over), resume=str(tmp_path / "cut"))
    try:
        hist2 = again.run()
    finally:
        again.close()
    keys = ("episode_return", "J_mean", "inner_frames", "outer_steps", "paired/regret",
            "paired/J_protagonist", "paired/J_antagonist", "paired/loss_objective")
    assert len(hist) == len(hist2) == 2
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tmp_path / "full" / "tb" / "outer"))
    acc.Reload()
    assert {"outer/paired/regret", "outer/paired/J_protagonist", "outer/paired/J_antagonist",
            "outer/paired/loss_objective", "outer/paired/entropy"} <= set(acc.Tags()["scalars"])
    for a, b in zip(hist, hist2, strict=True):
        for key in keys:
            assert a[key] == b[key], (key, a[key], b[key])
    # the checkpoint: both learners (one lane group each) and the adversary
    state, _, _ = load_latest(str(tmp_path / "cut"))
    groups = read_group_states(str(tmp_path / "cut"), state)
    assert len(groups) == 2
    frames = [g["lanes"]["learner"]["counters"]["frames"] for g in groups]
    assert frames[0] == frames[1] > 0  # the antagonist trains as much as the protagonist
    assert state["configurator"]["roles"] == {"protagonist": 0, "antagonist": 1}
    assert set(state["configurator"]["adversary"]) >= {"policy", "value", "optim"}
    # robustness.py judges the protagonist by default, the antagonist on request
    rows = {}
    for learner in ("protagonist", "antagonist"):
        rows[learner], info = robustness.evaluate_run(str(tmp_path / "cut"), 4, 2,
                                                      learner=learner)
        assert info["learner"] == learner and {r["learner"] for r in rows[learner]} == {learner}
    assert info["method"] == "paired_antagonist"
    assert [r["J"] for r in rows["protagonist"]] != [r["J"] for r in rows["antagonist"]]
    import _script  # tests/_script.py: a script as a fork of this process

    r = _script.run([sys.executable, os.path.join(ROOT, "scripts", "evaluate.py"),
                     str(tmp_path / "cut"), "--no-plot"], cwd=ROOT)
    assert r.returncode == 2 and "a PAIRED run has two learners" in r.stderr
    # a run of one learner has no antagonist
    with pytest.raises(ValueError, match="--learner: antagonist: the run's configurator 'ppo'"):
        robustness.evaluate_run(str(make_ppo_run(tmp_path / "ppo")), 4, 2, learner="antagonist")


def make_ppo_run(run_dir):
    cfg = load_config(compose("smoke", [*QUIET, f"run_dir={run_dir}", "trainer.oracle_every=0",
                                        "trainer.final_evaluation=false",
                                        "trainer.outer_iterations=1"]))
    tr = make_trainer(cfg)
    try:
        tr.run()
    finally:
        tr.close()
    return run_dir
