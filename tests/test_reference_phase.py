"""The adapting reference (trainer.reference_phase_frames) and the learner's warm-up
(trainer.warmup_frames), on a learner whose J is known in closed form."""

import torch

from bilevel_torchrl.lower import LaneGroup, SerialExecutor
from bilevel_torchrl.trainer import NestedTrainer, TrainerConfig
from bilevel_torchrl.trainer.warmup import warm_up
from bilevel_torchrl.upper import UpperConfig


class Drift:
    """A shared 'learner' w in the box: training moves it a fraction rate * frames of the
    way to the mean of the lanes' targets; J of a lane = -||target - w||."""

    def __init__(self, num_lanes, rate=0.01):
        self.num_lanes, self.rate = num_lanes, rate
        self.w = torch.zeros(2)
        self.targets = torch.zeros(num_lanes, 2)
        self.trained = 0

    def configure(self, targets):
        self.targets = targets.clone().float()
        return self.targets.clone()

    def train(self, frames):
        a = min(1.0, self.rate * frames)
        self.w = (1 - a) * self.w + a * self.targets.mean(0)
        self.trained += frames
        return {}

    def evaluate(self):
        return -(self.targets - self.w).norm(dim=-1)

    def evaluate_at(self, points):
        return -(points.float() - self.w).norm(dim=-1)

    def learner_state(self):
        return {"w": self.w.clone(), "trained": self.trained}

    def load_learner_state(self, s):
        self.w, self.trained = s["w"].clone(), s["trained"]

    def state_dict(self):
        return self.learner_state()

    def load_state_dict(self, s):
        self.load_learner_state(s)


def test_after_phase_J_is_the_first_step_of_an_episode_and_the_learner_is_put_back():
    g = LaneGroup(Drift(2), inner_reset="per_episode")
    g.lower.w = torch.tensor([0.1, 0.0])
    g.initial = g.lower.learner_state()
    g.lower.w = torch.tensor([-0.2, 0.2])  # where the learner went since the episode start
    points = torch.tensor([[0.2, 0.0], [0.0, 0.2], [-0.1, -0.1]])
    J, se = g.evaluate_after_phase_stats(points, frames=50)
    # independently: from w0 = (0.1, 0), each chunk of 2 points trains 50 frames
    # (a = 0.5) towards the chunk's mean (the last chunk padded with its last point)
    w0 = torch.tensor([0.1, 0.0])
    expect = []
    for chunk in (points[:2], torch.cat([points[2:], points[2:]])):
        w = 0.5 * w0 + 0.5 * chunk.mean(0)
        expect += (-(chunk - w).norm(dim=-1)).tolist()[:len(chunk)]
    assert torch.allclose(J, torch.tensor(expect[:3]), atol=1e-6)
    assert torch.equal(se, torch.zeros(3))
    assert torch.equal(g.lower.w, torch.tensor([-0.2, 0.2]))  # untouched: not the start state
    # a continual group starts from the learner as it stands, and keeps it
    c = LaneGroup(Drift(2), inner_reset="none")
    c.lower.w = torch.tensor([0.1, 0.0])
    assert torch.allclose(c.evaluate_after_phase_stats(points, frames=50)[0], J, atol=1e-6)
    assert torch.equal(c.lower.w, torch.tensor([0.1, 0.0]))


def _trainer(**tr):
    up = UpperConfig(max_shift=0.05, horizon=2, lambda_cost=0.0, phase_frames=50,
                     inner_reset="per_episode")
    lanes = Drift(2)
    ex = SerialExecutor([LaneGroup(lanes, inner_reset="per_episode")])
    cfg = TrainerConfig(outer_iterations=1, lanes=2, configurator="fixed", oracle_every=1,
                        oracle_grid=3, progress=False, tensorboard=False, figure_every=0, **tr)
    from bilevel_torchrl.outer import FixedConfigurator

    return NestedTrainer(cfg, up, ex, FixedConfigurator()), lanes


def test_the_grid_reference_adapts_and_the_warm_up_covers_the_box():
    t, lanes = _trainer(reference_phase_frames=50, warmup_frames=120)
    t.run()
    # warm-up: 120 frames per lane in phases of N = 50 (50, 50, 20), before iteration 1
    assert t.history[0]["inner_frames"] == 2 * (120 + 2 * 50)
    start = t.executor.groups[0].initial["w"]
    assert float(start.norm()) > 0  # the warmed-up learner is every episode's start
    # the grid's J: after one phase of 50 frames (a = 0.5) from the start, towards the
    # point itself (both lanes of a chunk at grid points i, i+1; the last padded)
    pts = t.oracle.points.float()
    expect = []
    for i in range(0, len(pts), 2):
        chunk = pts[i:i + 2]
        chunk = torch.cat([chunk, chunk[-1:].expand(2 - len(chunk), -1)])
        w = 0.5 * start + 0.5 * chunk.mean(0)
        expect += (-(chunk - w).norm(dim=-1)).tolist()
    assert torch.allclose(t.oracle.J.float(), torch.tensor(expect[:len(pts)]), atol=1e-5)


def test_warm_up_draws_cover_the_box():
    t, lanes = _trainer(warmup_frames=50 * 400)
    seen = []
    orig = lanes.configure
    lanes.configure = lambda x: seen.append(x.clone()) or orig(x)
    warm_up(t)
    xy = torch.cat(seen)
    assert xy.shape == (800, 2)
    assert float(xy.min()) < -0.23 and float(xy.max()) > 0.23  # Reacher's box [-0.25, 0.25]^2
    assert float(xy.abs().max()) <= 0.25
    for q in (xy[:, 0], xy[:, 1]):  # every quarter of each axis gets about a quarter
        counts = torch.histc(q, bins=4, min=-0.25, max=0.25)
        assert float(counts.min()) > 150


def test_a_stop_inside_the_adapting_reference_ends_the_run_before_the_iteration():
    """A stop request while the after-phase grid reference trains: its remaining points are
    skipped, the run ends with no iteration done and the learner put back, and a rerun gives
    the uninterrupted run's numbers (this learner draws no random numbers)."""
    ref, _ = _trainer(reference_phase_frames=50)
    ref.run()
    t, lanes = _trainer(reference_phase_frames=50)
    start = lanes.w.clone()
    orig, calls = lanes.train, []

    def train(frames):
        calls.append(frames)
        if len(calls) == 1:
            t.request_stop()
        return orig(frames)

    lanes.train = train
    assert t.run() == [] and t.iteration == 0 and t.partial is None
    assert calls == [50]  # one chunk of the 9 grid points, then nothing
    assert torch.equal(lanes.w, start) and lanes.trained == 0
    t._stop = False
    t.executor.groups[0]._stop.clear()
    lanes.train = orig
    t.run()
    assert [h["episode_return"] for h in t.history] == [h["episode_return"] for h in ref.history]
    assert t.history[0]["oracle_W_star"] == ref.history[0]["oracle_W_star"]
