"""The experiment runner (bilevel_torchrl.experiments.runner): one grid, the same CSV whether its
runs are local processes or Ray tasks; finished runs skipped, changed ones run again, a failed
one reported by folder while the others finish."""

import csv
import io
import json
import math
import os
import pathlib
import shutil
import sys

import pytest

from bilevel_torchrl.experiments import runner, tasks
from bilevel_torchrl.experiments.runner import GridError, Placement, Run, run_grid

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import compare  # noqa: E402  scripts/compare.py

#: A grid of seconds: the closed-form oracle, no SAC.
FAST = ["inner=analytic", "upper.phase_frames=0", "trainer.tensorboard=false",
        "upper.lambda_cost=0.5", "upper.start_config=[-0.2,0.0]",
        "trainer.outer_iterations=2", "trainer.oracle_every=1", "trainer.final_evaluation=true"]


def grid_csv(tmp_path, name, placement_args):
    out, runs = tmp_path / name, tmp_path / f"{name}_runs"
    rc = compare.main(["--config-name", "default", "--seeds", "0", "1", "--methods", "ppo",
                       "--out", str(out), "--runs", str(runs), *placement_args,
                       "--", *FAST, "trainer.lanes=2"])
    assert rc == 0
    return (out / "comparison.csv").read_text(), (out / "comparison_scores.csv").read_text(), runs


def bilevel_run(folder, seed, **extra):
    return Run(str(folder), "bilevel", {"config_name": "smoke", "overrides": [
        *FAST, f"trainer.seed={seed}", *extra.get("more", [])]}, {"seed": seed})


def test_local_processes_and_in_process_runs_give_the_same_csv(tmp_path, serial_grid):
    serial, serial_scores = serial_grid
    procs, procs_scores, runs = grid_csv(tmp_path, "procs", ["--jobs", "2"])
    assert procs == serial and procs_scores == serial_scores
    assert len(serial.splitlines()) == 1 + 2 * 2  # seeds x iterations
    scores = list(csv.DictReader(io.StringIO(serial_scores)))
    assert [r["seed"] for r in scores] == ["0", "1"] and all(
        math.isfinite(float(r["ppo_final_S"])) for r in scores)  # an S to compare
    rec = json.loads((runs / "ppo_seed1" / "run_result.json").read_text())
    assert rec["labels"] == {"method": "ppo", "seed": 1} and rec["placement"] == "local"
    assert rec["result"]["iterations"] == 2
    # every finished run is read back, none run again
    mtimes = {p: os.path.getmtime(runs / p / "run_result.json") for p in os.listdir(runs)}
    again, _, _ = grid_csv(tmp_path, "procs", ["--jobs", "2"])
    assert again == procs
    assert {p: os.path.getmtime(runs / p / "run_result.json") for p in mtimes} == mtimes


def test_a_run_comparison_csv_records_is_read_from_it_with_its_folder_gone(tmp_path, serial_grid,
                                                                          capsys):
    first, first_scores, runs = grid_csv(tmp_path, "travel", [])
    assert (first, first_scores) == serial_grid
    shutil.rmtree(runs)  # a clone elsewhere: the CSVs, no folders
    again, again_scores, _ = grid_csv(tmp_path, "travel", [])
    assert "2 runs: 0 done before, 2 recorded, 0 to run" in capsys.readouterr().out
    assert (again, again_scores) == (first, first_scores) and not runs.exists()
    # a smaller grid: its CSVs hold its own runs only, read from the CSV
    assert compare.main(["--config-name", "default", "--seeds", "1", "--methods", "ppo",
                         "--out", str(tmp_path / "travel"), "--runs", str(runs),
                         "--", *FAST, "trainer.lanes=2"]) == 0
    assert "1 runs: 0 done before, 1 recorded, 0 to run" in capsys.readouterr().out
    rows = list(csv.DictReader(io.StringIO((tmp_path / "travel" / "comparison.csv").read_text())))
    assert {r["seed"] for r in rows} == {"1"} and not runs.exists()
    assert rows == [r for r in csv.DictReader(io.StringIO(first)) if r["seed"] == "1"]


def test_a_run_asked_for_more_iterations_goes_on_from_its_checkpoint(tmp_path, capsys):
    r2 = bilevel_run(tmp_path / "a", 0)
    (rec,) = run_grid([r2], Placement()).values()
    assert rec["result"]["iterations"] == 2
    r3 = bilevel_run(tmp_path / "a", 0, more=["trainer.outer_iterations=3"])
    (rec,) = run_grid([r3], Placement()).values()
    assert rec["result"]["iterations"] == 3
    assert rec["result"]["resumed_from"].endswith("ckpt_00000002.pt")
    assert "1 runs: 0 done before, 1 to run" in capsys.readouterr().out


def test_a_grid_with_a_bad_config_starts_no_run_and_names_it(tmp_path):
    good = bilevel_run(tmp_path / "good", 0)
    bad = Run(str(tmp_path / "bad"), "bilevel", {"config_name": "smoke", "overrides": [
        *FAST, "trainer.lanes=0"]}, {"seed": 0})
    with pytest.raises(runner.GridConfigError) as e:
        run_grid([good, bad], Placement(jobs=2))
    assert e.value.status == 2 and e.value.failed == [
        (bad.folder, "trainer.lanes: must be >= 1, got 0")]
    assert not (tmp_path / "good").exists() and not (tmp_path / "bad").exists()


def test_a_failed_run_is_named_and_the_others_finish(tmp_path):
    good = bilevel_run(tmp_path / "good", 0)
    bad = Run(str(tmp_path / "bad"), "bilevel", {"config_name": "smoke", "overrides": [
        *FAST, "executor=ray", "ray.address=127.0.0.1:9"]}, {"seed": 0})  # found when built
    for placement in (Placement(), Placement(jobs=2)):
        with pytest.raises(GridError) as e:
            run_grid([bad, good], placement)
        assert e.value.status == 1
        assert e.value.failed[0][0] == bad.folder and "stdout.log" in str(e.value)
        assert "no Ray cluster answers at '127.0.0.1:9'" in \
            (tmp_path / "bad" / "stdout.log").read_text()
        assert runner.read_result(good.folder)["result"]["iterations"] == 2
        assert runner.read_result(bad.folder) is None


def test_bad_grids_and_placements_are_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="task: must be one of"):
        Run(str(tmp_path / "x"), "os.system")
    with pytest.raises(ValueError, match="two runs share a folder"):
        run_grid([bilevel_run(tmp_path / "x", 0), bilevel_run(tmp_path / "x", 1)], Placement())
    assert not (tmp_path / "x").exists()
    with pytest.raises(ValueError, match=r"--jobs: must be an integer >= 1, got 0"):
        Placement(jobs=0)
    with pytest.raises(ValueError, match=r"--cpus-per-run: must be > 0, got -1"):
        Placement(cpus_per_run=-1)
    assert Placement(ray_address="127.0.0.1:6379").ray
    # a spec names its task by name: another name is refused, nothing imported
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"task": "os:system", "folder": str(tmp_path / "y")}))
    assert runner.main([str(spec)]) == 2 and not (tmp_path / "y").exists()


def test_a_run_stopped_by_a_signal_stops_the_grid(tmp_path, monkeypatch):
    # the first run stops early (as a SIGTERM makes it); the second never starts
    from bilevel_torchrl.experiments import tasks

    calls = []

    def stopped(**kw):
        calls.append(kw["folder"])
        raise tasks.RunStopped(f"{kw['folder']}: stopped at outer iteration 1")

    monkeypatch.setattr(tasks, "bilevel", stopped)
    first, second = bilevel_run(tmp_path / "a", 0), bilevel_run(tmp_path / "b", 1)
    with pytest.raises(GridError) as e:
        run_grid([first, second], Placement())
    assert calls == [first.folder] and "stopped at outer iteration 1" in str(e.value)
    assert runner.read_result(first.folder) is None and not os.path.exists(second.folder)
    # a local process's run says so by its exit status, and its runner starts no other
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(first.spec("local")))
    assert runner.main([str(spec)]) == runner.STOPPED


def test_a_run_stopped_before_its_first_checkpoint_starts_again(tmp_path):
    # what a stop during the warm-up leaves: a summary of no iteration, no checkpoint
    run = bilevel_run(tmp_path / "a", 0)
    os.makedirs(os.path.join(run.folder, "tb"))
    with open(os.path.join(run.folder, "summary.json"), "w") as f:
        json.dump({"iterations": 0, "stopped_early": True, "partial": None}, f)
    (rec,) = run_grid([run], Placement()).values()
    assert rec["result"]["iterations"] == 2 and rec["result"]["resumed_from"] is None


def test_a_run_finished_under_an_edited_config_file_is_refused_not_reused(tmp_path):
    # the same arguments name a config file; once that file changes they are another run
    import shutil

    configs = tmp_path / "configs"
    shutil.copytree(os.path.join(ROOT, "configs"), configs)
    run = Run(str(tmp_path / "a"), "bilevel", {"config_name": "smoke", "overrides": [
        *FAST, "trainer.seed=0"], "config_dir": str(configs)}, {"seed": 0})
    (rec,) = run_grid([run], Placement()).values()
    first = runner.read_result(run.folder)
    assert rec["digest"] == first["digest"] and len(first["digest"]) == 16
    (again,) = run_grid([run], Placement()).values()  # unchanged: read back, not run again
    assert again == first
    text = (configs / "smoke.yaml").read_text()
    (configs / "smoke.yaml").write_text(text.replace("\nppo:\n", "\nppo:\n  lr: 1.0e-4\n", 1))
    for placement in (Placement(), Placement(jobs=2)):
        with pytest.raises(runner.GridConfigError) as e:
            run_grid([run], placement)
        assert e.value.failed[0][0] == run.folder and "another config" in e.value.failed[0][1]
    assert runner.read_result(run.folder) == first  # the finished run is left as it was
    # a spec run by hand is refused the same way, before any work
    spec = run.spec("local")
    spec["digest"] = "0" * 16
    with pytest.raises(runner.StaleResult, match="another config"):
        runner.execute(spec)


def test_a_run_an_experiments_csv_records_is_not_run_again_and_its_row_is_kept(tmp_path,
                                                                              capsys):
    # the same run in another folder (another machine) has the same digest: the folder is
    # where a run keeps its files, not what it computes
    from bilevel_torchrl.experiments.cells import kept_rows

    here = [bilevel_run(tmp_path / "here" / f"s{s}", s) for s in (0, 1)]
    digests = {r["labels"]["seed"]: r["digest"] for r in run_grid(here, Placement()).values()}
    assert len(set(digests.values())) == 2  # the seed is part of the config
    rows = [{"seed": "0", "config_digest": digests[0], "J": "1.5"},
            {"seed": "1", "config_digest": "", "J": "2.5"}]  # no digest: records no run
    there = [bilevel_run(tmp_path / "there" / f"s{s}", s) for s in (0, 1)]
    capsys.readouterr()
    got = run_grid(there, Placement(), recorded=runner.recorded_in(rows, ["seed"]))
    assert "2 runs: 0 done before, 1 recorded, 1 to run" in capsys.readouterr().out
    assert list(got) == [there[1].folder] and not os.path.exists(there[0].folder)
    assert got[there[1].folder]["digest"] == digests[1]
    # a row recorded under another config is no record of this one: the run runs
    stale = [{"seed": "0", "config_digest": "0" * 16}]
    got = run_grid(there, Placement(), recorded=runner.recorded_in(stale, ["seed"]))
    assert got[there[0].folder]["digest"] == digests[0]
    # a folder finished under an edited config stops the grid, even where a CSV records the run
    edited = [bilevel_run(r.folder, s, more=["upper.lambda_cost=0.6"]) for s, r in enumerate(there)]
    edited_digests = [tasks.check_bilevel(r.folder, **r.kwargs) for r in edited]
    for r in there:  # as if the config file had changed under the same arguments
        rec = json.loads((pathlib.Path(r.folder) / "run_result.json").read_text())
        rec["kwargs"] = edited[there.index(r)].kwargs
        (pathlib.Path(r.folder) / "run_result.json").write_text(json.dumps(rec))
    records = [{"seed": str(s), "config_digest": d} for s, d in enumerate(edited_digests)]
    with pytest.raises(runner.GridConfigError, match="under another config"):
        run_grid(edited, Placement(), recorded=runner.recorded_in(records, ["seed"]))
    # a rerun's rows replace its own runs' rows and keep the others
    assert kept_rows(rows, [{"seed": 1, "J": 9.0}], ["seed"]) == rows[:1]
