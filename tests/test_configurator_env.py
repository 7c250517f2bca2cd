"""ConfiguratorEnv (upper level) with the analytic and the tabular oracles."""

import functools
import itertools
import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from bilevel_torchrl.envs import (
    AnalyticLane,
    SingleLane,
    TabularLane,
    grid_points,
    reacher_grid_mdp,
)
from bilevel_torchrl.tabular import policy_iteration, upper_level_vi, upper_reward
from bilevel_torchrl.trainer import ConfiguratorEnv
from bilevel_torchrl.upper import UpperConfig, grid_upper_mdp


@functools.cache
def grid_oracle(n: int = 5, bounds: float = 0.25) -> TabularLane:
    """One solved grid per size: value iteration is the slow part of these tests.

    The oracle's only state is the current configuration, which every use sets
    (a reset configures it) before reading J.
    """
    return TabularLane.reacher_grid(n=n, bounds=bounds)


def step(env, td, action):
    td["action"] = torch.as_tensor(action, dtype=torch.float32)
    out = env.step(td)
    return out["next"].clone()


@pytest.mark.parametrize("cfg", [
    UpperConfig(),
    UpperConfig(reset_mode="uniform", features=("time", "return"), horizon=3),
    UpperConfig(objective="adversarial", features=("return",))])
@pytest.mark.parametrize("tabular", [False, True])
def test_check_env_specs(cfg, tabular):
    oracle = grid_oracle(5) if tabular else AnalyticLane()
    check_env_specs(ConfiguratorEnv(cfg, oracle, seed=0))


def test_oracles_satisfy_protocol():
    assert isinstance(AnalyticLane(), SingleLane)
    assert isinstance(grid_oracle(3), SingleLane)


@pytest.mark.parametrize("objective, sign", [("cooperative", 1.0), ("adversarial", -1.0)])
def test_reward_equals_formula_under_analytic_oracle(objective, sign):
    lam, s, b = 0.3, 0.05, 0.25
    cfg = UpperConfig(max_shift=s, horizon=6, lambda_cost=lam, start_config=(0.2, 0.1),
                             objective=objective, features=("time", "return"))
    env = ConfiguratorEnv(cfg, AnalyticLane(bounds=b))
    td = env.reset()
    target = np.array([0.2, 0.1])
    np.testing.assert_allclose(td["target"].numpy(), target, atol=1e-7)
    actions = [(0.03, 0.04), (0.5, -0.01), (0.05, 0.05), (-0.2, 0.0), (0.0, 0.0), (0.01, -0.07)]
    for k, a in enumerate(actions):
        nxt = step(env, td, a)
        applied = np.clip(a, -s, s)
        target = np.clip(target + applied, -b, b)
        J = -math.dist(target, (0.21, 0.0))
        R = sign * J - lam * np.linalg.norm(applied)
        np.testing.assert_allclose(nxt["target"].numpy(), target, atol=1e-6)
        assert nxt["reward"].item() == pytest.approx(R, abs=1e-6)
        assert nxt["inner_return"].item() == pytest.approx(J, abs=1e-6)
        assert nxt["cost"].item() == pytest.approx(lam * np.linalg.norm(applied), abs=1e-6)
        # upper.UpperMDP's observation, the trainer's too: target / bounds, k / K, J
        np.testing.assert_allclose(nxt["observation"].numpy(),
                                   [*(target / b), (k + 1) / 6, J], atol=1e-6)
        assert nxt["done"].item() == (k == 5) and nxt["terminated"].item() == (k == 5)
        assert not nxt["truncated"].item()
        td = nxt


def test_horizon_and_phase_frames():
    oracle = AnalyticLane()
    env = ConfiguratorEnv(UpperConfig(horizon=4, phase_frames=250), oracle, seed=0)
    td = env.rollout(100)  # stops at the first done
    assert td.shape == (4,)
    assert td["next", "done"][:, 0].tolist() == [False, False, False, True]
    assert oracle.frames_trained == 1000 and env.last_train_info == {"frames": 250}


def test_lanes_in_a_serial_env():
    from torchrl.envs import SerialEnv

    cfg = UpperConfig(reset_mode="uniform", horizon=3)
    env = SerialEnv(2, [lambda: ConfiguratorEnv(cfg, AnalyticLane(), seed=0),
                        lambda: ConfiguratorEnv(cfg, AnalyticLane(), seed=1)])
    td = env.rollout(3)
    assert td.shape == (2, 3)
    assert not torch.equal(td["target"][0, 0], td["target"][1, 0])
    J = -torch.linalg.vector_norm(td["next", "target"].double() - torch.tensor([0.21, 0.0]),
                                  dim=-1)
    cost = 0.1 * td["action"].double().norm(dim=-1)
    torch.testing.assert_close(td["next", "reward"][..., 0].double(), J - cost, atol=1e-6,
                               rtol=0)
    env.close()


def test_uniform_reset_is_seeded_and_in_box():
    cfg = UpperConfig(reset_mode="uniform", bounds=0.2)

    def starts(seed):
        env = ConfiguratorEnv(cfg, AnalyticLane(bounds=0.2), seed=seed)
        return torch.stack([env.reset()["target"] for _ in range(200)])

    a, b, c = starts(0), starts(0), starts(1)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(a, c)
    assert a.abs().max() <= 0.2 and a.abs().max() > 0.18
    assert abs(a.mean().item()) < 0.02  # uniform over the box: mean about 0


def test_fixed_reset_and_set_seed_repeat_rollouts():
    cfg = UpperConfig(start_config=(-0.1, 0.05))
    env = ConfiguratorEnv(cfg, AnalyticLane(config_noise=0.01, seed=3))
    torch.testing.assert_close(env.reset()["target"], torch.tensor([-0.1, 0.05]), atol=0.05,
                               rtol=0)
    env2 = ConfiguratorEnv(UpperConfig(reset_mode="uniform"), AnalyticLane(), seed=0)
    env2.set_seed(5)
    torch.manual_seed(0)
    r1 = env2.rollout(10)
    env2.set_seed(5)
    torch.manual_seed(0)
    r2 = env2.rollout(10)
    torch.testing.assert_close(r1["next", "reward"], r2["next", "reward"], rtol=0, atol=0)


# ---------------------------------------------------------------- tabular oracle
def test_tabular_returns_equal_policy_iteration():
    """lower_level_vi's J (used by the oracle) against an independent exact solver."""
    oracle = TabularLane.reacher_grid(n=4, gamma=0.8)
    kernels, r, mu0 = oracle.mdp["kernels"], oracle.mdp["r"], oracle.mdp["mu0"]
    V, _ = policy_iteration(kernels.contiguous(), r, 0.8)
    torch.testing.assert_close(oracle.returns, V @ mu0, rtol=0, atol=1e-8)


def test_reacher_grid_structure():
    kernels, r, mu0, points = reacher_grid_mdp(n=5, bounds=0.25)
    oracle = grid_oracle(5, 0.25)
    corners = points.abs().amin(-1) > 0.2  # (+-0.25, +-0.25): out of the arm's reach
    reach = points.norm(dim=-1) <= 0.21
    assert corners.sum() == 4
    assert oracle.returns[corners].max() < oracle.returns[reach].min()
    assert torch.all(mu0[~reach] == 0) and mu0.sum().item() == pytest.approx(1.0)


def test_tabular_configure_snaps_to_grid():
    oracle = grid_oracle(5, 0.25)
    torch.testing.assert_close(oracle.configure(torch.tensor([0.11, -0.02])),
                               torch.tensor([0.125, 0.0], dtype=torch.float64))
    assert oracle.evaluate() == pytest.approx(oracle.returns[oracle.index].item())
    torch.testing.assert_close(oracle.configure(torch.tensor([5.0, -5.0])),
                               torch.tensor([0.25, -0.25], dtype=torch.float64))


def _shifts(h):
    return torch.tensor([[0, 0], [h, 0], [-h, 0], [0, h], [0, -h]], dtype=torch.float64)


@pytest.mark.parametrize("objective", ["cooperative", "adversarial"])
def test_env_rewards_equal_upper_reward(objective):
    n, b, lam_c = 5, 0.25, 0.2
    h = 2 * b / (n - 1)
    oracle = grid_oracle(n, b)
    points, shifts = grid_points(n, b), _shifts(h)
    Q, cost = grid_upper_mdp(points, shifts, lam_c, b)
    J = oracle.returns if objective == "cooperative" else -oracle.returns
    R = upper_reward(Q, J, cost)
    for i in range(points.shape[0]):
        cfg = UpperConfig(max_shift=h, lambda_cost=lam_c, bounds=b, horizon=1,
                                 start_config=tuple(points[i].tolist()), objective=objective)
        env = ConfiguratorEnv(cfg, oracle)
        for k in range(shifts.shape[0]):
            nxt = step(env, env.reset(), shifts[k])
            assert nxt["reward"].item() == pytest.approx(R[i, k].item(), abs=1e-6)
            torch.testing.assert_close(nxt["target"].double(), points[Q[i, k]], atol=1e-7,
                                       rtol=0)


def test_best_env_return_equals_bilevel_value_iteration():
    """Max over all K-step shift sequences in the env = K sweeps of upper_level_vi."""
    n, b, lam_c, disc, K = 4, 0.25, 0.1, 0.9, 3
    h = 2 * b / (n - 1)
    oracle = grid_oracle(n, b)
    points, shifts = grid_points(n, b), _shifts(h)
    Q, cost = grid_upper_mdp(points, shifts, lam_c, b)
    W = upper_level_vi(Q, oracle.returns, disc, iters=K, cost=cost).values
    for start in (0, 5, 10):
        cfg = UpperConfig(max_shift=h, lambda_cost=lam_c, bounds=b, horizon=K,
                                 start_config=tuple(points[start].tolist()))
        env = ConfiguratorEnv(cfg, oracle)
        best = -math.inf
        for seq in itertools.product(range(shifts.shape[0]), repeat=K):
            td, ret = env.reset(), 0.0
            for k, a in enumerate(seq):
                td = step(env, td, shifts[a])
                ret += disc**k * td["reward"].item()
            best = max(best, ret)
        assert best == pytest.approx(W[start].item(), abs=1e-5)


# -------------------------------------------------------------------- bad inputs
def test_bad_action_raises():
    env = ConfiguratorEnv(UpperConfig(), AnalyticLane())
    td = env.reset()
    with pytest.raises(ValueError, match="action: must be a finite"):
        step(env, td, (float("nan"), 0.0))


class _NoTrain:
    def configure(self, target):
        return target

    def evaluate(self):
        return 0.0


def test_bad_lane_and_config_objects():
    with pytest.raises(ValueError, match=r"lane: .*lacks \['train'\]"):
        ConfiguratorEnv(UpperConfig(), _NoTrain())
    with pytest.raises(ValueError, match="cfg: must be a UpperConfig"):
        ConfiguratorEnv({"horizon": 3}, AnalyticLane())

    class BadJ(AnalyticLane):
        def evaluate(self):
            return float("nan")

    from bilevel_torchrl.guards import NonFiniteError

    env = ConfiguratorEnv(UpperConfig(), BadJ())
    with pytest.raises(NonFiniteError, match=r"lower level's J\): non-finite J=\[nan\]"):
        step(env, env.reset(), (0.0, 0.0))


@pytest.mark.parametrize("kwargs, msg", [
    ({"max_shift": 0.0}, "UpperConfig.max_shift: must be > 0.0, got 0.0"),
    ({"horizon": 0}, "UpperConfig.horizon: must be >= 1, got 0"),
    ({"lambda_cost": -1}, "UpperConfig.lambda_cost: must be >= 0.0, got -1.0"),
    ({"reset_mode": "random"}, "UpperConfig.reset_mode: must be one of"),
    ({"objective": "selfish"}, "UpperConfig.objective"),
    ({"start_config": (0.3, 0.0)}, r"UpperConfig.start_config\[0\]: must be <= 0.25"),
    ({"start_config": (float("nan"), 0.0)}, r"start_config\[0\]: must be finite, got nan"),
    ({"features": ("speed",)}, "UpperConfig.features"),
    ({"phase_frames": -5}, "UpperConfig.phase_frames: must be >= 0, got -5")])
def test_configurator_config_validation(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        UpperConfig(**kwargs)


def test_tabular_oracle_bad_inputs():
    with pytest.raises(ValueError, match=r"TabularLane.returns: must have shape \[4\]"):
        TabularLane(grid_points(2, 0.25), torch.zeros(3))
    with pytest.raises(ValueError, match="target: must be finite"):
        grid_oracle(3).configure(torch.tensor([0.0, float("inf")]))
    with pytest.raises(ValueError, match="grid_upper_mdp.shifts"):
        grid_upper_mdp(grid_points(2, 0.25), torch.zeros(3), 0.1, 0.25)


def test_step_td_type():
    env = ConfiguratorEnv(UpperConfig(), AnalyticLane())
    out = env.rand_step(env.reset())
    assert isinstance(out, TensorDict)
