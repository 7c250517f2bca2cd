"""The teachers in the nested trainer on the tiny SAC of the smoke config: robust PLR makes no
learner update on a new configuration, a stopped and resumed teacher run gives the numbers
of an uninterrupted one, and the run's TensorBoard holds the buffer and the scores."""

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from bilevel_torchrl.config import compose, load_config
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.trainer import Callback

QUIET = ["trainer.progress=false", "trainer.figure_every=0", "trainer.oracle_every=0"]


def smoke(run_dir, *over):
    return load_config(compose("smoke", [*QUIET, f"run_dir={run_dir}", "teacher.capacity=4",
                                         *over]))


def test_robust_plr_makes_no_learner_update_on_a_new_configuration(tmp_path):
    tr = make_trainer(smoke(tmp_path, "trainer.configurator=robust_plr", "teacher.min_fill=1.0",
                            "trainer.outer_iterations=2"))
    learner = tr.executor.groups[0].lower.learner
    calls = []
    step = tr.executor.step

    def spy(targets, frames):
        before = (learner.updates, learner.frames, len(learner.buffer))
        res = step(targets, frames)
        kind = tr.configurator.proposal["kind"] if tr.configurator.proposal else "replay"
        calls.append((frames, kind, before, (learner.updates, learner.frames, len(learner.buffer))))
        return res

    tr.executor.step = spy
    try:
        tr.run()
    finally:
        tr.close()
    probes = [c for c in calls if c[0] == 0]
    phases = [c for c in calls if c[0] > 0]
    assert probes and phases
    assert all(kind == "new" and before == after for _, kind, before, after in probes)
    # the learner trains on replayed configurations only, and does train there
    assert all(kind == "replay" for _, kind, _, _ in phases)
    assert sum(after[0] - before[0] for _, _, before, after in phases) > 0
    counts = tr.history[-1]
    assert counts["teacher/eval_only_steps"] == len(probes)
    assert counts["teacher/train_steps"] == len(phases) == 2 * 2  # iterations x K


class StopAt(Callback):
    """A stop request after outer step ``k`` of iteration ``it`` (between two outer steps)."""

    def __init__(self, it, k):
        self.it, self.k = it, k

    def on_outer_step(self, trainer, k, result, step):
        if trainer.iteration == self.it and k == self.k:
            trainer.request_stop()


def stop_inside_a_phase(trainer, at):
    """A stop request inside the ``at``-th inner phase (frames > 0), after its first
    collector batch, as the SIGINT handler would make it."""
    step, seen = trainer.executor.step, []

    def spy(targets, frames):
        if frames > 0:
            seen.append(frames)
            if len(seen) == at:
                learner = trainer.executor.groups[0].lower.learner
                train = learner.train

                def cut(frames, should_stop=None):
                    learner.train = train
                    trainer.request_stop()
                    return train(frames, should_stop=should_stop)
                learner.train = cut
        return step(targets, frames)

    trainer.executor.step = spy


@pytest.mark.parametrize("teacher, inside", [("plr", False), ("accel", True)])
def test_a_stopped_teacher_run_resumes_to_the_numbers_of_an_uninterrupted_one(tmp_path, teacher,
                                                                              inside):
    """Stopped between two outer steps, or inside an inner phase (the phase finished on
    resume, then its scores observed): the numbers of an uninterrupted run."""
    over = [f"trainer.configurator={teacher}", "trainer.outer_iterations=2", "teacher.min_fill=0.5",
            "upper.phase_frames=100", "sac.frames_per_batch=50"]
    full = make_trainer(smoke(tmp_path / "full", *over))
    try:
        hist = full.run()
        state = full.configurator.state_dict()
    finally:
        full.close()
    cut = make_trainer(smoke(tmp_path / "cut", *over))
    if inside:
        stop_inside_a_phase(cut, 3)  # iteration 2's first outer step
    else:
        cut.callbacks.append(StopAt(1, 0))
    try:
        cut.run()
        assert cut.partial is not None and cut.iteration == 1
        if inside:
            assert cut.partial["pending"] is not None and 0 < cut.partial["frames_done"] < 100
    finally:
        cut.close()
    again = make_trainer(smoke(tmp_path / "cut", *over), resume=str(tmp_path / "cut"))
    try:
        hist2 = again.run()
        state2 = again.configurator.state_dict()
    finally:
        again.close()
    assert len(hist2) == len(hist) == 2
    # inside a phase the cut phase's collector restarts (as for any configurator): the
    # counters are an uninterrupted run's, the phase's scores observed once
    counters = ("inner_frames", "outer_steps", "teacher/buffer_size", "teacher/train_steps",
                "teacher/eval_only_steps", "teacher/replay_steps", "teacher/new_steps")
    numbers = ("episode_return", "J_mean", "J_final", "teacher/score_mean")
    for a, b in zip(hist, hist2, strict=True):
        for key in counters + (() if inside else numbers):
            assert a.get(key) == b.get(key), (key, a.get(key), b.get(key))
    assert state["buffer"]["clock"] == state2["buffer"]["clock"]
    if not inside:
        for k in ("configs", "scores", "last_placed"):
            assert torch.equal(state["buffer"][k], state2["buffer"][k]), k


def test_a_teacher_run_logs_its_buffer_and_the_scores(tmp_path):
    tr = make_trainer(smoke(tmp_path, "trainer.configurator=plr", "trainer.outer_iterations=2",
                            "teacher.min_fill=1.0"))
    try:
        tr.run()
    finally:
        tr.close()
    outer = EventAccumulator(str(tmp_path / "tb" / "outer"), size_guidance={"histograms": 0})
    outer.Reload()
    scalars, hists = outer.Tags()["scalars"], outer.Tags()["histograms"]
    for tag in ("outer/teacher/buffer_size", "outer/teacher/score_mean",
                "outer/teacher/staleness_mean", "outer/teacher/replay_steps"):
        assert tag in scalars, tag
    assert {"outer/teacher/buffer_scores", "outer/teacher/buffer_x",
            "outer/teacher/buffer_y"} <= set(hists)
    assert not any(t.startswith("outer/ppo/") for t in scalars)
    inner = EventAccumulator(str(tmp_path / "tb" / "inner"))
    inner.Reload()
    assert {"inner/scores/positive_value_loss", "inner/scores/value_mean",
            "inner/scores/return_max"} <= set(inner.Tags()["scalars"])
    size = [e.value for e in outer.Scalars("outer/teacher/buffer_size")]
    assert size == [4.0, 4.0]  # 2 lanes x K = 2 new configurations filled it in iteration 1


@pytest.mark.parametrize("teacher", ["plr", "accel"])
def test_a_buffer_with_free_slots_is_saved_in_a_good_checkpoint(tmp_path, teacher):
    """The shipped capacity (64) outlasts the first iteration's placements: the buffer's free
    slots must not read as non-finite state, or no checkpoint is ever written."""
    tr = make_trainer(smoke(tmp_path, f"trainer.configurator={teacher}", "teacher.capacity=64",
                            "trainer.outer_iterations=1"))
    try:
        tr.run()
        buf = tr.configurator.state_dict()["buffer"]
    finally:
        tr.close()
    assert 0 < buf["size"] < 64
    assert tr.last_checkpoint is not None and torch.isfinite(buf["max_return"]).all()
    again = make_trainer(smoke(tmp_path, f"trainer.configurator={teacher}", "teacher.capacity=64",
                               "trainer.outer_iterations=1"), resume=str(tmp_path))
    try:
        state = again.configurator.state_dict()["buffer"]
    finally:
        again.close()
    assert torch.equal(state["max_return"], buf["max_return"])
