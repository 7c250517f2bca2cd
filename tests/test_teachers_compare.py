"""scripts/teachers_compare.py's grid: each finished run judged on the held-out grid into
robustness.csv at once, with its config digest; a run the CSV holds is not run again, even
when its folder is gone (another machine), and a rerun with another method keeps the rows."""

import os
import shutil
import sys

from bilevel_torchrl.experiments.cells import read_csv

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import teachers_compare  # noqa: E402

TINY = ["trainer.outer_iterations=1", "trainer.lanes=2", "upper.horizon=2",
        "upper.phase_frames=50", "sac.actor_hidden=[32,32]", "sac.critic_hidden=[32,32]",
        "sac.batch_size=32", "sac.init_random_frames=50", "sac.frames_per_batch=50",
        "teacher.capacity=4", "trainer.tensorboard=false"]


def test_judged_runs_are_recorded_kept_and_not_run_again(tmp_path, capsys):
    runs, out = tmp_path / "runs", tmp_path / "out"

    def compare(*methods):
        capsys.readouterr()
        rc = teachers_compare.main(["--env", "reacher", "--methods", *methods, "--seeds", "0",
                                    "--points", "2", "--episodes", "1", "--runs", str(runs),
                                    "--out", str(out), "--", *TINY])
        assert rc == 0
        return capsys.readouterr().out

    compare("fixed", "domain_randomization")
    rows = read_csv(out / "reacher" / "robustness.csv")
    assert sorted({r["method"] for r in rows}) == ["domain_randomization", "fixed"]
    assert len(rows) == 2 * 4 and all(len(r["config_digest"]) == 16 for r in rows)
    first = (out / "reacher" / "robustness.csv").read_text()
    shutil.rmtree(runs)  # the CSV travels; the folders did not
    printed = compare("fixed", "domain_randomization")
    assert "2 runs: 0 done before, 2 recorded, 0 to run" in printed
    assert (out / "reacher" / "robustness.csv").read_text() == first and not runs.exists()
    compare("fixed", "plr")
    rows = read_csv(out / "reacher" / "robustness.csv")
    assert [r["method"] for r in rows[::4]] == ["fixed", "domain_randomization", "plr"]
    summary = read_csv(out / "reacher" / "robustness_summary.csv")
    assert [r["method"] for r in summary if r["metric"] == "mean_J"] == [
        "fixed", "domain_randomization", "plr"]
    assert all(r["n"] == "1" for r in summary)
    assert (out / "reacher" / "robustness_bars.png").exists()  # (a profile needs more seeds)
    assert (out / "reacher" / "robustness.png").exists()  # the median J over the (x, y) grid
