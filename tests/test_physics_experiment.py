"""scripts/physics_experiment.py end to end on the closed-form oracle over Hopper's physics box
(seconds): both objectives, PPO beside the grid oracle, the summary against the grid search."""

import csv
import importlib.util
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location(
    "physics_experiment", os.path.join(ROOT, "scripts", "physics_experiment.py"))
physics = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(physics)


def test_both_objectives_against_the_grid_search(tmp_path):
    # J = minus the distance to the box's center (in half-widths): the cooperative oracle
    # moves towards the center, the adversarial one towards a corner.
    out, runs = tmp_path / "out", tmp_path / "runs"
    rc = physics.main(["--seeds", "0", "--inner-init", "none",
                       "--runs", str(runs), "--out", str(out), "--", "inner.kind=analytic",
                       "trainer.outer_iterations=2", "trainer.oracle_every=1",
                       "upper.lambda_cost=0.1", "upper.phase_frames=0"])
    assert rc == 0
    rows = list(csv.DictReader((out / "summary.csv").open()))
    got = {(r["objective"], r["method"]): r for r in rows}
    assert set(got) == {(o, m) for o in ("cooperative", "adversarial") for m in ("ppo", "grid_oracle")}
    start_J = -((((3.5 - 4.5) / 3.0) ** 2 + ((0.98 - 1.15) / 0.85) ** 2) ** 0.5)
    coop, adv = got[("cooperative", "grid_oracle")], got[("adversarial", "grid_oracle")]
    assert float(coop["J_final"]) > start_J + 0.1 and float(adv["J_final"]) < start_J - 0.1
    # the grid search's range brackets every configurator's final J; the oracle earns its W*
    for r in rows:
        assert float(r["J_grid_min"]) - 1e-6 <= float(r["J_final"]) <= float(r["J_grid_max"]) + 1e-6
    for r in (coop, adv):
        assert float(r["normalized_score"]) == pytest.approx(1.0, abs=1e-5)
    assert (out / "summary.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "adversarial" / "comparison.csv").exists()
    # a run measured elsewhere (its comparison.csv rows say so) keeps that in the summary
    path = out / "adversarial" / "comparison.csv"
    hist = list(csv.DictReader(path.open()))
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(hist[0]))
        w.writeheader()
        w.writerows({**r, "measured_on": "elsewhere"} if r["method"] == "ppo" else r for r in hist)
    where = {(r["objective"], r["method"]): r["measured_on"]
             for r in physics.summarize(str(out), ["cooperative", "adversarial"])}
    assert where[("adversarial", "ppo")] == "elsewhere"
    assert where[("adversarial", "grid_oracle")] == where[("cooperative", "ppo")] != "elsewhere"
