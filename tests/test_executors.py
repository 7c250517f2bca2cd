"""Lane groups and the serial executor in this process; the upper MDP on its own; the config
of executors and lane groups (with the older keys)."""

import pytest
import torch

from bilevel_torchrl.config import ConfigError, load_config
from bilevel_torchrl.envs.standins import AnalyticLane
from bilevel_torchrl.lower import LaneGroup, PerLane, SerialExecutor
from bilevel_torchrl.seeding import seed_everything
from bilevel_torchrl.upper import InnerResult, UpperConfig, UpperMDP, UpperState


# ------------------------------------------------------------------- config
def test_lane_groups_default_and_the_older_keys_map_onto_them():
    assert load_config({}).inner.lane_groups == 1 and load_config({}).executor == "serial"
    cfg = load_config({"inner_sharing": "per_lane", "trainer": {"lanes": 4}})
    assert cfg.inner.lane_groups == 4
    assert load_config({"inner_sharing": "shared"}).inner.lane_groups == 1
    assert load_config({"inner": "analytic", "envs_per_lane": 3}).inner.kind == "analytic"
    assert load_config({"envs_per_lane": 3}).inner.envs_per_lane == 3
    # configs/default.yaml carries the older keys as null: they change nothing
    assert load_config({"inner_sharing": None, "envs_per_lane": None,
                        "inner": {"lane_groups": 2}}).inner.lane_groups == 2


def test_bad_executor_and_lane_group_fields_are_all_reported():
    with pytest.raises(ConfigError) as e:
        load_config({"executor": "dask", "trainer": {"lanes": 4}, "inner": {"lane_groups": 3},
                     "ray": {"cpus_per_actor": -1, "address": ""}, "inner_sharing": "half"})
    text = str(e.value)
    assert "executor: must be one of ('serial', 'ray'), got 'dask'" in text
    assert "ray.cpus_per_actor: must be >= 0.0, got -1.0" in text
    assert "ray.address: must be null" in text
    assert "inner.lane_groups" in text and "inner_sharing='half'" in text
    with pytest.raises(ConfigError, match=r"inner.lane_groups: must divide trainer.lanes \(4\), got 3"):
        load_config({"trainer": {"lanes": 4}, "inner": {"lane_groups": 3}})


# ------------------------------------------------------------------- groups
class Counting:
    """A lane oracle whose J depends on the global torch stream: J = target x + N(0, 1)."""

    def __init__(self, lanes):
        self.num_lanes, self.targets = lanes, torch.zeros(lanes, 2)

    def configure(self, targets):
        self.targets = targets.clone()
        return targets.clone()

    def train(self, frames, should_stop=None):
        return {"loss": float(torch.randn(()))}

    def evaluate(self):
        return self.targets[:, 0] + torch.randn(self.num_lanes)

    def evaluate_at(self, points):
        return points[:, 0]


def test_each_group_keeps_its_own_random_streams():
    seed_everything(0)
    a = LaneGroup(Counting(2))
    driver = torch.get_rng_state()
    r1 = a.step(torch.zeros(2, 2), 10)
    assert torch.equal(torch.get_rng_state(), driver)  # the driver's stream is untouched
    seed_everything(0)
    b = LaneGroup(Counting(2))
    torch.randn(100)  # the driver draws in between: the group's numbers do not change
    r2 = b.step(torch.zeros(2, 2), 10)
    assert torch.equal(r1.J, r2.J) and r1.metrics == r2.metrics


def test_serial_executor_splits_the_lanes_over_the_groups_and_merges_results():
    ex = SerialExecutor([LaneGroup(PerLane([AnalyticLane(), AnalyticLane()]), 0),
                         LaneGroup(PerLane([AnalyticLane()]), 1)])
    assert ex.num_lanes == 3 and ex.sizes == [2, 1]
    targets = torch.tensor([[0.1, 0.0], [0.0, 0.1], [-0.2, -0.2]])
    res = ex.step(targets, 5)
    assert isinstance(res, InnerResult) and res.frames == 5 and not res.stopped
    J = -torch.linalg.vector_norm(targets.double() - torch.tensor([0.21, 0.0]), dim=-1)
    torch.testing.assert_close(res.J.double(), J, atol=1e-6, rtol=0)
    torch.testing.assert_close(res.targets, targets)
    with pytest.raises(ValueError, match=r"targets: expected shape \[3, d\], got \[2, 2\]"):
        ex.step(targets[:2], 5)
    pts = torch.tensor([[0.0, 0.0], [0.21, 0.0]])
    torch.testing.assert_close(ex.evaluate_at(pts, 2), torch.tensor([-0.21, 0.0]), atol=1e-6,
                               rtol=0)


def test_inner_results_merge_as_documented():
    a = InnerResult(torch.zeros(1, 2), torch.tensor([1.0]), 10, False, 1, {"loss": 1.0},
                    {"phase_s": 2.0})
    b = InnerResult(torch.ones(2, 2), torch.tensor([2.0, 3.0]), 7, True, 2, {"loss": 3.0},
                    {"phase_s": 5.0})
    m = InnerResult.merge([a, b])
    assert m.targets.shape == (3, 2) and m.J is None and m.stopped and m.frames == 7
    assert m.mujoco_warnings == 3 and m.metrics == {"loss": 2.0} and m.timings == {"phase_s": 5.0}


# ---------------------------------------------------------------- upper MDP
class FixedJ:
    """An executor stand-in: J = 10 x of the realized target; records the calls."""

    num_lanes = 2

    def __init__(self):
        self.calls = []

    def reset(self, targets, with_J):
        self.calls.append(("reset", with_J))
        return targets.clone(), (10 * targets[:, 0] if with_J else None)

    def step(self, targets, frames):
        self.calls.append(("step", frames))
        return InnerResult(targets.clone(), 10 * targets[:, 0], frames)


def test_the_upper_mdp_on_its_own():
    cfg = UpperConfig(max_shift=0.05, horizon=2, lambda_cost=2.0, bounds=0.25,
                             start_config=(0.2, -0.1), phase_frames=9,
                             features=("time", "return"))
    lower = FixedJ()
    mdp = UpperMDP(cfg, lower, return_scale=0.5)
    s = mdp.reset()
    assert lower.calls == [("reset", True)] and s.k == 0
    torch.testing.assert_close(mdp.observation(s), torch.tensor([[0.8, -0.4, 0.0, 1.0]] * 2))
    step, res, shift = mdp.step(s, torch.tensor([[0.5, 0.0], [-0.01, 0.03]]))
    # the shift is clipped to max_shift, the target to the box, then R = J - lambda ||shift||
    torch.testing.assert_close(shift, torch.tensor([[0.05, 0.0], [-0.01, 0.03]]))
    torch.testing.assert_close(step.state.targets, torch.tensor([[0.25, -0.1], [0.19, -0.07]]))
    torch.testing.assert_close(step.reward, torch.tensor([2.5 - 0.1, 1.9 - 2 * 0.1 ** 0.5 * 0.1]))
    assert not step.done and step.state.k == 1 and lower.calls[-1] == ("step", 9)
    step2, _, _ = mdp.step(step.state, torch.zeros(2, 2))
    assert step2.done and step2.state.k == 2
    torch.testing.assert_close(mdp.observation(step2.state)[:, 2], torch.ones(2))
    with pytest.raises(ValueError, match="action: must be a finite"):
        mdp.step(s, torch.tensor([[float("nan"), 0.0], [0.0, 0.0]]))
    cfg_u = UpperConfig(reset_mode="uniform", bounds=0.2)
    a = UpperMDP(cfg_u, FixedJ(), generator=torch.Generator().manual_seed(3)).start_targets()
    b = UpperMDP(cfg_u, FixedJ(), generator=torch.Generator().manual_seed(3)).start_targets()
    assert torch.equal(a, b) and a.abs().max() <= 0.2
    assert isinstance(UpperState.from_dict(s.to_dict()), UpperState)
