"""A short seeded SAC run learns dense Reacher: it beats the random policy by a clear margin."""

import pytest
import torch

from bilevel_torchrl.envs import ReacherConfig, make_reacher_env
from bilevel_torchrl.inner import SACConfig, sac_for_reacher


def _random_policy_return(episodes: int, seed: int) -> float:
    """Independent baseline: uniform random actions on the same env, same episode length."""
    env = make_reacher_env(ReacherConfig(), num_envs=episodes, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    total = torch.zeros(episodes)
    for _ in range(50):
        td["action"] = torch.rand(episodes, 2, generator=gen) * 2 - 1
        td = env.step(td)
        total += td["next", "reward"].squeeze(-1)
        td = td["next"]
    env.close()
    return total.mean().item()


@pytest.mark.slow
def test_short_seeded_run_beats_random_policy_on_dense_reacher():
    cfg = SACConfig(
        seed=0,
        actor_hidden=(64, 64),
        critic_hidden=(64, 64),
        actor_lr=1e-3,
        critic_lr=1e-3,
        alpha_lr=1e-3,
        gamma=0.9,
        init_random_frames=500,
        eval_episodes=10,
        num_threads=1,
    )
    learner = sac_for_reacher(cfg, ReacherConfig())  # random target at each reset
    before = learner.evaluate(10)["return"]
    learner.train(2000)
    after = learner.evaluate(10)["return"]
    learner.close()
    random_ret = _random_policy_return(10, seed=1)
    # Random actions pay about -0.67 per step in control cost alone: near -43 in all.
    assert random_ret < -30
    assert after > random_ret + 15, (after, random_ret)
    assert after > before + 5, (after, before)
    assert after > -15, after
