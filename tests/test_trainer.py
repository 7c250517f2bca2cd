"""The nested trainer: its schedule, the cross-level reward, learning, baselines, resume."""

import pytest
import torch

from bilevel_torchrl.envs.standins import AnalyticLane, TabularLane
from bilevel_torchrl.lower import PerLane
from bilevel_torchrl.outer import (
    FixedConfigurator,
    GridOracle,
    PPOConfig,
    PPOConfigurator,
    RandomConfigurator,
    shift_grid,
)
from bilevel_torchrl.seeding import seed_everything
from bilevel_torchrl.tabular import upper_level_vi
from bilevel_torchrl.trainer import NestedTrainer, TrainerConfig
from bilevel_torchrl.upper import UpperConfig


# ------------------------------------------------------------------- fakes
class RecordingOracle:
    """A lane oracle that logs every call; J = 10 * x of each lane's target."""

    def __init__(self, log, lanes):
        self.log, self.num_lanes, self.targets = log, lanes, torch.zeros(lanes, 2)

    def configure(self, targets):
        self.log.append(("configure", targets.clone()))
        self.targets = targets.clone()
        return targets.clone()

    def train(self, frames):
        self.log.append(("train", frames))
        return {"loss": 1.0}

    def evaluate(self):
        self.log.append(("evaluate",))
        return 10 * self.targets[:, 0]

    def evaluate_at(self, targets):
        return 10 * targets[:, 0]


class RecordingConfigurator:
    learns = True

    def __init__(self, log, shift=(0.01, -0.02)):
        self.log, self.shift = log, torch.tensor(shift)

    def act(self, td, deterministic=False):
        self.log.append(("act", int(td["step"][0])))
        td["action"] = self.shift.expand(*td.batch_size, 2).clone()
        return td

    def update(self, batch):
        self.log.append(("update", tuple(batch.batch_size)))
        return {}

    def state_dict(self):
        return {}

    def load_state_dict(self, s):
        pass


def upper(**kw):
    base = dict(max_shift=0.05, horizon=3, lambda_cost=0.5, reset_mode="fixed",
                start_config=(-0.1, 0.1), phase_frames=7, features=("time",))
    base.update(kw)
    return UpperConfig(**base)


def tcfg(**kw):
    base = dict(outer_iterations=2, lanes=2, progress=False, oracle_every=0, seed=0)
    base.update(kw)
    return TrainerConfig(**base)


# ---------------------------------------------------------------- schedule
def test_schedule_order_with_recording_fakes():
    log = []
    tr = NestedTrainer(tcfg(), upper(), RecordingOracle(log, 2), RecordingConfigurator(log))
    tr.run()
    names = [e[0] for e in log]
    one_iteration = ["configure"] + ["act", "configure", "train", "evaluate"] * 3 + ["update"]
    assert names == one_iteration * 2
    # the reset configures the start target; each later configure gets target + shift
    assert torch.allclose(log[0][1], torch.tensor([[-0.1, 0.1]] * 2))
    assert torch.allclose(log[2][1], torch.tensor([[-0.09, 0.08]] * 2))
    assert [e[1] for e in log if e[0] == "train"] == [7] * 6
    assert [e[1] for e in log if e[0] == "act"] == [0, 1, 2, 0, 1, 2]
    assert [e[1] for e in log if e[0] == "update"] == [(2, 3), (2, 3)]
    assert tr.outer_steps == 6 and tr.inner_frames == 2 * 3 * 7 * 2


def test_reward_is_J_minus_cost_and_adversarial_flips_the_sign():
    for objective, sign in (("cooperative", 1.0), ("adversarial", -1.0)):
        log = []
        tr = NestedTrainer(tcfg(outer_iterations=1), upper(objective=objective),
                           RecordingOracle(log, 2), RecordingConfigurator(log))
        tr.run()
        b = tr.last_batch
        J = 10 * b["next", "target"][..., 0]
        cost = 0.5 * torch.tensor([0.01, -0.02]).norm()
        torch.testing.assert_close(b["next", "J"].squeeze(-1), J)
        torch.testing.assert_close(b["next", "reward"].squeeze(-1), sign * J - cost)
        assert b["next", "done"][:, -1].all() and not b["next", "done"][:, :-1].any()


def test_shifts_are_clipped_to_max_shift_and_targets_to_the_box():
    log = []
    tr = NestedTrainer(tcfg(outer_iterations=1), upper(start_config=(0.24, 0.0)),
                       RecordingOracle(log, 2), RecordingConfigurator(log, shift=(0.5, 0.0)))
    tr.run()
    b = tr.last_batch
    assert torch.allclose(b["next", "shift"][..., 0], torch.tensor(0.05))
    assert float(b["next", "target"][..., 0].max()) == pytest.approx(0.25)


# ------------------------------------------------------------ learning
def tabular_lanes(lanes, n=5):
    base = TabularLane.reacher_grid(n=n)
    J = base.returns - base.returns.min()  # worst configuration at 0, so ratios to W* mean something
    return PerLane([TabularLane(base.points, J) for _ in range(lanes)]), J


def test_grid_oracle_attains_exact_bilevel_vi_value():
    up = upper(max_shift=0.125, horizon=4, lambda_cost=0.3, start_config=(-0.25, -0.25),
               phase_frames=0)
    oracle, J = tabular_lanes(2)
    tr = NestedTrainer(tcfg(outer_iterations=1, configurator="grid_oracle", oracle_every=1,
                            oracle_shifts=3), up, oracle, None)
    assert isinstance(tr.configurator, GridOracle)
    stats = tr.run()[0]
    # Independent: K sweeps of upper VI from W = 0 give the K-step optimum.
    res = upper_level_vi(tr.oracle.next_index, J, 0.9, 4, cost=tr.oracle.cost,
                         W0=torch.zeros_like(J))
    start = int(tr.oracle.snap(torch.tensor([[-0.25, -0.25]]))[0])
    # J passes through float32 in the lane protocol
    assert stats["oracle_W_star"] == pytest.approx(float(res.values[start]), abs=1e-5)
    assert stats["episode_return"] == pytest.approx(float(res.values[start]), abs=1e-5)


def test_ppo_reaches_90_percent_of_bilevel_vi_on_the_tabular_oracle():
    L, K = 16, 5
    up = upper(max_shift=0.125, horizon=K, lambda_cost=0.5, start_config=(-0.25, -0.25),
               phase_frames=0)
    oracle, _ = tabular_lanes(L)
    ppo = PPOConfigurator(3, 0.125, PPOConfig(epochs=5, minibatch_size=40, lr=3e-3))
    tr = NestedTrainer(tcfg(outer_iterations=30, lanes=L, oracle_every=30), up, oracle, ppo)
    hist = tr.run()
    W_star = hist[0]["oracle_W_star"]
    greedy = tr.discounted_return(tr.collect(deterministic=True), 0.9).mean()
    fixed = NestedTrainer(tcfg(outer_iterations=1, lanes=L), up, tabular_lanes(L)[0],
                          FixedConfigurator()).run()[0]["episode_return"]
    assert W_star > fixed + 1.0  # the start is poor: moving pays
    assert float(greedy) >= 0.9 * W_star, (float(greedy), W_star)


def test_ppo_moves_the_target_toward_high_J_on_the_analytic_oracle():
    L = 8
    up = upper(max_shift=0.05, horizon=5, lambda_cost=0.1, start_config=(-0.2, 0.0), phase_frames=0)
    ppo = PPOConfigurator(3, 0.05, PPOConfig(epochs=5, minibatch_size=20, lr=3e-3))
    tr = NestedTrainer(tcfg(outer_iterations=20, lanes=L), up,
                       PerLane([AnalyticLane() for _ in range(L)]), ppo)
    hist = tr.run()
    # J = -||(0.21, 0) - target||: the high-J region is to the right.
    assert hist[-1]["target_x_final"] > hist[0]["target_x_final"] + 0.03
    assert hist[-1]["J_final"] > hist[0]["J_final"] + 0.03


def test_random_and_fixed_baselines():
    log = []
    tr = NestedTrainer(tcfg(outer_iterations=1), upper(), RecordingOracle(log, 2),
                       RandomConfigurator(0.05, seed=3))
    tr.run()
    s = tr.last_batch["next", "shift"]
    assert float(s.abs().max()) <= 0.05 and float(s.std()) > 0
    tr = NestedTrainer(tcfg(outer_iterations=1), upper(), RecordingOracle([], 2),
                       FixedConfigurator())
    tr.run()
    assert torch.equal(tr.last_batch["next", "target"],
                       torch.tensor([-0.1, 0.1]).expand(2, 3, 2))


def test_shift_grid():
    g = shift_grid(0.1, 3)
    assert g.shape == (9, 2) and torch.allclose(g[4], torch.zeros(2, dtype=torch.float64))
    assert float(g.abs().max()) == pytest.approx(0.1)


# ------------------------------------------------------------ checkpoints
def make_ppo_trainer(run_dir, iterations):
    seed_everything(5)  # before anything is built, as factory.make_trainer does
    L = 4
    up = upper(max_shift=0.05, horizon=3, lambda_cost=0.1, phase_frames=0, reset_mode="uniform")
    ppo = PPOConfigurator(3, 0.05, PPOConfig(epochs=2, minibatch_size=6))
    return NestedTrainer(tcfg(outer_iterations=iterations, lanes=L, seed=5, oracle_every=2), up,
                         PerLane([AnalyticLane() for _ in range(L)]), ppo, run_dir=str(run_dir))


def test_resume_gives_the_same_numbers_as_an_uninterrupted_run(tmp_path):
    full = make_ppo_trainer(tmp_path / "full", 4)
    h_full = full.run()
    part = make_ppo_trainer(tmp_path / "part", 2)
    part.run()
    resumed = make_ppo_trainer(tmp_path / "other", 4)
    used = resumed.resume(str(tmp_path / "part"))
    assert used.endswith("ckpt_00000002.pt")
    h_res = resumed.run()
    assert len(h_res) == 4
    for a, b in zip(h_full, h_res, strict=True):
        assert a["episode_return"] == b["episode_return"]
        assert a["J_mean"] == b["J_mean"]
    for p, q in zip(full.configurator.policy.parameters(),
                    resumed.configurator.policy.parameters(), strict=True):
        assert torch.equal(p, q)


def test_checkpoints_and_tensorboard_events_are_written(tmp_path):
    tr = make_ppo_trainer(tmp_path, 3)
    tr.run()
    ckpts = sorted((tmp_path / "checkpoints").glob("ckpt_*.pt"))
    assert [c.name for c in ckpts] == ["ckpt_00000001.pt", "ckpt_00000002.pt", "ckpt_00000003.pt"]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    outer = EventAccumulator(str(tmp_path / "tb" / "outer"))
    outer.Reload()
    tags = outer.Tags()["scalars"]
    assert "outer/episode_return" in tags and "outer/ppo/loss_objective" in tags
    assert [e.step for e in outer.Scalars("outer/episode_return")] == [3, 6, 9]


class ChunkedOracle(RecordingOracle):
    """Trains in chunks of 10 frames, checking should_stop after each (like SACLanes)."""

    def __init__(self, log, lanes, stop_at=None):
        super().__init__(log, lanes)
        self.stop_at, self.trainer, self.chunks = stop_at, None, 0

    def train(self, frames, should_stop=None):
        ran = 0
        while ran < frames:
            ran += 10
            self.chunks += 1
            if self.chunks == self.stop_at:
                self.trainer.request_stop()  # as the SIGINT handler does
            if should_stop is not None and should_stop():
                break
        self.log.append(("train", frames, ran))
        return {"lane_frames": ran}


def test_a_stop_request_inside_an_inner_phase_checkpoints_and_resume_finishes_it(tmp_path):
    N, K, total = 50, 3, 3
    up = upper(horizon=K, phase_frames=N)
    log = []
    oracle = ChunkedOracle(log, 2, stop_at=5 * K + 5 + 2)  # iteration 2, step 1, 2nd chunk
    tr = NestedTrainer(tcfg(outer_iterations=total), up, oracle, RecordingConfigurator(log),
                       run_dir=str(tmp_path))
    oracle.trainer = tr
    tr.run()
    names = sorted(p.name for p in (tmp_path / "checkpoints").glob("*.pt"))
    assert names == ["ckpt_00000001.pt", "ckpt_00000001p.pt"]
    from bilevel_torchrl.checkpoint import load_latest

    st, path, _ = load_latest(str(tmp_path))
    assert path.endswith("ckpt_00000001p.pt") and st["iteration"] == 1
    assert st["partial"]["k"] == 1 and st["partial"]["frames_done"] == 20
    assert len(st["partial"]["steps"]) == 1
    # resume: the cut phase runs its remaining 30 frames, then the run goes on
    log2 = []
    tr2 = NestedTrainer(tcfg(outer_iterations=total), up, ChunkedOracle(log2, 2),
                        RecordingConfigurator(log2), run_dir=str(tmp_path))
    tr2.resume(str(tmp_path))
    tr2.run()
    trains = [e for e in log2 if e[0] == "train"]
    assert trains[0] == ("train", 30, 30)
    assert [e[0] for e in log2[:2]] == ["train", "evaluate"]  # no new proposal for that step
    assert tr2.iteration == total and tr2.outer_steps == total * K
    assert tr2.inner_frames == total * K * N * 2
    assert len(tr2.history) == total


def test_the_log_std_schedule_caps_the_exploration_noise_and_resumes():
    """ppo.final_log_std: the cap moves linearly from init_log_std to final_log_std over
    anneal_updates, the sampled shifts' spread follows it, and a checkpoint keeps it."""
    torch.manual_seed(0)  # the test's own draws, whatever ran before it in this process
    L = 8
    up = upper(max_shift=0.05, horizon=2, lambda_cost=0.1, start_config=(-0.2, 0.0), phase_frames=0)
    cfg = PPOConfig(epochs=1, minibatch_size=16, init_log_std=-1.0, final_log_std=-3.0,
                    anneal_updates=4)
    ppo = PPOConfigurator(3, 0.05, cfg)
    tr = NestedTrainer(tcfg(outer_iterations=6, lanes=L), up,
                       PerLane([AnalyticLane() for _ in range(L)]), ppo)
    caps = []
    for _ in range(6):
        tr.run_iteration()
        caps.append(float(ppo._loc_scale.log_std_cap))
    assert caps == pytest.approx([-1.5, -2.0, -2.5, -3.0, -3.0, -3.0])
    assert ppo.updates == 6
    obs = torch.zeros(4000, 3)
    from tensordict import TensorDict

    td = ppo.act(TensorDict({"observation": obs}, batch_size=[4000]))
    with torch.no_grad():
        _, scale = ppo._loc_scale(obs[:1])
    assert float(scale.log().max()) <= -3.0 + 1e-6
    again = PPOConfigurator(3, 0.05, cfg)
    again.load_state_dict(ppo.state_dict())
    assert float(again._loc_scale.log_std_cap) == -3.0
    # per dimension (the two means differ): tanh-squashed, about max_shift * exp(-3)
    assert float(td["action"].std(0).max()) < 0.05 * 0.1
    with pytest.raises(ValueError, match="ppo.anneal_updates"):
        PPOConfig(final_log_std=-2.0)
    with pytest.raises(ValueError, match="ppo.final_log_std"):
        PPOConfig(init_log_std=-1.0, final_log_std=0.0, anneal_updates=3)


def test_the_grid_action_samples_the_oracle_path_where_the_gaussian_pays_for_its_spread():
    """ppo.action=grid: a categorical over {-max_shift, 0, max_shift}^2, the oracle's lattice.
    On the tabular oracle its sampled episodes settle on W* (the policy becomes
    deterministic), while the TanhNormal's sampled episodes stay below it."""
    L, K = 16, 5
    up = upper(max_shift=0.125, horizon=K, lambda_cost=0.5, start_config=(-0.25, -0.25),
               phase_frames=0)
    sampled = {}
    for action in ("grid", "continuous"):
        seed_everything(0)
        ppo = PPOConfigurator(3, 0.125, PPOConfig(epochs=5, minibatch_size=40, lr=3e-3,
                                                  init_log_std=-1.0, action=action))
        tr = NestedTrainer(tcfg(outer_iterations=30, lanes=L, oracle_every=30), up,
                           tabular_lanes(L)[0], ppo)
        hist = tr.run()
        W_star = hist[0]["oracle_W_star"]
        sampled[action] = [h["episode_return"] for h in hist[-5:]]
        if action == "grid":  # every sampled shift is a grid move
            batch = tr.collect()
            moves = batch["action"] / 0.125
            assert torch.equal(moves, moves.round()) and float(moves.abs().max()) <= 1
            assert torch.equal(batch["action"], ppo.policy[1].module.shifts[batch["move"]])
            state = ppo.state_dict()
            assert not any(k.endswith("shifts") for k in state["policy"])  # rebuilt, not kept
            state["policy"]["module.1.module.shifts"] = torch.zeros(9, 2)  # the first version kept it
            again = PPOConfigurator(3, 0.125, ppo.cfg)
            again.load_state_dict(state)
            assert torch.equal(again.policy[1].module.shifts, ppo.policy[1].module.shifts)
            td = again.act(batch[:, 0].exclude("action", "move"), deterministic=True)
            assert torch.equal(td["move"], ppo.act(batch[:, 0].exclude("action", "move"),
                                                   deterministic=True)["move"])
    assert W_star > 1.0  # staying put (W_fixed = 0 here) is far from the best path
    assert min(sampled["grid"]) == pytest.approx(W_star, abs=1e-3)
    assert max(sampled["continuous"]) < W_star - 0.01
    with pytest.raises(ValueError, match="ppo.action"):
        PPOConfig(action="discrete")
    for bad, field in (({"state_std": True}, "ppo.state_std"),
                       ({"final_log_std": -2.0, "anneal_updates": 3}, "ppo.final_log_std")):
        with pytest.raises(ValueError, match=field):  # the Gaussian head's fields
            PPOConfig(action="grid", **bad)
    with pytest.raises(ValueError, match="ppo.grid_stay_prob"):
        PPOConfig(action="continuous", grid_stay_prob=0.5)
    with pytest.raises(ValueError, match="d <= 4"):
        PPOConfigurator(3, 0.1, PPOConfig(action="grid"), act_dim=5)


def test_the_state_std_head_starts_at_init_log_std_and_depends_on_the_state():
    from tensordict import TensorDict

    seed_everything(0)
    ppo = PPOConfigurator(3, 0.05, PPOConfig(epochs=5, minibatch_size=8, lr=1e-2,
                                             init_log_std=-1.0, state_std=True))
    obs = torch.randn(6, 3)
    _, scale = ppo._loc_scale(obs)
    assert torch.allclose(scale.log(), torch.full((6, 2), -1.0))
    b = ppo.act(TensorDict({"observation": torch.randn(4, 2, 3)}, [4, 2]))
    b["next"] = TensorDict({"observation": torch.randn(4, 2, 3), "reward": torch.randn(4, 2, 1),
                            "done": torch.ones(4, 2, 1, dtype=torch.bool),
                            "terminated": torch.ones(4, 2, 1, dtype=torch.bool)}, [4, 2])
    ppo.update(b)
    _, scale = ppo._loc_scale(obs)
    assert float(scale.detach().log().std()) > 1e-4  # no longer one value for every state


def test_the_grid_head_can_start_at_staying_put():
    """ppo.grid_stay_prob: the initial policy stays put (move 0) with that probability in
    every state, the 8 other moves sharing the rest."""
    from tensordict import TensorDict

    seed_everything(0)
    ppo = PPOConfigurator(3, 0.05, PPOConfig(action="grid", grid_stay_prob=0.6))
    td = ppo.act(TensorDict({"observation": torch.randn(4000, 3)}, [4000]))
    probs = td["logits"].softmax(-1)
    expect = torch.full((9,), 0.05)
    expect[4] = 0.6
    assert torch.allclose(probs, expect.expand(4000, 9), atol=5e-3)
    assert abs(float((td["action"].abs().sum(-1) == 0).float().mean()) - 0.6) < 0.03
    with pytest.raises(ValueError, match="ppo.grid_stay_prob"):
        PPOConfig(action="grid", grid_stay_prob=1.0)
