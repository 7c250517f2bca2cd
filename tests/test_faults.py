"""Faults: kill -9 at random moments, SIGINT/SIGTERM, resume. No finished work is lost."""

import os
import random
import signal
import sys
import time

import _script  # tests/_script.py: scripts as forked processes
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from bilevel_torchrl.checkpoint import list_checkpoints, load_latest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAIN = os.path.join(ROOT, "scripts", "train_bilevel.py")
# A fast run: the analytic oracle (no deep learning), small PPO; about 0.1 s per iteration.
FAST = ["--config-name", "smoke", "inner=analytic", "upper.horizon=3", "trainer.lanes=2",
        "trainer.oracle_every=0", "trainer.figure_every=0", "trainer.keep_checkpoints=2"]


def start(run_dir, *extra):
    return _script.popen([sys.executable, TRAIN, *FAST, f"run_dir={run_dir}", *extra], cwd=ROOT)


def wait_for_checkpoint(run_dir, timeout=120):
    t0 = time.time()
    while not list_checkpoints(str(run_dir)):
        if time.time() - t0 > timeout:
            raise AssertionError("no checkpoint appeared")
        time.sleep(0.05)


def test_sigkill_at_random_moments_then_resume_reaches_the_same_end(tmp_path):
    total, run = 40, tmp_path / "run"
    rng = random.Random(0)
    kills, lost = 0, []
    resume = []
    while True:
        p = start(run, f"trainer.outer_iterations={total}", *resume)
        if kills < 4:
            wait_for_checkpoint(run)
            time.sleep(rng.uniform(0.0, 1.5))
            before = load_latest(str(run))[0]["iteration"]
            p.send_signal(signal.SIGKILL)
            p.wait()
            if p.returncode == -signal.SIGKILL:
                kills += 1
                after = load_latest(str(run))[0]["iteration"]
                lost.append(after - before)  # checkpoints never go backwards
            resume = [f"resume={run}"]
            continue
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        break
    assert kills == 4 and all(x >= 0 for x in lost)
    state = load_latest(str(run))[0]
    assert state["iteration"] == total and state["outer_steps"] == total * 3
    assert [h["iteration"] for h in state["history"]] == list(range(1, total + 1))
    # TensorBoard: every outer step logged once, in order, despite the kills.
    acc = EventAccumulator(str(run / "tb" / "outer"))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("outer/episode_return")]
    assert steps == [3 * i for i in range(1, total + 1)]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_checkpoint_and_exit_as_shells_expect(tmp_path, sig):
    run = tmp_path / "run"
    p = start(run, "trainer.outer_iterations=100000")
    wait_for_checkpoint(run)
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 128 + sig, err  # 130 for SIGINT, 143 for SIGTERM, after the checkpoint
    state, path, _ = load_latest(str(run))
    assert f"checkpoint: {path}" in out
    assert 1 <= state["iteration"] < 100000
    # the run can be continued from there
    r = _script.run([sys.executable, TRAIN, *FAST, f"run_dir={run}", f"resume={run}",
                     f"trainer.outer_iterations={state['iteration'] + 2}"], cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    assert load_latest(str(run))[0]["iteration"] == state["iteration"] + 2


def test_sigint_inside_a_sac_inner_phase_stops_after_the_current_update(tmp_path):
    run = tmp_path / "run"
    p = _script.popen([sys.executable, TRAIN, "--config-name", "smoke", f"run_dir={run}",
                       "upper.phase_frames=100000", "trainer.oracle_every=0"], cwd=ROOT)
    t0 = time.time()
    while not (run / "tb" / "inner").exists():  # training has started
        assert time.time() - t0 < 120, "training did not start"
        time.sleep(0.1)
    time.sleep(3)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "stopped during outer iteration 1: outer step 1 of 2" in out
    state, path, _ = load_latest(str(run))
    assert path.endswith("ckpt_00000000p.pt") and f"checkpoint: {path}" in out
    done = state["partial"]["frames_done"]
    assert 0 < done < 100000
    # the learner stopped at a collector-batch boundary; its frame count is the trainer's
    from bilevel_torchrl.lower import read_group_states

    learner = read_group_states(str(run), state)[0]["lanes"]["learner"]
    assert learner["counters"]["frames"] == 2 * done
    assert state["inner_frames"] == 2 * done


def test_train_sac_stops_on_a_signal_with_a_checkpoint_and_exits_as_shells_expect(tmp_path):
    run = tmp_path / "sac"
    sac = os.path.join(ROOT, "scripts", "train_sac.py")
    p = _script.popen([sys.executable, sac, "--config-name", "sac_smoke", f"run_dir={run}",
                       "train.progress=false", "train.total_frames=10000000",
                       "train.log_every=100"], cwd=ROOT)
    t0 = time.time()
    while not (run / "tb").exists():  # training has started
        assert time.time() - t0 < 120, "training did not start"
        time.sleep(0.1)
    time.sleep(2)
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 143, err[-2000:]
    assert "stopped by signal 15 after" in out and (run / "ckpt.pt").exists()
    assert not (run / "final_eval.json").exists()  # not finished: a resume goes on
    r = _script.run([sys.executable, sac, "--config-name", "sac_smoke", f"run_dir={run}",
                     "train.progress=false", "train.resume=auto"], cwd=ROOT, timeout=300)
    assert r.returncode == 0 and "resumed from" in r.stdout, r.stderr[-2000:]
