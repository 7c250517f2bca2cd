"""The Ray executor on a local Ray (2 CPUs): the same numbers as serial, stops that reach the
actors, a killed actor replaced with no lost counters and one that keeps dying stopping the
run, checkpoints that cross executors, and clear
errors."""

import os
import signal
import subprocess
import sys
import time

import pytest
import ray
import torch

from bilevel_torchrl.checkpoint import load_checkpoint, load_latest
from bilevel_torchrl.config import compose, load_config
from bilevel_torchrl.factory import make_trainer
from bilevel_torchrl.lower import RayExecutor, read_group_states
from bilevel_torchrl.trainer import Callback

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAIN = os.path.join(ROOT, "scripts", "train_bilevel.py")
QUIET = ["trainer.progress=false", "trainer.figure_every=0"]


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """This module's Ray; the scripts the tests start join it (``ray.address``) rather than
    start one of their own, as a script on a cluster would."""
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             configure_logging=False)  # "local": never a cluster another process started
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def smoke(run_dir, *over):
    """The smoke config (tiny SAC, 2 lanes, K = 2) with overrides, validated."""
    return load_config(compose("smoke", [*QUIET, f"run_dir={run_dir}", *over]))


def run(cfg, callbacks=()):
    tr = make_trainer(cfg)
    tr.callbacks.extend(callbacks)
    try:
        hist = tr.run()
        return tr, hist
    finally:
        tr.close()


def same_history(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for key in ("episode_return", "J_mean", "J_final", "cost_mean", "outer_steps",
                    "inner_frames", "oracle_W_star"):
            assert x.get(key) == y.get(key), (key, x.get(key), y.get(key))


def learner_weights(run_dir):
    state = load_latest(str(run_dir))[0]
    return [g["lanes"]["learner"]["actor"] for g in read_group_states(str(run_dir), state)]


def learner_is_initial(state):
    """Whether a group's saved learner is the built one it restarts from (per_episode)."""
    return all(torch.equal(state["lanes"]["learner"]["actor"][k], state["initial"]["actor"][k])
               for k in state["initial"]["actor"])


def per_episode_checks(tr, tmp_path):
    """``upper.inner_reset: per_episode`` under Ray: the actors' learners restart from their
    built state at every reset (tests/test_inner_reset.py holds the serial cases)."""

    def actors(tag):
        files = tr.executor.save(str(tmp_path), tag)
        return [load_checkpoint(os.path.join(tmp_path, f["file"])) for f in files]

    after = actors("after")
    assert len(after) == 2 and not any(learner_is_initial(s) for s in after)
    tr.executor.restart()
    assert all(learner_is_initial(s) for s in actors("restart"))
    tr.run_iteration()
    assert not any(learner_is_initial(s) for s in actors("again"))
    tr.mdp.reset()
    assert all(learner_is_initial(s) for s in actors("reset"))


@pytest.mark.parametrize("groups, configurator", [(1, "accel"), (2, "ppo")])
def test_serial_and_ray_give_the_same_numbers(tmp_path, groups, configurator):
    """PPO on two groups with the warm-up, the adapting reference and every outer episode
    from the built learners (``upper.inner_reset: per_episode``); a teacher (ACCEL: replays,
    probes of new configurations and edits, scores from the actor) on one."""
    over = [f"inner.lane_groups={groups}", "trainer.outer_iterations=2",
            f"trainer.configurator={configurator}"]
    if groups == 2:  # the warm-up, the adapting reference and the resets through the actors
        over += ["trainer.warmup_frames=50", "trainer.reference_phase_frames=20",
                 "trainer.oracle_every=2",  # one (adapting) reference: the test's cost
                 "upper.inner_reset=per_episode"]
    else:
        over += ["trainer.oracle_every=0", "teacher.capacity=4"]
    tr_s, h_s = run(smoke(tmp_path / "serial", *over))
    tr_r = make_trainer(smoke(tmp_path / "ray", *over, "executor=ray"))
    try:
        h_r = list(tr_r.run())
        compare_runs(tmp_path, configurator, groups, tr_s, h_s, tr_r, h_r)
        if groups == 2:  # then the resets, on the same actors
            os.makedirs(tmp_path / "states")
            per_episode_checks(tr_r, tmp_path / "states")
    finally:
        tr_r.close()
    tensorboard_tags(tmp_path / "ray", configurator)


def compare_runs(tmp_path, configurator, groups, tr_s, h_s, tr_r, h_r):
    assert isinstance(tr_r.executor, RayExecutor) and len(set(tr_r.executor.pids)) == groups
    assert os.getpid() not in tr_r.executor.pids  # the learners ran in the actors
    same_history(h_s, h_r)
    if configurator == "ppo":
        for p, q in zip(tr_s.configurator.policy.parameters(),
                        tr_r.configurator.policy.parameters(), strict=True):
            assert torch.equal(p, q)
    else:
        for key in ("teacher/eval_only_steps", "teacher/score_mean", "teacher/buffer_size"):
            assert [h[key] for h in h_s] == [h[key] for h in h_r], key
        assert h_r[-1]["teacher/eval_only_steps"] > 0
        assert torch.equal(tr_s.configurator.buffer.scores, tr_r.configurator.buffer.scores)
    for ws, wr in zip(learner_weights(tmp_path / "serial"), learner_weights(tmp_path / "ray"),
                      strict=True):
        assert all(torch.equal(ws[k], wr[k]) for k in ws)


def tensorboard_tags(run_dir, configurator):
    """Both levels' TensorBoard tags of a closed run, the inner ones reported from the actors."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = {}
    for level in ("outer", "inner"):
        acc = EventAccumulator(str(run_dir / "tb" / level))
        acc.Reload()
        tags[level] = acc.Tags()["scalars"]
    assert {"outer/episode_return", "outer/ppo/loss_objective" if configurator == "ppo" else
            "outer/teacher/buffer_size"} <= set(tags["outer"])
    assert {"inner/eval_return", "inner/loss_qvalue", "inner/fps"} <= set(tags["inner"])
    if configurator != "ppo":  # the scores, computed in the actor
        assert "inner/scores/positive_value_loss" in tags["inner"]


def test_paired_under_ray_gives_the_serial_numbers_with_its_learners_side_by_side(tmp_path):
    """PAIRED's protagonist and antagonist as two lane groups, one Ray actor each."""
    over = ["trainer.configurator=paired", "trainer.outer_iterations=2", "trainer.oracle_every=0",
            "trainer.final_evaluation=false"]
    _, h_s = run(smoke(tmp_path / "serial", *over))
    tr_r, h_r = run(smoke(tmp_path / "ray", *over, "executor=ray"))
    assert isinstance(tr_r.executor, RayExecutor) and len(set(tr_r.executor.pids)) == 2
    same_history(h_s, h_r)
    for key in ("paired/regret", "paired/J_protagonist", "paired/J_antagonist"):
        assert [h[key] for h in h_s] == [h[key] for h in h_r], key
    for ws, wr in zip(learner_weights(tmp_path / "serial"), learner_weights(tmp_path / "ray"),
                      strict=True):
        assert all(torch.equal(ws[k], wr[k]) for k in ws)


class KillGroup(Callback):
    """SIGKILLs a lane group's actor process once at each (iteration, outer step) of ``at``."""

    def __init__(self, *at, group=1):
        self.at, self.group, self.killed = set(at), group, []

    def on_outer_step(self, trainer, k, result, step):
        if (trainer.iteration, k) in self.at:
            self.at.discard((trainer.iteration, k))
            self.killed.append(trainer.executor.pids[self.group])
            os.kill(self.killed[-1], signal.SIGKILL)


def test_a_run_that_crosses_executors_and_loses_actors_ends_as_an_uninterrupted_one(tmp_path):
    """Serial for one iteration; resumed on Ray, where a killed actor is replaced (its
    iteration re-run) and a second kill, past ``max_group_restarts``, stops the run; resumed
    serially again: the numbers and counters of one uninterrupted serial run."""
    over = ["inner.lane_groups=2", "trainer.outer_iterations=3"]
    h_ref = run(smoke(tmp_path / "serial", *over))[1]
    run_dir = tmp_path / "x"
    run(smoke(run_dir, *over, "trainer.outer_iterations=1"))
    kill = KillGroup((1, 0), (2, 0))  # iterations 2 and 3, their first outer step
    tr = make_trainer(smoke(run_dir, *over, "executor=ray", "trainer.max_group_restarts=1"),
                      resume=str(run_dir))
    tr.callbacks.append(kill)
    from bilevel_torchrl.lower import GroupFailure

    try:
        with pytest.raises(GroupFailure, match=r"lane group\(s\) \[1\] failed"):
            tr.run()
        assert isinstance(tr.executor, RayExecutor) and tr.group_restarts == 1
        assert len(kill.killed) == 2 and kill.killed[0] not in tr.executor.pids  # replaced
    finally:
        tr.close()
    state = load_latest(str(run_dir))[0]
    assert state["iteration"] == 2  # the replaced group's iteration was re-run and saved
    tr = make_trainer(smoke(run_dir, *over), resume=str(run_dir))
    try:
        h = tr.run()
    finally:
        tr.close()
    same_history(h_ref, h)
    state = load_latest(str(run_dir))[0]
    assert state["iteration"] == 3 and state["outer_steps"] == 3 * 2
    assert state["inner_frames"] == 3 * 2 * 50 * 2
    frames = [g["lanes"]["learner"]["counters"]["frames"]
              for g in read_group_states(str(run_dir), state)]
    assert frames == [3 * 2 * 50, 3 * 2 * 50]
    for ws, wr in zip(learner_weights(tmp_path / "serial"), learner_weights(run_dir),
                      strict=True):
        assert all(torch.equal(ws[k], wr[k]) for k in ws)


def test_sigint_reaches_the_actors_and_the_iteration_in_progress_is_checkpointed(tmp_path,
                                                                                 local_ray):
    run_dir = tmp_path / "run"
    p = subprocess.Popen([sys.executable, TRAIN, "--config-name", "smoke", f"run_dir={run_dir}",
                          "executor=ray", f"ray.address={local_ray}", "upper.phase_frames=100000",
                          "trainer.oracle_every=0"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    t0 = time.time()
    while not (run_dir / "tb" / "inner").exists():  # the actors are built; training starts
        assert time.time() - t0 < 120, "training did not start"
        time.sleep(0.1)
    time.sleep(4)
    p.send_signal(signal.SIGINT)  # to the driver only: it forwards the stop to the actors
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "stopped during outer iteration 1: outer step 1 of 2" in out
    state, path, _ = load_latest(str(run_dir))
    assert path.endswith("ckpt_00000000p.pt")
    done = state["partial"]["frames_done"]
    assert 0 < done < 100000
    (group,) = read_group_states(str(run_dir), state)
    assert group["lanes"]["learner"]["counters"]["frames"] == 2 * done
