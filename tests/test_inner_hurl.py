"""HuRL: reshaping formula, lam schedules (the seed's formula), heuristics."""

import math

import pytest
import torch
from tensordict import TensorDict

from bilevel_torchrl.envs import sparse_reacher_heuristic
from bilevel_torchrl.inner import (
    HuRLConfig,
    MCHeuristic,
    discounted_returns,
    lam_schedule,
    make_distance_heuristic,
    reshape_batch,
    sac_for_reacher,
)
from bilevel_torchrl.inner.hurl import lam_at_frames


def _batch(gen):
    b = 7
    return TensorDict(
        {
            "observation": torch.randn(b, 10, generator=gen),
            "action": torch.rand(b, 2, generator=gen) * 2 - 1,
            "next": {
                "observation": torch.randn(b, 10, generator=gen),
                "reward": torch.randn(b, 1, generator=gen),
                "terminated": torch.tensor([[0], [1], [0], [0], [1], [0], [0]], dtype=torch.bool),
                "done": torch.ones(b, 1, dtype=torch.bool),
            },
        },
        batch_size=[b],
    )


def test_reshaped_reward_equals_formula_on_fixed_batch():
    gen = torch.Generator().manual_seed(0)
    batch = _batch(gen)
    raw = batch["next", "reward"].clone()

    def h(obs):  # any deterministic function of s'
        return obs[..., 0] * 2.0 - obs[..., 3]

    lam, gamma = 0.7, 0.95
    reshape_batch(batch, h, lam, gamma)
    for i in range(batch.shape[0]):
        s_next = batch["next", "observation"][i]
        term = bool(batch["next", "terminated"][i])
        expect = raw[i, 0].item() + (0.0 if term else (1 - lam) * gamma * h(s_next).item())
        assert batch["next", "reward"][i, 0].item() == pytest.approx(expect, rel=1e-6, abs=1e-6)


def test_lam_one_leaves_the_batch_untouched():
    gen = torch.Generator().manual_seed(1)
    batch = _batch(gen)
    before = batch.clone()
    calls = []

    def h(obs):
        calls.append(1)
        return torch.full(obs.shape[:-1], 1e6)

    reshape_batch(batch, h, 1.0, 0.99)
    assert torch.equal(batch["next", "reward"], before["next", "reward"])
    assert calls == []  # plain SAC does not pay for the heuristic


def _seed_tanh(n, lam0, alpha, big_n):
    # Seed 001, Appendix C.1, with arctanh so that lam_N = 1 at alpha = 1 (as the text states).
    return lam0 + (1 - lam0) * math.tanh((n - 1) / (alpha * big_n - 1) * math.atanh(0.99)) / 0.99


@pytest.mark.parametrize("alpha", [1.0, 2.0, 5.0])
def test_tanh_schedule_matches_the_seed_formula(alpha):
    lam0, big_n = 0.5, 40
    for n in range(1, big_n + 1):
        expect = min(1.0, _seed_tanh(n, lam0, alpha, big_n))
        got = lam_schedule(n, kind="tanh", lam0=lam0, alpha=alpha, num_iters=big_n)
        assert got == pytest.approx(expect, abs=1e-12)
    assert lam_schedule(big_n, kind="tanh", lam0=lam0, alpha=1.0, num_iters=big_n) == \
        pytest.approx(1.0, abs=1e-12)


def test_tanh_schedule_limits_of_alpha_and_printed_constant():
    # alpha = 1e5: lam stays ~lam0; alpha = 1e-5: lam = 1 after the first iteration.
    slow = [lam_schedule(n, kind="tanh", lam0=0.9, alpha=1e5, num_iters=100) for n in (1, 50, 100)]
    assert all(abs(v - 0.9) < 1e-3 for v in slow)
    fast = [lam_schedule(n, kind="tanh", lam0=0.9, alpha=1e-5, num_iters=100) for n in (1, 2, 100)]
    assert fast == [0.9, 1.0, 1.0]
    # The symbol as printed (arctan) stops short of 1 at n = N.
    v = lam_schedule(100, kind="tanh", lam0=0.0, alpha=1.0, num_iters=100, tanh_constant="arctan")
    assert v == pytest.approx(math.tanh(math.atan(0.99)) / 0.99, abs=1e-12)


def test_linear_exp_constant_schedules():
    big_n, alpha, lam0 = 21, 1.0, 0.6
    t_end = alpha * big_n - 1
    for n in (1, 5, 11, 21, 30):
        lin = lam_schedule(n, kind="linear", lam0=lam0, alpha=alpha, num_iters=big_n)
        assert lin == pytest.approx(lam0 + (1 - lam0) * min(1.0, (n - 1) / t_end))
        ex = lam_schedule(n, kind="exp", lam0=lam0, alpha=alpha, num_iters=big_n)
        assert ex == pytest.approx(1 - (1 - lam0) * 0.01 ** ((n - 1) / t_end))
        assert lam_schedule(n, kind="constant", lam0=lam0, alpha=alpha, num_iters=big_n) == lam0
    with pytest.raises(ValueError, match="n: must be >= 1, got 0"):
        lam_schedule(0, kind="tanh", lam0=0.5, alpha=1.0, num_iters=10)


def test_lam_at_frames_counts_iterations_of_iter_frames():
    cfg = HuRLConfig(enabled=True, schedule="linear", lam0=0.5, alpha=1.0, num_iters=11,
                     iter_frames=100)
    assert lam_at_frames(cfg, 0) == 0.5
    assert lam_at_frames(cfg, 99) == 0.5
    assert lam_at_frames(cfg, 500) == pytest.approx(0.75)  # n = 6 of 11
    assert lam_at_frames(cfg, 10_000) == 1.0
    assert lam_at_frames(HuRLConfig(enabled=False, lam0=0.1), 0) == 1.0


def test_distance_heuristic_is_the_seed_formula_and_the_envs_version():
    gen = torch.Generator().manual_seed(2)
    obs = torch.randn(64, 10, generator=gen) * 0.05
    obs[:5, 8:10] = 0.001  # some inside the success radius
    h = make_distance_heuristic(success_radius=0.01, scale=100.0)(obs)
    d = torch.sqrt(obs[:, 8] ** 2 + obs[:, 9] ** 2)
    r = torch.where(d <= 0.01, 0.0, -1.0)
    torch.testing.assert_close(h, r - 100 * d)
    torch.testing.assert_close(h, sparse_reacher_heuristic(obs, success_radius=0.01, scale=100.0))


def test_discounted_returns_match_a_direct_sum():
    gen = torch.Generator().manual_seed(3)
    r = torch.randn(2, 9, generator=gen)
    done = torch.zeros(2, 9, dtype=torch.bool)
    done[0, 3] = done[0, 8] = done[1, 8] = True
    g = discounted_returns(r, done, 0.9)
    for b in range(2):
        ends = [t for t in range(9) if done[b, t]]
        for t in range(9):
            end = min(e for e in ends if e >= t)
            expect = sum(0.9 ** (k - t) * r[b, k].item() for k in range(t, end + 1))
            assert g[b, t].item() == pytest.approx(expect, rel=1e-5, abs=1e-5)


def test_mc_regression_fits_returns():
    gen = torch.Generator().manual_seed(4)
    torch.manual_seed(4)
    obs = torch.randn(2048, 10, generator=gen)
    target = -obs[:, 8:10].norm(dim=-1) * 2 + obs[:, 0] - 3.0
    h = MCHeuristic(10, hidden=(64, 64))
    before = (h(obs) - target).pow(2).mean().item()
    losses = h.fit(obs, target, epochs=15, lr=1e-3, batch_size=128, generator=gen)
    after = (h(obs) - target).pow(2).mean().item()
    assert losses[-1] < 0.5 * losses[0]
    # Well below both the untrained error and the best constant predictor's (the variance).
    assert after < 0.05 * before and after < 0.25 * target.var().item()


def _offline_file(path, gamma, n=64):
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(n, 10, generator=gen)
    torch.save({"observation": obs, "action": torch.zeros(n, 2), "reward": -torch.ones(n),
                "done": torch.zeros(n, dtype=torch.bool), "mc_return": obs[:, 0],
                "gamma": torch.tensor(gamma)}, path)  # float32, as collect_offline.py stores it
    return str(path)


def test_mc_heuristic_checks_the_files_gamma_against_sac_gamma(tmp_path):
    from bilevel_torchrl.inner.hurl import fit_mc_heuristic

    path = _offline_file(tmp_path / "offline.pt", 0.9)
    cfg = HuRLConfig(enabled=True, heuristic="mc", mc_path=path, mc_epochs=1, mc_hidden=(8,))
    with pytest.raises(ValueError) as err:
        fit_mc_heuristic(cfg, 10, "cpu", gamma=0.99)
    msg = str(err.value)
    assert "hurl.mc_path" in msg and "gamma=0.9," in msg and "sac.gamma=0.99" in msg
    # The same discount (stored in float32) passes and fits.
    h = fit_mc_heuristic(cfg, 10, "cpu", gamma=0.9)
    assert h(torch.zeros(3, 10)).shape == (3,)
    # A file that does not say which discount its returns use is refused too.
    data = torch.load(path)
    del data["gamma"]
    torch.save(data, tmp_path / "nogamma.pt")
    cfg2 = HuRLConfig(enabled=True, heuristic="mc", mc_path=str(tmp_path / "nogamma.pt"))
    with pytest.raises(ValueError, match="does not record the gamma"):
        fit_mc_heuristic(cfg2, 10, "cpu", gamma=0.9)


def test_sac_learner_refuses_an_mc_file_of_another_gamma_before_training(tmp_path):
    from bilevel_torchrl.envs import ReacherConfig
    from bilevel_torchrl.inner import SACConfig

    path = _offline_file(tmp_path / "offline.pt", 0.9)
    hurl = HuRLConfig(enabled=True, heuristic="mc", mc_path=path, mc_epochs=1, mc_hidden=(8,))
    cfg = SACConfig(gamma=0.99, hurl=hurl, actor_hidden=(8,), critic_hidden=(8,))
    with pytest.raises(ValueError, match=r"gamma=0\.9, but sac\.gamma=0\.99"):
        sac_for_reacher(cfg, ReacherConfig(), target=[0.1, 0.1])
    # Disabled HuRL ignores mc_path: the learner builds (and fits nothing).
    off = SACConfig(gamma=0.99, hurl=HuRLConfig(enabled=False, heuristic="mc", mc_path=path),
                    actor_hidden=(8,), critic_hidden=(8,))
    learner = sac_for_reacher(off, ReacherConfig(), target=[0.1, 0.1])
    assert learner.frames == 0
    learner.close()
