"""The bi-level entry points as a user runs them: train (smoke), resume, evaluate, compare, bad config."""

import json
import math
import os
import sys

import _script  # tests/_script.py: scripts as forked processes
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from bilevel_torchrl.checkpoint import load_latest
from bilevel_torchrl.config import ConfigError, load_config
from bilevel_torchrl.lower import read_group_states

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def script(name, *args, check=True):
    return _script.run([sys.executable, os.path.join(ROOT, "scripts", name), *args],
                          capture_output=True, text=True, cwd=ROOT, check=check, timeout=600)


def scalars(folder):
    acc = EventAccumulator(folder)
    acc.Reload()
    return acc


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("smoke")
    script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run_dir}")
    return run_dir


def test_smoke_run_writes_both_levels_events_and_checkpoints(smoke_run):
    outer = scalars(str(smoke_run / "tb" / "outer"))
    inner = scalars(str(smoke_run / "tb" / "inner"))
    otags, itags = outer.Tags()["scalars"], inner.Tags()["scalars"]
    for t in ("outer/episode_return", "outer/J_mean", "outer/cost_mean", "outer/shift_norm_mean",
              "outer/oracle_W_star", "outer/oracle_gap", "outer/ppo/loss_objective"):
        assert t in otags, t
    for t in ("inner/eval_return", "inner/loss_qvalue", "inner/loss_actor", "inner/fps"):
        assert t in itags, t
    assert not any(t.startswith("inner/") for t in otags)  # never mix the two clocks
    assert [e.step for e in outer.Scalars("outer/episode_return")] == [2, 4]  # K = 2 per iteration
    assert [e.step for e in inner.Scalars("inner/eval_return")] == [100, 200, 300, 400]  # N = 50 x 2 lanes
    assert "outer/targets_over_J" in outer.Tags()["images"]
    state, path, _ = load_latest(str(smoke_run))
    assert path.endswith("ckpt_00000002.pt")
    for key in ("configurator", "groups", "rng", "config", "iteration", "outer_steps"):
        assert key in state
    assert state["iteration"] == 2 and state["config"]["trainer"]["lanes"] == 2
    # one lane group (one shared SAC): its own file, listed with its SHA-256
    assert [e["file"] for e in state["groups"]] == ["groups/group000_00000002.pt"]
    (group,) = read_group_states(str(smoke_run), state)
    assert "buffer" in group["lanes"]["learner"] and group["num_lanes"] == 2
    summary = json.loads((smoke_run / "summary.json").read_text())
    assert summary["iterations"] == 2 and summary["inner_frames"] == 400


def test_resume_continues_without_duplicated_steps(smoke_run, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(smoke_run, run)
    out = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run}", f"resume={run}",
                 "trainer.outer_iterations=3").stdout
    assert "resumed from" in out and "ckpt_00000002.pt" in out
    outer = scalars(str(run / "tb" / "outer"))
    assert [e.step for e in outer.Scalars("outer/episode_return")] == [2, 4, 6]
    assert load_latest(str(run))[0]["iteration"] == 3
    # ... and gives the same numbers as an uninterrupted 3-iteration run with the same seed.
    script("train_bilevel.py", "--config-name", "smoke", f"run_dir={tmp_path / 'full'}",
           "trainer.outer_iterations=3")
    a = json.loads((run / "summary.json").read_text())["final"]
    b = json.loads((tmp_path / "full" / "summary.json").read_text())["final"]
    for key in ("episode_return", "J_mean", "J_final", "oracle_W_star", "ppo/loss_critic"):
        assert a[key] == b[key], key


def test_evaluate_reports_grid_path_and_worst_case(smoke_run):
    out = json.loads(script("evaluate.py", str(smoke_run), "--grid", "3", "--episodes", "3",
                            "--json").stdout)
    assert len(out["grid"]) == 9
    Js = [p["J"] for p in out["grid"]]
    assert out["worst_case"]["J"] == min(Js) and out["best_case"]["J"] == max(Js)
    assert len(out["path"]) == 2 and len(out["path"][0]["targets"]) == 3  # start + K
    assert os.path.exists(out["picture"])
    # The trainer's reference: W* re-evaluated on fresh episodes, and J's standard error.
    at = out["grid_oracle_at_reset"]
    assert math.isfinite(at["W_star_fresh"]) and math.isfinite(at["W_star"])
    assert out["J_grid_stderr"] > 0  # 3 episodes per grid point
    gap = at["W_star_fresh"] - at["W_fixed"]  # S against the fresh W*, NaN without a gap
    if gap > 1e-6:
        assert out["normalized_score_fresh"] == pytest.approx((out["upper_return"] - at["W_fixed"]) / gap)
    else:
        assert out["normalized_score_fresh"] is None  # undefined: null in strict JSON


def test_evaluate_uses_the_trainers_grid_where_the_grid_oracle_moves(tmp_path):
    """evaluate.py solves the grid oracle on the run's own grid (spacing = max_shift = 0.05:
    11 x 11), not on a coarser one where every shift snaps back; asked for one, it says so."""
    import math

    run = tmp_path / "run"
    script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run}", "inner=analytic",
           "trainer.configurator=grid_oracle", "trainer.oracle_grid=0", "upper.horizon=4",
           "upper.lambda_cost=0.1", "upper.start_config=[-0.2,-0.2]")
    out = json.loads(script("evaluate.py", str(run), "--json", "--no-plot").stdout)
    axis = [-0.25 + 0.05 * i for i in range(11)]
    assert out["grid_size"] == 11 and len(out["grid"]) == 121
    for p, (x, y) in zip(out["grid"], [(x, y) for x in axis for y in axis], strict=True):
        assert (p["x"], p["y"]) == pytest.approx((x, y), abs=1e-6)
        assert p["J"] == pytest.approx(-math.hypot(0.21 - x, y), abs=1e-6)  # AnalyticLane's J
    assert out["grid_oracle_moves"] and out["grid_oracle_note"] is None
    targets = out["path"][0]["targets"]
    assert targets[0] == pytest.approx([-0.2, -0.2]) and targets[-1] != pytest.approx(targets[0])
    # Never moving: 4 outer steps of J(-0.2, -0.2), discounted by 0.9.
    w_fixed = -math.hypot(0.41, 0.2) * (1 + 0.9 + 0.81 + 0.729)
    assert out["grid_oracle_W_fixed"] == pytest.approx(w_fixed, abs=1e-5)
    # The grid oracle drives the path: its realized return is its W* (J is exact), S = 1.
    assert out["upper_return"] == pytest.approx(out["grid_oracle_W_star"], abs=1e-5)
    assert out["grid_oracle_W_star"] > w_fixed + 0.1 and out["normalized_score"] == pytest.approx(1.0)
    # Exact J: fresh episodes give the same values, so W*_fresh = W* (no bias) and S_fresh = 1.
    assert out["grid_oracle_at_reset"]["W_star_fresh"] == pytest.approx(out["grid_oracle_W_star"], abs=1e-5)
    assert out["normalized_score_fresh"] == pytest.approx(1.0)
    # A 5 x 5 grid (spacing 0.125 > 2 * max_shift): no shift leaves its point; the report says why.
    r = script("evaluate.py", str(run), "--json", "--no-plot", "--grid", "5")
    coarse = json.loads(r.stdout)
    assert not coarse["grid_oracle_moves"] and "cannot move" in coarse["grid_oracle_note"]
    assert "cannot move on this 5x5 grid" in r.stderr
    assert coarse["grid_oracle_W_star"] == coarse["grid_oracle_W_fixed"]
    assert all(t == pytest.approx([-0.2, -0.2]) for t in coarse["path"][0]["targets"])


def test_bad_config_lists_every_bad_field_before_any_work(tmp_path):
    r = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={tmp_path / 'x'}",
               "ppo.lr=-1", "trainer.lanes=0", "upper.lambda_cost=-2", "+upper.bogus=1",
               check=False)
    assert r.returncode == 2
    for msg in ("ppo.lr: must be > 0.0, got -1", "trainer.lanes: must be >= 1, got 0",
                "upper.lambda_cost: must be >= 0.0, got -2", "upper.bogus: unknown field"):
        assert msg in r.stderr, (msg, r.stderr)
    assert not (tmp_path / "x").exists()


def test_load_config_round_trips_and_rejects():
    cfg = load_config({"trainer": {"lanes": 3}, "upper": {"features": ["time", "return"]}})
    assert cfg.trainer.lanes == 3 and cfg.upper.features == ("time", "return")
    again = load_config(cfg.to_dict())
    assert again == cfg
    with pytest.raises(ConfigError) as e:
        load_config({"inner": "qlearning", "sac": {"hurl": {"lam0": 2.0}}, "nope": 1})
    text = str(e.value)
    assert "inner.kind: must be one of" in text and "sac.hurl.lam0" in text and "nope: unknown" in text
    assert len(e.value.errors) == 3


def test_compare_writes_csv_and_figure(tmp_path):
    script("compare.py", "--config-name", "smoke", "--seeds", "0", "1", "--methods", "fixed",
           "grid_oracle", "--out", str(tmp_path), "--runs", str(tmp_path / "runs"),
           "--", "inner=tabular", "trainer.oracle_grid=5", "upper.phase_frames=0",
           "upper.max_shift=0.125", "upper.lambda_cost=0.1", "upper.start_config=[-0.25,-0.25]")
    rows = (tmp_path / "comparison.csv").read_text().strip().splitlines()
    assert rows[0].startswith("method,seed,iteration")
    assert len(rows) == 1 + 2 * 2 * 2  # methods x seeds x iterations
    png = (tmp_path / "comparison.png").read_bytes()
    assert png[:4] == b"\x89PNG"
    # On the exact tabular oracle the grid oracle is optimal: never below the fixed configuration.
    import csv

    by = {}
    for r in csv.DictReader((tmp_path / "comparison.csv").open()):
        by.setdefault((r["method"], r["seed"]), []).append(float(r["episode_return"]))
    for s in ("0", "1"):
        assert min(by[("grid_oracle", s)]) > max(by[("fixed", s)])
    # Paired by seed: S = 0 for the fixed configuration and 1 for the oracle, as J is exact
    # (so the fresh W* equals W* and S_fresh equals S).
    scores = list(csv.DictReader((tmp_path / "comparison_scores.csv").open()))
    assert [r["seed"] for r in scores] == ["0", "1"]
    for r in scores:
        for col, want in (("fixed_S", 0.0), ("fixed_S_fresh", 0.0), ("grid_oracle_S", 1.0),
                          ("grid_oracle_S_fresh", 1.0)):
            assert float(r[col]) == pytest.approx(want, abs=1e-6), col


def test_per_lane_sharing_and_inner_init_warm_start(tmp_path):
    # one SAC per lane
    script("train_bilevel.py", "--config-name", "smoke", f"run_dir={tmp_path / 'pl'}",
           "inner_sharing=per_lane", "trainer.outer_iterations=1")
    state = load_latest(str(tmp_path / "pl"))[0]
    groups = read_group_states(str(tmp_path / "pl"), state)  # inner_sharing=per_lane: G = lanes
    assert len(groups) == 2 and all(g["num_lanes"] == 1 for g in groups)
    assert all(g["lanes"]["learner"]["counters"]["frames"] == 100 for g in groups)
    assert groups[0]["lanes"]["learner"]["config"]["seed"] == 0
    assert groups[1]["lanes"]["learner"]["config"]["seed"] == 1000
    # a train_sac.py checkpoint warm-starts the inner learner (same network sizes)
    sac_dir = tmp_path / "sac"
    script("train_sac.py", "--config-name", "sac_smoke", f"run_dir={sac_dir}")
    from bilevel_torchrl.checkpoint import load_checkpoint

    sac_state = load_checkpoint(str(sac_dir / "ckpt.pt"))
    out = tmp_path / "warm"
    script("train_bilevel.py", "--config-name", "smoke", f"run_dir={out}",
           f"inner_init={sac_dir / 'ckpt.pt'}", "trainer.outer_iterations=1", "upper.phase_frames=0")
    warm = read_group_states(str(out), load_latest(str(out))[0])[0]["lanes"]["learner"]
    import torch

    for k, w in sac_state["actor"].items():
        assert torch.equal(warm["actor"][k], w), k  # no frames trained: weights as loaded
    # mismatched network sizes: a clear error naming the sizes
    bad = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={tmp_path / 'bad'}",
                 f"inner_init={sac_dir / 'ckpt.pt'}", "sac.actor_hidden=[16,16]", check=False)
    assert bad.returncode != 0 and "do not fit sac.actor_hidden=[16, 16]" in bad.stderr


def test_config_reference_is_up_to_date():
    from bilevel_torchrl.config_docs import config_reference

    with open(os.path.join(ROOT, "docs", "config.md")) as f:
        assert f.read() == config_reference(), \
            "regenerate: python -m bilevel_torchrl.config_docs > docs/config.md"


def test_an_unreachable_ray_address_fails_before_any_work(tmp_path):
    # a forked script where this process has run no Ray (tests/_script.py); the probe fails
    # before the script would start one
    run_dir = tmp_path / "run"
    out = script("train_bilevel.py", "--config-name", "smoke", f"run_dir={run_dir}",
                 "executor=ray", "ray.address=127.0.0.1:9", check=False)
    assert out.returncode == 2, out.stderr
    assert "ray.address: no Ray cluster answers at '127.0.0.1:9'" in out.stderr
    assert not run_dir.exists()
