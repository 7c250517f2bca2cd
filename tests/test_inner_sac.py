"""The SAC learner: losses, the two update paths, checkpoints, seeding, configure."""

import copy

import pytest
import torch

from bilevel_torchrl.envs import ReacherConfig, get_targets
from bilevel_torchrl.inner import FusedBackend, HuRLConfig, SACConfig, behavior_clone, sac_for_reacher
from bilevel_torchrl.inner.bc import squashed_mean

SMALL = dict(
    actor_hidden=(32, 32),
    critic_hidden=(32, 32),
    batch_size=64,
    init_random_frames=100,
    frames_per_batch=50,
    eval_episodes=4,
    num_threads=1,
)


def _learner(backend="fused", target=(0.1, 0.1), **kw):
    cfg = SACConfig(backend=backend, **{**SMALL, **kw})
    return sac_for_reacher(cfg, ReacherConfig(), target=list(target))


@pytest.fixture(scope="module")
def warm():
    """A torchrl-backend learner after a few updates (non-trivial weights and alpha)."""
    L = _learner("torchrl")
    L.train(200)
    yield L
    L.close()


def _grads(params):
    return [None if p.grad is None else p.grad.clone() for p in params]


@pytest.mark.parametrize("backend", ["torchrl", "fused"])
def test_each_loss_component_backpropagates_to_its_own_parameters(backend):
    L = _learner(backend)
    L.train(100)
    batch = L.buffer.sample(batch_size=L.cfg.batch_size)
    be = L.backend
    actor_params = list(L.actor_net.parameters())
    if backend == "torchrl":
        critic_params = list(be.loss.qvalue_network_params.values(True, True))
    else:
        critic_params = be.critic.flat_params()
    for name, owner, others in (
        ("loss_qvalue", critic_params, actor_params + [be.log_alpha]),
        ("loss_actor", actor_params, critic_params + [be.log_alpha]),
        ("loss_alpha", [be.log_alpha], actor_params + critic_params),
    ):
        for p in actor_params + critic_params + [be.log_alpha]:
            p.grad = None
        torch.manual_seed(0)
        out = be.losses(batch.clone())
        out[name].backward()
        own = _grads(owner)
        assert all(g is not None and torch.isfinite(g).all() for g in own), name
        assert sum(float(g.abs().sum()) for g in own) > 0, name
        # No leakage: the actor loss must not train the critics, and so on.
        for g in _grads(others):
            assert g is None or float(g.abs().sum()) == 0.0, name
    L.close()


def test_fused_path_equals_sacloss_on_a_fixed_batch(warm):
    L = warm
    batch = L.buffer.sample(batch_size=L.cfg.batch_size)
    ref = L.backend
    fused = FusedBackend(L.cfg, copy.deepcopy(L.actor_net), L.obs_dim, L.act_dim,
                         L.action_spec[0], L.device)
    fused.critic.load_from_stacked(ref.loss.qvalue_network_params)
    fused.critic_target.load_from_stacked(ref.loss.target_qvalue_network_params)
    with torch.no_grad():
        fused.log_alpha.copy_(ref.loss.log_alpha)
    fused.set_gamma(0.93)
    ref.set_gamma(0.93)

    torch.manual_seed(123)
    out_r = ref.losses(batch.clone())
    torch.manual_seed(123)
    out_f = fused.losses(batch.clone())
    for k in ("loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy"):
        torch.testing.assert_close(out_f[k], out_r[k], rtol=1e-5, atol=1e-6, msg=k)
    # Gradients: the sum of the three losses, as both updates use.
    sum_r = out_r["loss_qvalue"] + out_r["loss_actor"] + out_r["loss_alpha"]
    sum_f = out_f["loss_qvalue"] + out_f["loss_actor"] + out_f["loss_alpha"]
    params_r = list(L.actor_net.parameters())
    critic_r = ref.loss.qvalue_network_params
    g_r = torch.autograd.grad(sum_r, params_r + list(critic_r.values(True, True))
                              + [ref.loss.log_alpha])
    g_f = torch.autograd.grad(sum_f, list(fused.actor_net.parameters())
                              + fused.critic.flat_params() + [fused.log_alpha])
    n_actor = len(params_r)
    for a, b in zip(g_r[:n_actor], g_f[:n_actor], strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)
    # Critic grads: map the stacked TorchRL layout onto the batched one.
    check = BatchedFromStacked(fused, critic_r, g_r[n_actor:-1])
    for a, b in zip(check.weights_and_biases(), g_f[n_actor:-1], strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(g_f[-1], g_r[-1], rtol=1e-5, atol=1e-6)


class BatchedFromStacked:
    """Rearrange gradients of the stacked TorchRL critic params into BatchedQ order."""

    def __init__(self, fused, stacked, grads):
        keys = list(stacked.keys(True, True))
        by_key = dict(zip(keys, grads, strict=True))
        layers = sorted({int(k[-2]) for k in keys})
        self.ws = [by_key[("module", str(i), "weight")] for i in layers]
        self.bs = [by_key[("module", str(i), "bias")].unsqueeze(1) for i in layers]

    def weights_and_biases(self):
        return self.ws + self.bs


@pytest.mark.parametrize("backend", ["fused", "torchrl"])
def test_save_load_gives_identical_actions_and_next_update(tmp_path, backend):
    A = _learner(backend)
    A.train(150)
    path = tmp_path / "ckpt.pt"
    A.save(str(path), include_buffer=True)
    obs = torch.randn(16, A.obs_dim, generator=torch.Generator().manual_seed(9))
    act_a = A.act(obs)
    out_a = A.update()
    sto_a = A.act(obs, deterministic=False)

    B = _learner(backend, seed=77, target=(-0.1, 0.0))  # different seed and target on purpose
    B.load(str(path))
    assert (B.frames, B.updates, len(B.buffer)) == (150, 100, 150)
    torch.testing.assert_close(get_targets(B.env), torch.tensor([[0.1, 0.1]]))
    assert torch.equal(B.act(obs), act_a)
    out_b = B.update()
    for k in out_a:
        assert torch.equal(out_a[k], out_b[k]), k
    assert torch.equal(B.act(obs, deterministic=False), sto_a)
    for pa, pb in zip(A.actor_net.parameters(), B.actor_net.parameters(), strict=True):
        assert torch.equal(pa, pb)
    A.close()
    B.close()


def test_checkpoint_without_buffer_is_smaller_and_resumes_counters(tmp_path):
    A = _learner()
    A.train(100)
    A.save(str(tmp_path / "a.pt"))
    A.save(str(tmp_path / "b.pt"), include_buffer=True)
    assert (tmp_path / "a.pt").stat().st_size < (tmp_path / "b.pt").stat().st_size
    assert not any(p.name.startswith(".tmp") for p in tmp_path.iterdir())
    B = _learner()
    B.load(str(tmp_path / "a.pt"))
    assert B.frames == 100 and len(B.buffer) == 0
    with pytest.raises(ValueError, match="backend_name"):
        _learner("torchrl").load(str(tmp_path / "a.pt"))
    A.close()
    B.close()


@pytest.mark.parametrize("backend", ["fused", "torchrl"])
def test_two_runs_with_one_seed_are_identical(backend):
    res = []
    for _ in range(2):
        L = _learner(backend, seed=5)
        m = L.train(150)
        e = L.evaluate(4)
        res.append((m, e, [p.detach().clone() for p in L.actor_net.parameters()]))
        L.close()
    (m1, e1, p1), (m2, e2, p2) = res
    for k in ("loss_qvalue", "loss_actor", "loss_alpha", "entropy"):
        assert m1[k] == m2[k], k
    assert e1 == e2
    assert all(torch.equal(a, b) for a, b in zip(p1, p2, strict=True))
    L = _learner(backend, seed=6)
    m3 = L.train(150)
    assert m3["loss_qvalue"] != m1["loss_qvalue"]
    L.close()


def test_configure_moves_targets_in_place_and_keeps_buffer_and_weights():
    L = _learner(target=(0.1, 0.1))
    L.train(100)
    env_before, buf_before = L.env, len(L.buffer)
    w_before = [p.detach().clone() for p in L.actor_net.parameters()]
    realized = L.configure([-0.05, 0.12])
    assert L.env is env_before and len(L.buffer) == buf_before
    assert all(torch.equal(a, b) for a, b in zip(w_before, L.actor_net.parameters(), strict=True))
    torch.testing.assert_close(realized, torch.tensor([[-0.05, 0.12]]))
    torch.testing.assert_close(get_targets(L.eval_env), torch.tensor([[-0.05, 0.12]] * 4))
    L.train(50)
    # The frames after configure carry the new target (obs[4:6] is the target position).
    new = L.buffer[buf_before:buf_before + 50]["observation"][:, 4:6]
    torch.testing.assert_close(new, torch.tensor([[-0.05, 0.12]]).expand(50, 2))
    with pytest.raises(ValueError, match="target: must be finite"):
        L.configure([float("nan"), 0.0])
    L.close()


def test_hurl_lam_one_is_plain_sac_and_lam_below_one_is_not():
    outs = {}
    for name, hurl in (
        ("plain", HuRLConfig()),
        ("lam1", HuRLConfig(enabled=True, lam0=1.0, heuristic="distance")),
        ("lam05", HuRLConfig(enabled=True, lam0=0.5, heuristic="distance")),
    ):
        L = _learner(seed=3, hurl=hurl)
        outs[name] = L.train(150)
        L.close()
    for k in ("loss_qvalue", "loss_actor", "loss_alpha"):
        assert outs["lam1"][k] == outs["plain"][k], k
    assert outs["lam05"]["loss_qvalue"] != outs["plain"]["loss_qvalue"]
    assert outs["lam05"]["lam"] == 0.5


def test_sampled_batch_is_reshaped_and_discount_set_while_buffer_keeps_raw_rewards():
    hurl = HuRLConfig(enabled=True, lam0=0.6, heuristic="distance", distance_scale=10.0)
    L = _learner(hurl=hurl, gamma=0.9)
    L.train(100)
    raw = L.buffer[:]["next", "reward"].clone()
    torch.manual_seed(0)
    batch = L.sample_batch()
    torch.manual_seed(0)
    idx_batch = L.buffer.sample(batch_size=L.cfg.batch_size)  # same indices: same RNG state
    d = idx_batch["next", "observation"][:, 8:10].norm(dim=-1, keepdim=True)
    h = -(d > 0.01).float() - 10.0 * d
    expect = idx_batch["next", "reward"] + 0.4 * 0.9 * h
    torch.testing.assert_close(batch["next", "reward"], expect)
    assert torch.equal(L.buffer[:]["next", "reward"], raw)
    assert L.backend.gamma.item() == pytest.approx(0.6 * 0.9)
    L.close()


def test_prev_critic_heuristic_is_the_value_before_configure():
    hurl = HuRLConfig(enabled=True, lam0=0.8, heuristic="prev_critic")
    L = _learner(hurl=hurl)
    obs = torch.randn(8, L.obs_dim, generator=torch.Generator().manual_seed(1))
    L.configure([0.0, 0.1])  # no update yet: nothing worth remembering
    assert torch.equal(L.heuristic(obs), torch.zeros(8))
    L.train(150)
    v_first = L.value(obs)
    L.configure([0.1, 0.0])
    torch.testing.assert_close(L.heuristic(obs), v_first)
    L.train(100)  # training moves the live critic, not the snapshot
    torch.testing.assert_close(L.heuristic(obs), v_first)
    v_second = L.value(obs)
    assert not torch.allclose(v_second, v_first)
    L.configure([0.05, 0.05])
    torch.testing.assert_close(L.heuristic(obs), v_second)
    # V_prev(s) = min_i Q_i(s, mean action), computed here from the backend directly.
    a = L.act(obs)
    q = L.backend.critic_value(obs, a)
    torch.testing.assert_close(L.heuristic(obs), torch.minimum(q[0], q[1]))
    L.close()


def test_evaluate_returns_mean_of_deterministic_episodes():
    L = _learner()
    L.train(100)
    L.eval_env.set_seed(123)
    e = L.evaluate(4)
    assert e["episodes"] == 4
    # Independent computation: roll the eval env from the same seed with the mean action.
    env = L.eval_env
    env.set_seed(123)
    td = env.reset()
    total = torch.zeros(4)
    for _ in range(L.max_episode_steps):
        td["action"] = L.act(td["observation"])
        td = env.step(td)
        total += td["next", "reward"].squeeze(-1)
        last_obs = td["next", "observation"]
        td = td["next"]
    assert e["return"] == pytest.approx(total.mean().item(), abs=1e-4)
    final_ok = (last_obs[:, 8:10].norm(dim=-1) <= L.success_radius).float().mean().item()
    assert e["success_rate"] == pytest.approx(final_ok)
    with pytest.raises(ValueError, match="episodes: must be an int >= 1, got 0"):
        L.evaluate(0)
    L.close()


def test_behavior_cloning_fits_the_data_actions():
    L = _learner()
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(1024, L.obs_dim, generator=gen)
    act = torch.tanh(obs[:, :2] - 0.5 * obs[:, 2:4])
    low, high = L.action_spec.space.low[0], L.action_spec.space.high[0]
    err0 = (squashed_mean(L.actor_net, obs, low, high) - act).pow(2).sum(-1).mean().item()
    losses = behavior_clone(L.actor_net, obs, act, low, high, epochs=20, lr=3e-3,
                            batch_size=128, generator=gen)
    err1 = (squashed_mean(L.actor_net, obs, low, high) - act).pow(2).sum(-1).mean().item()
    assert losses[-1] < losses[0] and err1 < 0.1 * err0
    assert torch.allclose(L.act(obs), squashed_mean(L.actor_net, obs, low, high), atol=1e-6)
    L.close()
