"""scripts/robustness.py: two runs' final learners on a held-out grid off the training grid,
the CSVs and the summary against a direct computation from the rows, and clear errors."""

import csv
import math
import os
import sys

import _script  # tests/_script.py: scripts as forked processes
import pytest
import torch

from bilevel_torchrl.box import ConfigBox
from bilevel_torchrl.experiments import robustness as rob

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def script(name, *args):
    return _script.run([sys.executable, os.path.join(ROOT, "scripts", name), *args], cwd=ROOT)


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_held_out_grid_is_the_cell_centres_and_off_the_training_grid():
    box = ConfigBox.symmetric(0.25, 0.05)
    g = rob.heldout_grid(box, 10)
    assert g.shape == (100, 2)
    axis = sorted(set(g[:, 0].tolist()))
    assert axis == pytest.approx([-0.225 + 0.05 * i for i in range(10)])
    train = rob.training_grid(box)  # 11 x 11, spacing 0.05
    rob.check_disjoint(g, train)
    with pytest.raises(ValueError, match="training grid"):
        rob.check_disjoint(rob.heldout_grid(box, 5), train)  # centres -0.2, -0.1, 0, ...
    hop = ConfigBox([1.5, 0.3], [7.5, 2.0], [1.0, 0.34])
    rob.check_disjoint(rob.heldout_grid(hop, 10), rob.training_grid(hop))


def test_cvar_is_the_mean_of_the_lowest_tenth():
    x = torch.arange(20, dtype=torch.float64)
    assert rob.cvar(x, 0.1) == 0.5  # the lowest 2 of 20
    assert rob.cvar(x[:5], 0.1) == 0.0  # at least one value


def test_robustness_on_two_runs_writes_the_grid_and_the_summary(tmp_path):
    quick = ["trainer.progress=false", "trainer.outer_iterations=1", "trainer.oracle_every=0",
             "teacher.capacity=4"]
    runs = []
    for kind in ("domain_randomization", "plr"):
        run = tmp_path / kind
        r = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run}",
                   f"trainer.configurator={kind}", *quick)
        assert r.returncode == 0, r.stderr
        runs.append(str(run))
    out = tmp_path / "rob"
    r = script("robustness.py", *runs, "--out", str(out), "--points", "4", "--episodes", "2")
    assert r.returncode == 0, r.stderr
    grid = rows(out / "robustness.csv")
    assert len(grid) == 2 * 16
    points = {(float(g["x"]), float(g["y"])) for g in grid}
    assert len(points) == 16 and all(abs(x) in (0.1875, 0.0625) for p in points for x in p)
    train = rob.training_grid(ConfigBox.symmetric(0.25, 0.05), 3)  # the smoke runs' 3 x 3 grid
    assert not any(torch.isclose(torch.tensor(p, dtype=torch.float64), train).all(-1).any()
                   for p in points)
    per_run = {r["method"]: r for r in rows(out / "robustness_runs.csv")}
    for method, run in per_run.items():
        J = sorted(float(g["J"]) for g in grid if g["method"] == method)
        assert float(run["mean_J"]) == pytest.approx(sum(J) / 16)
        assert float(run["worst_J"]) == pytest.approx(J[0])
        assert float(run["cvar10_J"]) == pytest.approx(sum(J[:math.ceil(1.6)]) / 2)
    summary = rows(out / "robustness_summary.csv")
    # per metric, each method: one run each, so its IQM is the run's value, with no interval
    assert [(s["metric"], s["method"]) for s in summary] == [
        (k, m) for k in ("mean_J", "worst_J", "cvar10_J", "success_rate")
        for m in ("domain_randomization", "plr")]
    assert all(float(s["iqm"]) == pytest.approx(float(per_run[s["method"]][s["metric"]]))
               and s["n"] == "1" and s["iqm_low"] == "" for s in summary)
    assert (out / "robustness.png").exists()
    assert "mean_J IQM" in r.stdout
    bad = script("robustness.py", runs[0], "--out", str(out), "--points", "5")
    assert bad.returncode == 2 and "training grid" in bad.stderr
    missing = script("robustness.py", str(tmp_path / "none"), "--out", str(out))
    assert missing.returncode == 2 and "no such run folder" in missing.stderr
