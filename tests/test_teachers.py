"""The teachers' rules on their own (outer.teachers): PLR's replay distribution against its
formula on a hand-made buffer, staleness, the buffer's insertion, ACCEL's edits, DR's draws,
the scores against a direct computation, and clear config errors."""

import math

import pytest
import torch
from tensordict import TensorDict

from bilevel_torchrl._structured import ConfigError
from bilevel_torchrl.box import ConfigBox
from bilevel_torchrl.config import compose, load_config
from bilevel_torchrl.lower import SACLanes
from bilevel_torchrl.outer import ACCEL, PLR, DomainRandomization, LevelBuffer, TeacherConfig, make_teacher
from bilevel_torchrl.outer.teachers import configuration_score

BOX = ConfigBox.symmetric(0.25, 0.05)


def hand_made_buffer():
    b = LevelBuffer(4, 2)
    b.configs[:] = torch.tensor([[0.1, 0.1], [-0.1, 0.2], [0.0, 0.0], [0.2, -0.2]])
    b.scores[:] = torch.tensor([3.0, 1.0, 2.0, 0.5])
    b.last_placed[:] = torch.tensor([0, 5, 2, 9])
    b.size, b.clock = 4, 10
    return b


def test_replay_distribution_is_the_formula_on_a_hand_made_buffer():
    b, beta, rho = hand_made_buffer(), 0.5, 0.3
    # ranks 1, 3, 2, 4 (highest score first); h = 1/rank; P_S ~ h^(1/beta)
    h = [1.0, 1 / 3, 1 / 2, 1 / 4]
    w = [x ** (1 / beta) for x in h]
    P_S = [x / sum(w) for x in w]
    stale = [10 - 0, 10 - 5, 10 - 2, 10 - 9]
    P_C = [c / sum(stale) for c in stale]
    expect = [(1 - rho) * s + rho * c for s, c in zip(P_S, P_C, strict=True)]
    got = b.replay_distribution(beta, rho)
    assert got.tolist() == pytest.approx(expect, rel=1e-12)
    assert float(got.sum()) == pytest.approx(1.0)
    # beta -> small puts all of P_S on the best entry; rho = 1 is staleness alone
    assert b.score_distribution(0.01).tolist() == pytest.approx([1, 0, 0, 0], abs=1e-12)
    assert b.replay_distribution(beta, 1.0).tolist() == pytest.approx(P_C)


def test_tied_scores_share_the_mean_of_their_ranks():
    b = LevelBuffer(4, 1)
    b.scores[:] = torch.tensor([1.0, 2.0, 1.0, 0.0])
    b.size = 4
    rank = [2.5, 1.0, 2.5, 4.0]  # the two 1.0s share ranks 2 and 3
    w = [r ** -2.0 for r in rank]  # beta = 0.5
    assert b.score_distribution(0.5).tolist() == pytest.approx([x / sum(w) for x in w])
    b.scores[:] = 0.0  # a buffer of equal scores: uniform, not its first entry
    assert b.score_distribution(0.1).tolist() == pytest.approx([0.25] * 4)


def test_replays_are_drawn_from_the_replay_distribution():
    b, gen = hand_made_buffer(), torch.Generator().manual_seed(0)
    P = b.replay_distribution(1.0, 0.2)
    idx = b.sample(40000, 1.0, 0.2, gen)
    freq = torch.bincount(idx, minlength=4).double() / 40000
    assert freq.tolist() == pytest.approx(P.tolist(), abs=0.01)


def test_staleness_counts_placements_since_an_entry_was_last_placed():
    cfg = TeacherConfig(capacity=4, replay_prob=1.0, min_fill=1.0, staleness_coef=1.0)
    plr = PLR(BOX, lanes=2, cfg=cfg, seed=0)
    plr.buffer = hand_made_buffer()
    configs, train = plr.propose(None)
    assert train and plr.proposal["kind"] == "replay"
    idx = plr.proposal["index"]
    assert plr.buffer.clock == 12  # two lanes placed
    assert torch.equal(configs.double(), plr.buffer.configs[idx])
    assert (plr.buffer.last_placed[idx] == 12).all()
    stale = 12 - plr.buffer.last_placed
    untouched = [i for i in range(4) if i not in idx.tolist()]
    assert stale[untouched].tolist() == [12 - x for x in torch.tensor([0, 5, 2, 9])[untouched].tolist()]
    # their new scores, and the best return seen, after the phase
    plr.observe({"positive_value_loss": torch.tensor([7.0, 9.0]),
                 "return_max": torch.tensor([-1.0, -2.0])})
    if idx[0] == idx[1]:
        assert float(plr.buffer.scores[idx[0]]) == 8.0
    else:
        assert plr.buffer.scores[idx].tolist() == [7.0, 9.0]


def test_the_buffer_keeps_the_highest_scores():
    b = LevelBuffer(2, 1)
    assert b.insert(torch.tensor([[0.1], [0.2]]), torch.tensor([1.0, 2.0]), torch.zeros(2)) == 2
    assert b.insert(torch.tensor([[0.3]]), torch.tensor([0.5]), torch.zeros(1)) == 0  # lower
    assert b.insert(torch.tensor([[0.4]]), torch.tensor([1.5]), torch.zeros(1)) == 1  # replaces 1.0
    assert sorted(b.scores.tolist()) == [1.5, 2.0]
    assert sorted(b.configs[:, 0].tolist()) == pytest.approx([0.2, 0.4])


def test_plr_draws_new_configurations_until_the_buffer_is_filled_then_replays():
    cfg = TeacherConfig(capacity=4, replay_prob=1.0, min_fill=1.0)
    plr = PLR(BOX, lanes=2, cfg=cfg, seed=0)
    kinds = []
    for _ in range(4):
        configs, train = plr.propose(None)
        kinds.append(plr.proposal["kind"])
        assert train  # plain PLR trains on new configurations too
        plr.observe({"positive_value_loss": torch.rand(2)})
    assert kinds == ["new", "new", "replay", "replay"]
    robust = PLR(BOX, lanes=2, cfg=cfg, seed=0, robust=True)
    assert robust.propose(None)[1] is False  # robust PLR: a new configuration is only scored


def test_accel_edits_stay_in_the_box_and_within_the_edit_shift():
    box = ConfigBox([1.5, 0.3], [7.5, 2.0], [1.0, 0.34])
    cfg = TeacherConfig(capacity=8, replay_prob=1.0, min_fill=0.5, edit_shift=[0.5, 0.1])
    accel = ACCEL(box, lanes=4, cfg=cfg, seed=1)
    parents = torch.tensor([[1.5, 0.3], [7.5, 2.0], [4.0, 1.0], [1.6, 1.95]]).repeat(250, 1)
    edits = accel.edit(parents)
    assert (edits >= torch.tensor([1.5, 0.3]) - 1e-6).all() and \
        (edits <= torch.tensor([7.5, 2.0]) + 1e-6).all()
    d = (edits - parents).abs()
    assert (d[:, 0] <= 0.5 + 1e-6).all() and (d[:, 1] <= 0.1 + 1e-6).all()
    assert d[:, 0].max() > 0.4  # the edits span the shift, not a point
    # after a replay its edits are evaluated first, with no learner update, and enter the buffer
    accel.buffer.insert(parents[:4], torch.ones(4), torch.zeros(4))
    configs, train = accel.propose(None)
    assert train and accel.proposal["kind"] == "replay"
    accel.observe({"positive_value_loss": torch.full((4,), 2.0)})
    edit, train = accel.propose(None)
    assert not train and accel.proposal["kind"] == "edit"
    assert ((edit - configs).abs() <= torch.tensor([0.5, 0.1]) + 1e-6).all()
    accel.observe({"positive_value_loss": torch.full((4,), 3.0)})
    assert accel.buffer.size == 8 and accel.counts["edit_steps"] == 1
    # ACCEL's default edit is the configuration step upper.max_shift
    assert ACCEL(box, 4, TeacherConfig(), 0).edit_shift.tolist() == pytest.approx([1.0, 0.34])
    with pytest.raises(ValueError, match="teacher.edit_shift"):
        ACCEL(box, 4, TeacherConfig(edit_shift=[0.1, 0.1, 0.1]), 0)
    with pytest.raises(Exception, match="positive_value_loss"):  # a NaN score is refused
        accel.propose(None)
        accel.observe({"positive_value_loss": torch.full((4,), float("nan"))})


def test_domain_randomization_covers_the_box():
    dr = DomainRandomization(BOX, lanes=8, seed=3)
    x = torch.cat([dr.propose(None)[0] for _ in range(1000)])  # 8000 draws
    assert (x.abs() <= 0.25).all()
    cells = ((x + 0.25) / 0.125).floor().clamp(0, 3).long()
    counts = torch.bincount(cells[:, 0] * 4 + cells[:, 1], minlength=16).double() / len(x)
    assert counts.min() > 0.045 and counts.max() < 0.08  # 1/16 = 0.0625 each
    assert x.min(0).values.max() < -0.24 and x.max(0).values.min() > 0.24
    sub = DomainRandomization(BOX, 8, TeacherConfig(dr_low=[0.0, -0.1], dr_high=[0.2, 0.1]), 0)
    y = sub.draw(2000)
    assert (y[:, 0] >= 0).all() and (y[:, 0] <= 0.2).all() and (y[:, 1].abs() <= 0.1).all()


def test_the_scores_of_a_configuration():
    sc = {"positive_value_loss": torch.tensor([0.25, 0.0]), "return_max": torch.tensor([-5.0, -9.0]),
          "value_mean": torch.tensor([-6.0, -7.0]), "success_rate": torch.tensor([0.5, 1.0])}
    assert configuration_score("positive_value_loss", sc).tolist() == [0.25, 0.0]
    assert configuration_score("max_mc", sc).tolist() == [1.0, -2.0]
    # R_max is the best return ever seen at the configuration
    assert configuration_score("max_mc", sc, torch.tensor([-4.0, -10.0])).tolist() == [2.0, -2.0]
    assert configuration_score("learnability", sc).tolist() == [0.25, 0.0]
    with pytest.raises(ValueError, match="learnability.*success_rate"):
        configuration_score("learnability", {"positive_value_loss": torch.zeros(2)})


class _Critic:
    """A stand-in learner: V(s) = s[0], gamma 0.9, a goal at distance s[1]."""

    class cfg:
        gamma = 0.9

    success_radius = 0.5

    def value(self, obs):
        return obs[..., 0]

    def distance_fn(self, obs):
        return obs[..., 1]


def test_the_positive_value_loss_is_gae_over_each_episode_s_own_steps():
    torch.manual_seed(0)
    E, T, gamma, lam = 3, 6, 0.9, 0.95
    obs, nxt = torch.randn(E, T, 2), torch.randn(E, T, 2)
    r = torch.randn(E, T).double()
    done = torch.zeros(E, T, dtype=torch.bool)
    done[1, 3] = True  # episode 1 ends at step 3 (terminated): its later steps are not its
    term = done.clone()
    td = TensorDict({"observation": obs, "next": {"observation": nxt, "terminated": term}},
                    batch_size=[E, T])
    lanes = SACLanes.__new__(SACLanes)
    lanes.learner, lanes.score_gae_lambda = _Critic(), lam
    mask = (done.long().cumsum(-1) - done.long()) == 0
    out = lanes._episode_scores(td, r * mask, done, mask)
    for e in range(E):
        steps = int(mask[e].sum())
        V = obs[e, :, 0].double()
        Vn = nxt[e, :, 0].double()
        advs = []
        for t in range(steps):
            a = 0.0
            for k in range(t, steps):
                delta = r[e, k] + gamma * (0.0 if term[e, k] else 1.0) * Vn[k] - V[k]
                a += (gamma * lam) ** (k - t) * float(delta)
            advs.append(a)
        assert float(out["positive_value_loss"][e]) == pytest.approx(
            sum(max(a, 0.0) for a in advs) / steps, rel=1e-9)
        assert float(out["value_mean"][e]) == pytest.approx(float(V[:steps].mean()), rel=1e-9)
        assert float(out["return_max"][e]) == pytest.approx(float(r[e, :steps].sum()), rel=1e-9)
        last = steps - 1
        assert float(out["success_rate"][e]) == float(nxt[e, last, 1] <= 0.5)


def smoke(*over):
    return load_config(compose("smoke", ["trainer.progress=false", *over]))


@pytest.mark.parametrize("over, match", [
    (["trainer.configurator=plr", "inner.kind=analytic"], "inner.kind"),
    (["trainer.configurator=accel", "teacher.replay_prob=0"], "teacher.replay_prob"),
    (["trainer.configurator=plr", "trainer.final_evaluation=true"], "trainer.final_evaluation"),
    (["trainer.configurator=plr", "teacher.score=learnability", "env=hopper_physics"],
     "teacher.score"),
    (["teacher.temperature=0"], "teacher.temperature"),
    (["teacher.dr_low=[0.0,0.0]"], "teacher.dr_low"),
    (["teacher.score=regret"], "teacher.score"),
    (["trainer.configurator=plr", "upper.inner_reset=per_episode"], "upper.inner_reset"),
    (["trainer.configurator=plr", "sac.hurl.enabled=true"], "sac.hurl.enabled"),
])
def test_bad_teacher_configs_name_the_field(over, match):
    with pytest.raises(ConfigError, match=match):
        smoke(*over)


def test_make_teacher_and_its_state_round_trip():
    cfg = TeacherConfig(capacity=4, replay_prob=0.5, min_fill=0.5)
    a = make_teacher("accel", BOX, 2, cfg, seed=5)
    for _ in range(6):
        c, train = a.propose(None)
        a.observe({"positive_value_loss": torch.rand(2)})
    b = make_teacher("accel", BOX, 2, cfg, seed=99)
    b.load_state_dict(a.state_dict())
    for _ in range(5):
        ca, ta = a.propose(None)
        cb, tb = b.propose(None)
        assert torch.equal(ca, cb) and ta == tb
        s = torch.rand(2)
        a.observe({"positive_value_loss": s})
        b.observe({"positive_value_loss": s})
    assert torch.equal(a.buffer.scores, b.buffer.scores)
    assert math.isclose(a.update(None)["score_mean"], b.update(None)["score_mean"])
    with pytest.raises(ValueError, match="not a teacher"):
        make_teacher("ppo", BOX, 2, cfg)
