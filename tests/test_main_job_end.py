"""The main job's end and start as a user runs them: S printed at the last reference and in
the final evaluation (with the progress bars on, as `make train` runs), the warm-up before the
first iteration, and a resume after it that gives the numbers of an uninterrupted run."""

import json
import os
import sys

import _script  # tests/_script.py: scripts as forked processes
import pytest

from bilevel_torchrl.checkpoint import load_latest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMOKE = ["--config-name", "smoke", "trainer.warmup_frames=120", "trainer.oracle_grid=0"]


def train(run_dir, *args):
    return _script.run([sys.executable, os.path.join(ROOT, "scripts", "train_bilevel.py"), *SMOKE,
                        f"run_dir={run_dir}", *args], capture_output=True, text=True, cwd=ROOT,
                       check=True, timeout=600)


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """Two iterations after the warm-up, with the final evaluation and the progress bars on,
    as `make train` runs."""
    run = tmp_path_factory.mktemp("whole")
    return run, train(run, "trainer.final_evaluation=true", "trainer.progress=true")


def test_final_evaluation_prints_S_with_progress_bars_and_leaves_the_run_as_it_was(whole):
    run, proc = whole
    assert "normalized score S at the last reference (iteration 2" in proc.stdout
    assert "final evaluation (the configurator's deterministic shifts on the final learner): S" in proc.stdout
    summary = json.loads((run / "summary.json").read_text())
    fe = summary["final_evaluation"]
    for k in ("normalized_score", "normalized_score_fresh", "upper_return", "oracle_W_star",
              "oracle_W_fixed", "shift_distance", "target_x_final", "oracle_plan_x_final"):
        assert k in fe, k
    # S is (R - W_fixed) / (W* - W_fixed) of the evaluation's own R and reference
    S = (fe["upper_return"] - fe["oracle_W_fixed"]) / (fe["oracle_W_star"] - fe["oracle_W_fixed"])
    assert abs(S - fe["normalized_score"]) < 1e-9
    # the run's counters are its own: warm-up 120 + 2 iterations x K = 2 x N = 50, 2 lanes
    assert summary["inner_frames"] == 2 * (120 + 2 * 2 * 50)
    state, path, _ = load_latest(str(run))
    assert state["inner_frames"] == summary["inner_frames"] and state["warmed_up"] is True
    walls = [h["time/wall_s"] for h in state["history"]]
    assert 0 < walls[0] < walls[1]
    assert abs(summary["timings_s"]["wall"] - walls[-1]) < 1e-9


def test_a_resume_after_the_warm_up_gives_the_uninterrupted_numbers(whole, tmp_path):
    whole, part = whole[0], tmp_path / "part"
    train(part, "trainer.outer_iterations=1")
    proc = train(part, f"resume={part}", "trainer.outer_iterations=2")
    assert "resumed from" in proc.stdout
    a, _, _ = load_latest(str(whole))
    b, _, _ = load_latest(str(part))
    keys = ("episode_return", "J_final", "inner_frames", "normalized_score")
    assert [[repr(h[k]) for k in keys] for h in a["history"]] == \
        [[repr(h[k]) for k in keys] for h in b["history"]]  # repr: NaN equals NaN
    # warmed up once: 120 frames per lane, then 2 iterations of 2 x 50
    assert b["inner_frames"] == 2 * (120 + 2 * 2 * 50)


def test_the_paired_final_score_runs_each_plan_from_the_same_learner_and_streams(tmp_path):
    # The fixed configurator's own episode and the fixed episode of the paired score start from
    # the same saved state and random streams: the same return, to the bit.
    run = tmp_path / "fixed"
    train(run, "trainer.final_evaluation=true", "trainer.configurator=fixed")
    fe = json.loads((run / "summary.json").read_text())["final_evaluation"]
    assert fe["upper_return"] == fe["fixed_episode_return"]
    assert fe["normalized_score_paired"] == pytest.approx(0.0, abs=1e-12)


def test_on_an_exact_lower_level_the_paired_score_is_the_grid_score(tmp_path):
    # With closed-form J (no noise, no learning) the oracle's plan run as an episode returns W*
    # and staying put W_fixed, so both scores agree.
    run = tmp_path / "analytic"
    train(run, "inner=analytic", "trainer.final_evaluation=true", "trainer.warmup_frames=0")
    fe = json.loads((run / "summary.json").read_text())["final_evaluation"]
    assert fe["oracle_episode_return"] == pytest.approx(fe["oracle_W_star"], abs=1e-5)
    assert fe["fixed_episode_return"] == pytest.approx(fe["oracle_W_fixed"], abs=1e-5)
    assert fe["normalized_score_paired"] == pytest.approx(fe["normalized_score"], abs=1e-5)
