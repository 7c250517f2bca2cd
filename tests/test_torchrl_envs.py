"""make_reacher_env / set_targets / get_targets: the batched TorchRL Reacher."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from bilevel_torchrl.envs import (
    DENSE_ID,
    ReacherBatchEnv,
    ReacherConfig,
    get_targets,
    make_reacher_env,
    set_targets,
)


def mujoco_targets(env):
    """Target body (x, y) of every sub-env, read from MuJoCo by name."""
    return np.stack([e.data.body("target").xpos[:2] for e in env.base_env.envs])


@pytest.mark.parametrize("num_envs, sparse, target", [(1, False, None), (4, False, (0.1, 0.1)),
                                                      (3, True, [[0.0, 0.1], [0.1, 0.0],
                                                                 [-0.1, 0.2]])])
def test_check_env_specs(num_envs, sparse, target):
    env = make_reacher_env(ReacherConfig(sparse=sparse), target=target, seed=0,
                           num_envs=num_envs)
    assert isinstance(env, TransformedEnv) and isinstance(env.base_env, ReacherBatchEnv)
    assert env.batch_size == (num_envs,)
    check_env_specs(env)


def test_rollout_keys_dtypes_and_time_limit():
    env = make_reacher_env(target=(0.1, -0.1), seed=0, num_envs=2)
    td = env.rollout(120, break_when_any_done=False)
    assert td.shape == (2, 120)
    assert td["observation"].dtype == torch.float32 and td["next", "reward"].dtype == torch.float32
    trunc = td["next", "truncated"].squeeze(-1)
    # Truncated exactly at steps 50 and 100 of each lane; never terminated.
    assert trunc.nonzero()[:, 1].tolist() == [49, 99, 49, 99]
    assert not td["next", "terminated"].any()
    np.testing.assert_array_equal(td["next", "step_count"][0, :50, 0].numpy(), np.arange(1, 51))
    assert td["is_init"][:, [0, 50, 100]].all() and td["is_init"].sum() == 6
    # RewardSum: the episode's return at its last step.
    ep = td["next", "reward"][0, :50].sum()
    assert td["next", "episode_reward"][0, 49].item() == pytest.approx(ep.item(), rel=1e-5)


def test_base_env_reset_does_not_overwrite_returned_observations():
    base = make_reacher_env(target=(0.1, 0.1), seed=0, num_envs=2).base_env
    ref = make_reacher_env(target=(0.1, 0.1), seed=0, num_envs=2)
    torch.manual_seed(0)
    td = base.rollout(60, break_when_any_done=False)
    torch.manual_seed(0)
    td_ref = ref.rollout(60, break_when_any_done=False)  # DoubleToFloat copies
    torch.testing.assert_close(td["next", "observation"].float(), td_ref["next", "observation"])
    assert not torch.equal(td["next", "observation"][:, 49], td["observation"][:, 50])


def test_dense_reward_matches_observation_and_action():
    env = make_reacher_env(target=(0.05, 0.15), seed=1, num_envs=3)
    torch.manual_seed(0)
    td = env.rollout(40, break_when_any_done=False)
    dist = td["next", "observation"][..., 8:10].double().norm(dim=-1)
    ctrl = td["action"].double().pow(2).sum(-1)
    torch.testing.assert_close(td["next", "reward"][..., 0].double(), -dist - ctrl,
                               rtol=0, atol=1e-6)


def test_sparse_rewards_are_zero_or_minus_one():
    env = make_reacher_env(ReacherConfig(sparse=True), target=(0.1, 0.1), seed=0, num_envs=2)
    r = env.rollout(60, break_when_any_done=False)["next", "reward"]
    assert set(r.unique().tolist()) <= {-1.0, 0.0}


def test_matches_gymnasium_env_lane_by_lane():
    """Sub-env i seeded seed + i is the registered gymnasium env seeded seed + i."""
    seed, n = 11, 3
    targets = torch.tensor([[0.1, 0.1], [-0.2, 0.05], [0.0, -0.15]])
    env = make_reacher_env(target=targets, seed=seed, num_envs=n)
    torch.manual_seed(0)
    td = env.rollout(55, break_when_any_done=False)
    for i in range(n):
        g = gym.make(DENSE_ID, target=targets[i].tolist())
        obs, _ = g.reset(seed=seed + i)
        np.testing.assert_allclose(td["observation"][i, 0].numpy(), obs, atol=1e-6)
        for t in range(50):
            obs, r, _, trunc, _ = g.step(td["action"][i, t].numpy())
            np.testing.assert_allclose(td["next", "observation"][i, t].numpy(), obs, atol=1e-5)
            assert td["next", "reward"][i, t].item() == pytest.approx(r, abs=1e-5)
        assert trunc


def test_shared_and_per_lane_targets_are_mujoco_bodies():
    env = make_reacher_env(target=(0.3, -0.05), seed=0, num_envs=4)  # x clipped to 0.25
    env.reset()
    np.testing.assert_allclose(mujoco_targets(env), [[0.25, -0.05]] * 4, atol=1e-7)
    torch.testing.assert_close(get_targets(env), torch.tensor([[0.25, -0.05]] * 4))
    lanes = torch.tensor([[0.1, 0.1], [0.2, -0.1], [-0.1, 0.0], [0.0, 0.2]])
    real = set_targets(env, lanes)
    torch.testing.assert_close(real, lanes)
    env.reset()
    np.testing.assert_allclose(mujoco_targets(env), lanes.numpy(), atol=1e-7)


def test_set_targets_in_place_while_collecting():
    env = make_reacher_env(target=(0.1, 0.1), seed=0, num_envs=2)
    collector = Collector(env, None, frames_per_batch=100, total_frames=400)
    new = torch.tensor([[-0.1, 0.15], [0.2, 0.0]])
    seen = []
    for i, batch in enumerate(collector):
        seen.append(batch["next", "observation"][..., 4:6].clone())
        if i == 0:
            assert set_targets(env, new).shape == (2, 2)
    collector.shutdown()
    # The collector reset each lane after step 50 of batch 0, before the change;
    # the reset after the next episode picked the new targets up.
    torch.testing.assert_close(seen[1], torch.tensor([0.1, 0.1]).expand(2, 50, 2))
    torch.testing.assert_close(seen[2], new[:, None, :].expand(2, 50, 2))
    torch.testing.assert_close(seen[3], new[:, None, :].expand(2, 50, 2))


def test_same_seed_same_rollout_and_noise():
    cfg = ReacherConfig(config_noise=0.02)

    def run(seed):
        env = make_reacher_env(cfg, target=(0.1, 0.1), seed=seed, num_envs=3)
        env.reset()
        real = set_targets(env, (0.0, 0.1))
        torch.manual_seed(0)
        return real, env.rollout(60, break_when_any_done=False)

    r1, t1 = run(3)
    r2, t2 = run(3)
    r3, t3 = run(4)
    torch.testing.assert_close(r1, r2, rtol=0, atol=0)
    torch.testing.assert_close(t1["next", "observation"], t2["next", "observation"], rtol=0,
                               atol=0)
    assert not torch.equal(r1, r3)
    assert not torch.equal(t1["observation"], t3["observation"])
    assert not torch.equal(r1[0], r1[1])  # each lane draws its own noise


def test_collector_reset_applies_new_targets_at_once():
    env = make_reacher_env(target=(0.1, 0.1), seed=0, num_envs=2)
    collector = Collector(env, None, frames_per_batch=40, total_frames=120)
    batches = []
    for i, batch in enumerate(collector):
        batches.append(batch)
        if i == 0:
            set_targets(env, (0.2, -0.2))
            collector.reset()
    collector.shutdown()
    torch.testing.assert_close(batches[1]["observation"][..., 4:6],
                               torch.tensor([0.2, -0.2]).expand(2, 20, 2))
    assert (batches[1]["step_count"][:, 0] == 0).all()


def test_initial_noisy_targets_follow_the_seed():
    cfg = ReacherConfig(config_noise=0.02)
    a = get_targets(make_reacher_env(cfg, target=(0.1, 0.1), seed=5, num_envs=2))
    b = get_targets(make_reacher_env(cfg, target=(0.1, 0.1), seed=5, num_envs=2))
    c = get_targets(make_reacher_env(cfg, target=(0.1, 0.1), seed=6, num_envs=2))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(a, c) and not torch.equal(a[0], a[1])


@pytest.mark.parametrize("bad", [torch.tensor([float("nan"), 0.0]), [[0.1, 0.1]] * 3,
                                 [0.1, 0.2, 0.3], [[0.1, 0.1], [0.0, float("inf")]], "x"])
def test_set_targets_bad_input_leaves_targets(bad):
    env = make_reacher_env(target=[[0.1, 0.1], [0.0, 0.2]], seed=0, num_envs=2)
    before = get_targets(env)
    with pytest.raises(ValueError, match="targets"):
        set_targets(env, bad)
    torch.testing.assert_close(get_targets(env), before, rtol=0, atol=0)


def test_factory_bad_arguments():
    with pytest.raises(ValueError, match="ReacherConfig.num_envs: must be >= 1, got 0"):
        make_reacher_env(num_envs=0)
    with pytest.raises(ValueError, match="seed"):
        make_reacher_env(seed=1.5)
    with pytest.raises(ValueError, match="targets"):
        make_reacher_env(target=[[0.0, 0.0]] * 2, num_envs=3)
    with pytest.raises(ValueError, match="env: must be built by make_reacher_env"):
        set_targets(object(), (0.0, 0.0))
