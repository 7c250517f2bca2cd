"""scripts/sweep_cost.py: resumable runs, the figure and CSVs from whatever finished, and PPO
against the exact K-step optimum at every lambda_cost on the analytic oracle."""

import csv
import importlib.util
import json
import os
import shutil

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
spec = importlib.util.spec_from_file_location("sweep_cost",
                                              os.path.join(ROOT, "scripts", "sweep_cost.py"))
sweep = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sweep)

# J = -||(0.21, 0) - target|| (exact, fixed). From (-0.2, 0) the way to higher J is +x, along
# a grid axis, so the continuous problem's optimum is on the grid too: a shift of 0.05 at
# step k gains 0.05 sum_{j < K - k} 0.9^j and costs 0.05 lambda_cost, and the optimum moves
# 4, 3, 2, 1 or 0 times as lambda_cost passes 1, 1.9, 2.71, 3.44.
ANALYTIC = ["inner=analytic", "upper.phase_frames=0", "upper.start_config=[-0.2,0.0]",
            "trainer.tensorboard=false"]


def specs(tmp_path, lambdas, methods, overrides, seeds=(0,), variant="stationary"):
    return [{"folder": sweep.task_folder(str(tmp_path), variant, lam, m, s), "variant": variant,
             "lambda_cost": lam, "method": m, "seed": s, "config_name": "default",
             "overrides": overrides} for lam in lambdas for m in methods for s in seeds]


# the optimum's end moves with the cost: one grid cell per band
@pytest.mark.parametrize("lam, end_x", [(0.5, 0.0), (1.45, -0.05), (2.3, -0.1), (3.1, -0.15),
                                        (4.5, -0.2)])
def test_ppo_ends_within_one_grid_cell_of_the_exact_optimum_at_every_lambda(tmp_path, lam, end_x):
    budget = ["trainer.outer_iterations=50", "trainer.lanes=16", "ppo.minibatch_size=32",
              "trainer.oracle_every=0", "trainer.keep_checkpoints=1"]
    (s,) = specs(tmp_path, (lam,), ["ppo"], ANALYTIC + budget)
    r = sweep.run_task(s)
    ppo = (r["target_x_final"], r["target_y_final"])
    best = (r["oracle_plan_x_final"], r["oracle_plan_y_final"])  # on the exact J
    assert max(abs(a - b) for a, b in zip(ppo, best, strict=True)) <= 0.05 + 1e-6, (r, ppo, best)
    assert r["W_star_bias"] == pytest.approx(0.0, abs=1e-9)  # J is exact
    assert round(best[0], 3) == end_x


def test_the_sweep_is_resumable_and_reports_whatever_finished(tmp_path, capsys, monkeypatch):
    runs, out = tmp_path / "runs", tmp_path / "out"
    args = ["--config-name", "default", "--lambdas", "3.1", "--seeds", "0",
            "--variants", "stationary", "--inner-init", "none", "--runs", str(runs),
            "--out", str(out), "--", *ANALYTIC, "trainer.outer_iterations=2", "trainer.lanes=2"]
    warm_starts = []  # the shared warm start is made only when some run is to run
    monkeypatch.setattr(sweep, "resolve_inner_init", lambda *a: warm_starts.append(a))
    assert sweep.main(args) == 0
    assert "2 runs: 0 done before, 2 to run" in capsys.readouterr().out
    assert len(warm_starts) == 1
    with open(out / "sweep_cost.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and {r["method"] for r in rows} == {"ppo", "grid_oracle"}
    with open(out / "sweep_cost_summary.csv") as f:
        summary = list(csv.DictReader(f))
    # per lambda_cost, metric and method: the interval columns
    assert len(summary) == len(sweep.METRICS) * 2 and "iqm_low" in summary[0]
    assert os.path.getsize(out / "sweep_cost.png") > 0
    # the finished runs' checkpoints are gone, their results stay
    one = sweep.task_folder(str(runs), "stationary", 3.1, "ppo", 0)
    assert os.path.exists(os.path.join(one, "run_result.json"))
    assert not os.path.exists(os.path.join(one, "checkpoints"))
    # a rerun runs nothing (sweep_cost.csv records both runs under their config digests); a
    # wider one runs only what is new, and reports all of it
    mtime = os.path.getmtime(os.path.join(one, "run_result.json"))
    assert sweep.main(args) == 0
    assert "2 runs: 0 done before, 2 recorded, 0 to run" in capsys.readouterr().out
    assert os.path.getmtime(os.path.join(one, "run_result.json")) == mtime
    assert len(warm_starts) == 1
    wider = list(args)
    wider.insert(wider.index("--seeds") + 2, "1")  # seeds 0 1
    assert sweep.main(wider) == 0  # (local processes: tests/test_runner.py)
    assert "4 runs: 0 done before, 2 recorded, 2 to run (one at a time in this process)" \
        in capsys.readouterr().out
    with open(out / "sweep_cost.csv") as f:
        assert len(list(csv.DictReader(f))) == 4
    # --plot-only reads whatever finished
    os.remove(out / "sweep_cost.csv")
    assert sweep.main(["--plot-only", "--runs", str(runs), "--out", str(out)]) == 0
    assert os.path.exists(out / "sweep_cost.csv")
    # the CSV travels where the run folders do not: with them gone nothing runs, no row is lost
    shutil.rmtree(runs)
    assert sweep.main(wider) == 0
    assert "4 runs: 0 done before, 4 recorded, 0 to run" in capsys.readouterr().out
    with open(out / "sweep_cost.csv") as f:
        assert len(list(csv.DictReader(f))) == 4


def test_a_grid_cut_after_its_first_run_keeps_that_runs_row(tmp_path, capsys, monkeypatch):
    runs, out = tmp_path / "runs", tmp_path / "out"
    args = ["--config-name", "default", "--lambdas", "3.1", "--seeds", "0", "--variants",
            "stationary", "--methods", "grid_oracle", "ppo", "--inner-init", "none", "--runs",
            str(runs), "--out", str(out), "--", *ANALYTIC, "trainer.outer_iterations=1",
            "trainer.lanes=2"]
    finished = []

    def cut(run, rec):  # the process stopped as the second run finishes
        finished.append(run.folder)
        if len(finished) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "drop_checkpoints", cut)
    with pytest.raises(KeyboardInterrupt):
        sweep.main(args)
    with open(out / "sweep_cost.csv") as f:
        (row,) = list(csv.DictReader(f))
    assert (row["method"], row["seed"], float(row["lambda_cost"])) == ("grid_oracle", "0", 3.1)
    assert row["config_digest"] and not os.path.exists(out / "sweep_cost_summary.csv")
    # run again, the first run is recorded and the second found done in its folder
    monkeypatch.setattr(sweep, "drop_checkpoints", lambda run, rec: None)
    assert sweep.main(args) == 0
    assert "2 runs: 1 done before, 1 recorded, 0 to run" in capsys.readouterr().out
    with open(out / "sweep_cost.csv") as f:
        assert sorted(r["method"] for r in csv.DictReader(f)) == ["grid_oracle", "ppo"]


def test_a_run_cut_short_resumes_from_its_checkpoint(tmp_path):
    base = ANALYTIC + ["trainer.lanes=2"]
    (s,) = specs(tmp_path, [0.5], ["ppo"], base + ["trainer.outer_iterations=2"])
    s["keep_checkpoints"] = True
    sweep.run_task(s)
    path = os.path.join(s["folder"], "run_result.json")
    for name in ("run_result.json", "summary.json", "history.json"):  # as if the run had died
        os.remove(os.path.join(s["folder"], name))                    # after its 2nd iteration
    s["overrides"] = base + ["trainer.outer_iterations=3"]
    r = sweep.run_task(s)
    assert r["outer_iterations"] == 3 and r["resumed_from"].endswith("ckpt_00000002.pt")
    with open(path) as f:
        assert json.load(f)["result"]["iterations"] == 3
