"""J measured right: at the realized target, by the chosen estimator, with its standard error;
a grid reference whose noise is reported, and the oracle's W* re-evaluated on fresh episodes."""

import math

import pytest
import torch

from bilevel_torchrl.config import compose, load_config
from bilevel_torchrl.envs import get_targets
from bilevel_torchrl.envs.standins import AnalyticLane
from bilevel_torchrl.factory import make_lanes
from bilevel_torchrl.lower import LaneGroup, PerLane, SerialExecutor, combine_stats
from bilevel_torchrl.outer import FixedConfigurator, GridOracle
from bilevel_torchrl.seeding import seed_everything
from bilevel_torchrl.trainer import NestedTrainer, TrainerConfig, neighbour_diff
from bilevel_torchrl.upper import InnerResult, UpperConfig


def smoke_lanes(*overrides):
    cfg = load_config(compose("smoke", ["trainer.lanes=2", *overrides]))
    seed_everything(0)
    return make_lanes(cfg, 0), cfg


def capture_rollouts(lanes):
    """Record every evaluation rollout (its TensorDict) of ``lanes``."""
    seen = []
    make = lanes._make_eval_env

    def make_env(*a, **kw):
        env = make(*a, **kw)
        rollout = env.rollout

        def recorded(*ra, **rkw):
            td = rollout(*ra, **rkw)
            seen.append(td)
            return td

        env.rollout = recorded
        return env

    lanes._make_eval_env = make_env
    return seen


@pytest.fixture(scope="module")
def noisy():
    lanes, cfg = smoke_lanes("reacher.config_noise=0.03", "trainer.eval_episodes=3")
    seen = capture_rollouts(lanes)
    yield lanes, cfg, seen
    lanes.close()


def test_J_is_evaluated_at_the_realized_target_with_no_second_noise_draw(noisy):
    lanes, cfg, seen = noisy
    requested = torch.tensor([[0.1, -0.05], [-0.12, 0.08]])
    realized = lanes.configure(requested)
    assert float((realized - requested).abs().max()) > 1e-3  # the noise moved the targets
    J = lanes.evaluate()
    env = lanes._eval_env
    assert env.base_env.cfg.config_noise == 0.0
    # Every evaluation episode ran at its lane's realized target, exactly (Reacher's
    # observation holds the target at 4:6; the episodes are lane-major).
    obs_targets = seen[-1]["observation"][:, 0, 4:6]
    expected = realized.repeat_interleave(3, 0)
    torch.testing.assert_close(obs_targets[:len(expected)], expected)
    torch.testing.assert_close(get_targets(env)[:len(expected)], expected)
    # ... and J is the mean of those episodes' returns.
    ret = seen[-1]["next", "reward"].squeeze(-1).sum(-1)[:len(expected)].reshape(2, 3).mean(-1)
    torch.testing.assert_close(J, ret.float())


def test_the_discounted_estimator_weights_rewards_by_the_inner_gamma(noisy):
    lanes, cfg, seen = noisy
    targets = torch.tensor([[0.05, 0.05]])
    n = lanes.evaluations
    J_u, se_u = lanes.evaluate_at_stats(targets, episodes=4)
    r = seen[-1]["next", "reward"].squeeze(-1)[:4].double()  # [episodes, T]
    lanes.evaluations = n  # the same episodes again
    lanes.j_estimator = "discounted"
    try:
        J_d, se_d = lanes.evaluate_at_stats(targets, episodes=4)
    finally:
        lanes.j_estimator = "undiscounted"
    gamma = cfg.sac.gamma
    disc = (r * gamma ** torch.arange(r.shape[1], dtype=torch.float64)).sum(-1)
    und = r.sum(-1)
    assert float(J_u) == pytest.approx(float(und.mean()), rel=1e-5)
    assert float(J_d) == pytest.approx(float(disc.mean()), rel=1e-5)
    # the standard error is the episodes' sample std / sqrt(n)
    assert float(se_u) == pytest.approx(float(und.std() / 2), rel=1e-4)
    assert float(se_d) == pytest.approx(float(disc.std() / 2), rel=1e-4)
    assert 0 > float(J_d) > float(J_u)  # rewards are negative; later ones weigh less
    # one episode has no standard error
    assert math.isnan(float(lanes.evaluate_at_stats(targets, episodes=1)[1]))


def test_j_estimator_is_a_validated_upper_field():
    assert UpperConfig().j_estimator == "undiscounted"
    with pytest.raises(ValueError, match="j_estimator: must be one of"):
        UpperConfig(j_estimator="mc")
    lanes, _ = smoke_lanes("upper.j_estimator=discounted")
    try:
        assert lanes.j_estimator == "discounted"
    finally:
        lanes.close()


def test_the_stderr_travels_in_the_inner_result_and_is_logged(tmp_path):
    cfg = load_config(compose("smoke", ["trainer.eval_episodes=2", "trainer.outer_iterations=1",
                                        f"run_dir={tmp_path}", "trainer.figure_every=0"]))
    from bilevel_torchrl.factory import make_trainer

    tr = make_trainer(cfg)
    try:
        stats = tr.run()[0]
    finally:
        tr.close()
    se = tr.last_batch["next", "J_stderr"]
    assert se.shape == (2, 2, 1) and bool((se > 0).all())
    assert stats["J_stderr"] == pytest.approx(float(se.mean()), rel=1e-6)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    inner = EventAccumulator(str(tmp_path / "tb" / "inner")).Reload()
    outer = EventAccumulator(str(tmp_path / "tb" / "outer")).Reload()
    assert "inner/J_stderr" in inner.Tags()["scalars"]
    for tag in ("outer/J_stderr", "outer/J_grid_stderr", "outer/J_grid_neighbour_diff",
                "outer/oracle_W_star", "outer/oracle_W_star_fresh"):
        assert tag in outer.Tags()["scalars"], tag


def test_inner_results_merge_their_stderr():
    a = InnerResult(torch.zeros(1, 2), torch.ones(1), 5, J_stderr=torch.tensor([0.5]))
    b = InnerResult(torch.zeros(2, 2), torch.ones(2), 5, J_stderr=torch.tensor([0.1, 0.2]))
    torch.testing.assert_close(InnerResult.merge([a, b]).J_stderr, torch.tensor([0.5, 0.1, 0.2]))
    # the mean over groups has the error of a mean of independent estimates
    J, se = combine_stats([(torch.tensor([1.0]), torch.tensor([0.3])),
                           (torch.tensor([3.0]), torch.tensor([0.4]))])
    assert float(J) == 2.0 and float(se) == pytest.approx(0.25)


# ------------------------------------------------------------ the grid reference
class NoisyLanes:
    """J = -10 ||target - (0.2, 0.2)|| plus Gaussian noise of std ``sigma / sqrt(episodes)``
    per evaluation, with its standard error; ``asked`` records the points evaluated."""

    def __init__(self, lanes, sigma, seed=0):
        self.num_lanes, self.sigma, self.asked = lanes, sigma, []
        self.gen = torch.Generator().manual_seed(seed)
        self.targets = torch.zeros(lanes, 2)

    def f(self, xy):
        return -10 * (xy - torch.tensor([0.2, 0.2])).norm(dim=-1)

    def configure(self, targets):
        self.targets = targets.clone()
        return targets.clone()

    def train(self, frames):
        return {}

    def evaluate(self):
        return self.f(self.targets)

    def evaluate_at_stats(self, points, episodes=1):
        self.asked.append(points.clone())
        se = torch.full((len(points),), self.sigma / episodes ** 0.5)
        return self.f(points) + se * torch.randn(len(points), generator=self.gen), se

    def evaluate_at(self, points, episodes=1):
        return self.evaluate_at_stats(points, episodes)[0]


def reference_trainer(lanes, **kw):
    up = UpperConfig(max_shift=0.05, horizon=4, lambda_cost=1.0, reset_mode="fixed",
                            start_config=(-0.2, -0.2), phase_frames=0)
    cfg = TrainerConfig(outer_iterations=1, lanes=2, progress=False, oracle_every=1, **kw)
    return NestedTrainer(cfg, up, lanes, FixedConfigurator())


def test_the_fresh_reevaluation_removes_the_max_over_noise_from_W_star():
    bias = []
    for seed in range(8):
        lanes = NoisyLanes(2, sigma=3.0, seed=seed)
        tr = reference_trainer(lanes, eval_episodes=1, reference_episodes=1)
        ref = tr.reference()
        # the second evaluation asked only for the points the oracle's path visits
        path = tr.oracle.paths(tr.oracle.reset_indices("fixed", (-0.2, -0.2)))[0, 1:]
        torch.testing.assert_close(lanes.asked[1], tr.oracle.points[torch.unique(path)].float())
        # under the J it was chosen on, the path's value is W*
        own = tr.oracle.policy_values(tr.oracle.J)[tr.oracle.reset_indices("fixed", (-0.2, -0.2))]
        assert float(own) == pytest.approx(ref["oracle_W_star"], abs=1e-9)
        bias.append(ref["oracle_W_star"] - ref["oracle_W_star_fresh"])
        assert ref["J_grid_stderr"] == pytest.approx(3.0)
    # the maximum over noisy paths overstates the chosen path's value
    assert sum(bias) / len(bias) > 1.0, bias


def test_more_reference_episodes_shrink_the_reference_stderr_below_the_neighbour_difference():
    lanes = NoisyLanes(2, sigma=3.0)
    tr = reference_trainer(lanes, reference_episodes=1)
    few = tr.reference()
    true = neighbour_diff(lanes.f(tr.oracle.points.float()), tr.grid_n)  # about 0.4
    # one episode: the noise swamps the differences the oracle chooses by (the measured
    # neighbour difference is then mostly noise too)
    assert few["J_grid_stderr"] == pytest.approx(3.0) and few["J_grid_stderr"] > 5 * true
    assert few["J_grid_neighbour_diff"] > 5 * true
    many = reference_trainer(NoisyLanes(2, sigma=3.0), reference_episodes=400).reference()
    assert many["J_grid_stderr"] == pytest.approx(0.15)
    assert many["J_grid_stderr"] < true and 0.5 * true < many["J_grid_neighbour_diff"] < 2 * true


def test_an_exact_J_has_no_stderr_and_no_W_star_bias():
    lanes = PerLane([AnalyticLane() for _ in range(2)])
    ref = reference_trainer(lanes).reference()
    assert ref["J_grid_stderr"] == 0.0
    assert ref["oracle_W_star_fresh"] == pytest.approx(ref["oracle_W_star"], abs=1e-9)
    assert ref["oracle_W_star"] > ref["oracle_W_fixed"]


def test_policy_values_and_paths_on_a_known_landscape():
    pts = torch.tensor([[x, 0.0] for x in (0.0, 0.1, 0.2)], dtype=torch.float64)
    g = GridOracle(pts, torch.tensor([[-0.1, 0.0], [0.0, 0.0], [0.1, 0.0]]), 0.1,
                               0.25, 1.0, 0.5, 2)
    g.refresh(torch.tensor([0.0, 1.0, 3.0]))
    assert g.paths(torch.tensor([0])).tolist() == [[0, 1, 2]]
    # step 0: J(1) - 0.1, step 1: J(2) - 0.1, discounted by 0.5
    assert float(g.policy_values(g.J)[0]) == pytest.approx(0.9 + 0.5 * 2.9)
    assert float(g.policy_values(torch.tensor([0.0, 0.0, 0.0]))[0]) == pytest.approx(
        -0.1 - 0.05)


def test_neighbour_diff_is_the_median_over_both_axes():
    J = torch.tensor([[0.0, 1.0], [2.0, 4.0]]).reshape(-1)  # x-major: J[x, y]
    # along x: |2-0|, |4-1|; along y: |1-0|, |4-2|
    assert neighbour_diff(J, 2) == pytest.approx(2.0)  # median of (2, 3, 1, 2), lower middle


def test_groups_without_stats_report_a_zero_stderr():
    ex = SerialExecutor([LaneGroup(PerLane([AnalyticLane()]))])
    J, se = ex.evaluate_at_stats(torch.tensor([[0.0, 0.0]]), 3)
    assert float(se) == 0.0 and float(J) == pytest.approx(-0.21)
