"""ConfigurableReacher (gymnasium) and the sparse-Reacher heuristic."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from bilevel_torchrl.envs import (
    DENSE_ID,
    SPARSE_ID,
    ConfigurableReacher,
    ReacherConfig,
    sparse_reacher_heuristic,
)


def body_xy(env, name):
    """(x, y) of a MuJoCo body, read by name (not through the env's cached ids)."""
    return np.array(env.unwrapped.data.body(name).xpos[:2])


# ----------------------------------------------------------------------- API checks
# Reacher-v5's own observation space is unbounded; the checker warns about it.
@pytest.mark.filterwarnings("ignore:.*Box observation space:UserWarning")
@pytest.mark.parametrize("kwargs", [{}, {"target": (0.1, -0.05)},
                                    {"target": (0.0, 0.2), "sparse": True},
                                    {"target": (0.1, 0.1), "config_noise": 0.01}])
def test_gymnasium_check_env(kwargs):
    env = ConfigurableReacher(**kwargs)
    check_env(env, skip_render_check=True)


def test_registered_ids_have_50_step_episodes():
    for env_id, sparse in ((DENSE_ID, False), (SPARSE_ID, True)):
        assert env_id in gym.registry
        env = gym.make(env_id, target=(0.1, 0.1))
        assert env.spec.max_episode_steps == 50
        assert env.unwrapped.sparse is sparse
        env.reset(seed=0)
        steps = 0
        truncated = False
        while not truncated:
            _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
            assert not terminated
            steps += 1
        assert steps == 50


def test_unconfigured_env_is_reacher_v5():
    """target=None reproduces Reacher-v5 exactly: same seed, same actions, same outputs."""
    ref = gym.make("Reacher-v5")
    env = gym.make(DENSE_ID)
    rng = np.random.default_rng(0)
    for seed in (0, 1):
        o_ref, _ = ref.reset(seed=seed)
        o, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(o, o_ref)
        for _ in range(60):
            a = rng.uniform(-1, 1, 2).astype(np.float32)
            o_ref, r_ref, te_ref, tr_ref, _ = ref.step(a)
            o, r, te, tr, _ = env.step(a)
            np.testing.assert_allclose(o, o_ref, rtol=0, atol=1e-14)
            assert r == pytest.approx(r_ref, abs=1e-12)
            assert (te, tr) == (te_ref, tr_ref)
            if tr:
                ref.reset()
                env.reset()


# ----------------------------------------------------------------- target semantics
@settings(max_examples=25, deadline=None)
@given(x=st.floats(-0.6, 0.6), y=st.floats(-0.6, 0.6), bounds=st.sampled_from([0.1, 0.25, 0.27]))
def test_realized_target_is_clipped_and_is_mujoco_body(x, y, bounds):
    env = ConfigurableReacher(bounds=bounds)
    real = env.set_target((x, y))
    np.testing.assert_array_equal(real, np.clip([x, y], -bounds, bounds))
    obs, info = env.reset(seed=1)
    np.testing.assert_allclose(body_xy(env, "target"), real, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(info["target"], real)
    np.testing.assert_array_equal(info["target_requested"], [x, y])
    np.testing.assert_array_equal(obs[4:6], real)


def test_noisy_target_statistics_and_body_position():
    sigma, ideal = 0.02, np.array([0.1, -0.05])
    env = ConfigurableReacher(config_noise=sigma)
    env.reset(seed=3)
    draws = np.stack([env.set_target(ideal) for _ in range(2000)])
    # Gaussian around the clipped target: mean within 5 standard errors, std within 10%.
    assert np.all(np.abs(draws.mean(0) - ideal) < 5 * sigma / np.sqrt(len(draws)))
    assert np.all(np.abs(draws.std(0) / sigma - 1) < 0.1)
    _, info = env.reset()
    np.testing.assert_array_equal(info["target_ideal"], ideal)
    np.testing.assert_allclose(body_xy(env, "target"), draws[-1], rtol=0, atol=1e-15)
    assert np.linalg.norm(draws[-1] - ideal) > 0


def test_noise_keeps_target_within_joint_range():
    env = ConfigurableReacher(bounds=0.27, config_noise=0.5)
    env.reset(seed=0)
    for _ in range(50):
        real = env.set_target((0.27, -0.27))
        assert np.all(np.abs(real) <= 0.27)
        env.reset()
        np.testing.assert_allclose(body_xy(env, "target"), real, atol=1e-15)


def test_target_persists_across_resets_and_arm_is_resampled():
    env = gym.make(DENSE_ID, target=(-0.12, 0.08))
    arms, targets = [], []
    obs, _ = env.reset(seed=5)
    for _ in range(3):
        for _ in range(50):
            obs, _, _, truncated, _ = env.step(env.action_space.sample())
        assert truncated
        obs, _ = env.reset()
        arms.append(obs[:4].copy())
        targets.append(body_xy(env, "target"))
    np.testing.assert_allclose(np.stack(targets), [[-0.12, 0.08]] * 3, atol=1e-15)
    assert not np.allclose(arms[0], arms[1]) and not np.allclose(arms[1], arms[2])


def test_new_target_takes_effect_at_next_reset_only():
    env = ConfigurableReacher(target=(0.1, 0.1))
    env.reset(seed=0)
    env.set_target((-0.1, 0.0))
    env.step(np.zeros(2))
    np.testing.assert_allclose(body_xy(env, "target"), [0.1, 0.1], atol=1e-12)
    env.reset()
    np.testing.assert_allclose(body_xy(env, "target"), [-0.1, 0.0], atol=1e-15)


def test_shift_target_moves_from_realized_target_and_clips():
    env = ConfigurableReacher(target=(0.2, 0.0))
    np.testing.assert_allclose(env.shift_target((0.03, -0.01)), [0.23, -0.01])
    np.testing.assert_allclose(env.shift_target((0.05, 0.0)), [0.25, -0.01])
    env.set_target(None)  # back to Reacher-v5's random target
    env.reset(seed=0)
    random_target = body_xy(env, "target")
    np.testing.assert_allclose(env.shift_target((0.01, 0.01)), random_target + 0.01)


def test_seed_determinism_with_noise():
    def run(seed):
        env = ConfigurableReacher(config_noise=0.01)
        env.reset(seed=seed)
        real = env.set_target((0.1, 0.1))
        obs, _ = env.reset()
        rng = np.random.default_rng(0)
        traj = [obs] + [env.step(rng.uniform(-1, 1, 2))[0] for _ in range(20)]
        return real, np.stack(traj)

    r1, t1 = run(7)
    r2, t2 = run(7)
    r3, t3 = run(8)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(t1, t2)
    assert not np.array_equal(r1, r3) and not np.array_equal(t1, t3)


def test_constructor_seed_realizes_noisy_target_reproducibly():
    def make(seed):
        return ConfigurableReacher(target=(0.1, 0.0), config_noise=0.01, seed=seed)

    e1, e2, e3 = make(0), make(0), make(1)
    np.testing.assert_array_equal(e1.target, e2.target)
    assert not np.array_equal(e1.target, e3.target)
    # A seeded reset re-seeds the noise on another stream: the next draw is new.
    e1.reset(seed=0)
    assert not np.array_equal(e1.set_target((0.1, 0.0)), e2.target)


# ---------------------------------------------------------------------------- rewards
def test_dense_reward_from_mujoco_state():
    wd, wc = 0.7, 0.3
    env = ConfigurableReacher(target=(0.05, 0.15), reward_dist_weight=wd,
                              reward_control_weight=wc)
    env.reset(seed=2)
    rng = np.random.default_rng(1)
    for _ in range(30):
        a = rng.uniform(-1, 1, 2)
        obs, r, _, _, info = env.step(a)
        vec = env.data.body("fingertip").xpos - env.data.body("target").xpos
        dist = np.linalg.norm(vec)
        assert r == pytest.approx(-wd * dist - wc * np.sum(a**2), abs=1e-12)
        assert info["distance"] == pytest.approx(dist, abs=1e-14)
        np.testing.assert_allclose(obs[8:10], vec[:2], atol=1e-15)


def test_sparse_reward_values_and_success():
    radius = 0.01
    env = ConfigurableReacher(sparse=True, success_radius=radius)
    env.reset(seed=4)
    fingertip = body_xy(env, "fingertip")
    # Put the target on the fingertip; the same seed gives the same arm state.
    env.set_target(fingertip)
    env.reset(seed=4)
    rewards, successes = [], []
    for a in [np.zeros(2)] * 3 + [np.ones(2)] * 20:
        _, r, _, _, info = env.step(a)
        dist = np.linalg.norm(env.data.body("fingertip").xpos - env.data.body("target").xpos)
        assert r in (-1.0, 0.0)
        assert info["is_success"] == (dist <= radius) == (r == 0.0)
        rewards.append(r)
        successes.append(info["is_success"])
    assert rewards[0] == 0.0 and -1.0 in rewards


# ------------------------------------------------------------------------ bad inputs
BAD = [(np.nan, 0.0), (0.0, np.inf), (0.1, 0.2, 0.3), 0.1, "ab", [[0.1, 0.2]], None]


@pytest.mark.parametrize("bad", BAD[:-1])
def test_bad_target_raises_and_leaves_env_unchanged(bad):
    env = ConfigurableReacher(target=(0.1, 0.1), config_noise=0.01)
    env.reset(seed=0)
    twin = ConfigurableReacher(target=(0.1, 0.1), config_noise=0.01)
    twin.reset(seed=0)
    before = env.target
    with pytest.raises(ValueError, match="target"):
        env.set_target(bad)
    with pytest.raises(ValueError, match="shift"):
        env.shift_target(bad)
    np.testing.assert_array_equal(env.target, before)
    # The noise stream did not advance: the next draw equals the twin's.
    np.testing.assert_array_equal(env.set_target((0.0, 0.1)), twin.set_target((0.0, 0.1)))


def test_bad_target_in_constructor_and_none_shift():
    with pytest.raises(ValueError, match=r"target: must be finite, got \[nan"):
        ConfigurableReacher(target=(float("nan"), 0.0))
    with pytest.raises(ValueError, match="shift"):
        ConfigurableReacher(target=(0.0, 0.0)).shift_target(None)


@pytest.mark.parametrize("kwargs, field", [
    ({"bounds": -1.0}, "bounds"), ({"bounds": 0.3}, "bounds"), ({"success_radius": 0.0},
                                                                "success_radius"),
    ({"config_noise": -0.1}, "config_noise"), ({"sparse": 1}, "sparse"),
    ({"reward_dist_weight": float("nan")}, "reward_dist_weight")])
def test_bad_constructor_arguments(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ConfigurableReacher(**kwargs)


@pytest.mark.parametrize("kwargs, msg", [
    ({"bounds": -1.0}, "ReacherConfig.bounds: must be > 0.0, got -1.0"),
    ({"num_envs": 0}, "ReacherConfig.num_envs: must be >= 1, got 0"),
    ({"max_episode_steps": 2.5}, "ReacherConfig.max_episode_steps"),
    ({"success_radius": float("inf")}, "ReacherConfig.success_radius: must be finite"),
    ({"sparse": "yes"}, "ReacherConfig.sparse")])
def test_reacher_config_validation(kwargs, msg):
    with pytest.raises(ValueError, match=msg.replace(".", r"\.").replace("(", r"\(")):
        ReacherConfig(**kwargs)


# ------------------------------------------------------------------------- heuristic
def test_heuristic_matches_seed_formula_on_real_observations():
    env = ConfigurableReacher(sparse=True, target=(0.1, 0.1))
    env.reset(seed=0)
    obs = np.stack([env.step(env.action_space.sample())[0] for _ in range(12)])
    obs[3, 8:10] = [0.003, -0.004]  # a state within the success radius
    o = torch.as_tensor(obs).reshape(3, 4, 10)
    h = sparse_reacher_heuristic(o)
    assert h.shape == (3, 4)
    d = np.linalg.norm(obs[:, 8:10], axis=-1)
    expected = np.where(d <= 0.01, 0.0, -1.0) - 100 * d
    np.testing.assert_allclose(h.reshape(-1).numpy(), expected, rtol=0, atol=1e-12)
    assert h.reshape(-1)[3] == pytest.approx(-0.5)
    hg = sparse_reacher_heuristic(o.float(), gamma=0.9)
    assert hg.dtype == torch.float32
    np.testing.assert_allclose(hg.reshape(-1).numpy(), np.maximum(expected, -10.0), atol=1e-5)


@pytest.mark.parametrize("obs, gamma, match", [
    (torch.zeros(4, 11), None, "obs"), (np.zeros((2, 10)), None, "obs"),
    (torch.zeros(10), 1.0, "gamma"), (torch.zeros(10), float("nan"), "gamma")])
def test_heuristic_bad_inputs(obs, gamma, match):
    with pytest.raises(ValueError, match=match):
        sparse_reacher_heuristic(obs, gamma=gamma)
