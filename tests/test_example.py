"""docs/extending.md's worked example as a user runs it, from the project's root with the
shipped scripts and no wrapper: InvertedPendulum-v5 with an inline space (pole mass and
gravity) from an out-of-tree config folder, a configurator of one's own from a plugin module,
a teacher beside it, a resume and robustness.py on both."""

import csv
import json
import os
import sys

import _script  # tests/_script.py: scripts as forked processes
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from bilevel_torchrl.dashboard import undocumented

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = ["--config-dir", "examples/pendulum/configs", "--config-name", "pendulum"]
PLUGIN = "examples.pendulum.direction_search"
# the example's config, made small for the suite: a 3 x 3 grid reference, 2 lanes of 2 steps
SMALL = ["trainer.warmup_frames=0", "upper.phase_frames=50", "sac.init_random_frames=50",
         "trainer.oracle_every=1", "trainer.oracle_grid=3", "trainer.lanes=2", "upper.horizon=2",
         "env.max_episode_steps=30", "trainer.progress=false"]


def script(name, *args, fork=True):
    return _script.run([sys.executable, os.path.join(ROOT, "scripts", name), *args],
                       capture_output=True, text=True, cwd=ROOT, timeout=600, fork=fork)


def ok(r):
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return r


def test_the_users_configurator_and_a_teacher_train_resume_and_are_judged(tmp_path):
    # one test (one worker): the runs feed each check below
    d = tmp_path
    ok(script("train_bilevel.py", *CONFIGS, *SMALL, "trainer.outer_iterations=1",
              f"run_dir={d / 'own'}", "+trainer.configurator_args.sigma=0.3"))
    ok(script("train_bilevel.py", *CONFIGS, *SMALL, "trainer.outer_iterations=2",
              f"resume={d / 'own'}", "+trainer.configurator_args.sigma=0.3"))
    ok(script("train_bilevel.py", *CONFIGS, *SMALL, "trainer.outer_iterations=2",
              "trainer.configurator=domain_randomization", "trainer.final_evaluation=false",
              f"run_dir={d / 'dr'}"))

    s = json.loads((d / "own" / "summary.json").read_text())
    assert s["iterations"] == 2 and s["resumed_from"].endswith("ckpt_00000001.pt")
    assert set(s["final"]) >= {"config_final/pole_mass", "config_final/gravity_z"}
    assert s["final_evaluation"] is not None
    acc = EventAccumulator(str(d / "own" / "tb" / "outer"))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert "outer/direction/best_return" in tags  # the plugin's own statistics
    assert undocumented(tags, "direction") == []

    out = d / "rob"
    r = script("robustness.py", str(d / "own"), str(d / "dr"), "--out", str(out),
               "--points", "4", "--episodes", "1")
    assert r.returncode == 2 and PLUGIN in r.stderr  # never imported from the checkpoint
    ok(script("robustness.py", str(d / "own"), str(d / "dr"), "--out", str(out),
              "--points", "4", "--episodes", "1", "--plugin", PLUGIN))
    rows = list(csv.DictReader(open(out / "robustness.csv")))
    assert {r["method"] for r in rows} == {"direction_search", "domain_randomization"}
    assert len(rows) == 2 * 4 * 4
    assert {r["env"] for r in rows} == {"pole_mass+gravity_z"}

# Under Ray: tests/test_ray.py::test_the_extending_example_runs_on_ray_with_its_plugin_in_every_actor
# (it joins that module's local Ray).
