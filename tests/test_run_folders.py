"""A run folder is the user's data: one run per folder, one writer, never overwritten by a
second run or a sweep job; resume=DIR continues in DIR; each as a user does it, through
scripts/train_bilevel.py."""

import hashlib
import json
import os
import signal
import sys
import time

import _script  # tests/_script.py: scripts as forked processes
import pytest
import torch

from bilevel_torchrl.checkpoint import list_checkpoints, load_latest, save_run_checkpoint
from bilevel_torchrl.trainer.run_folder import RunFolderError, claim

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAIN = os.path.join(ROOT, "scripts", "train_bilevel.py")
FAST = ["--config-name", "smoke", "inner=analytic", "trainer.progress=false",
        "trainer.figure_every=0"]


def train(*args, cwd=ROOT):
    return _script.run([sys.executable, TRAIN, *FAST, *args], cwd=cwd)


def digest(folder) -> dict:
    out = {}
    for d, _, fs in os.walk(folder):
        for f in fs:
            p = os.path.join(d, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def test_a_second_run_into_a_folder_that_holds_a_run_stops_before_any_work(tmp_path):
    run = tmp_path / "run"
    assert train(f"run_dir={run}").returncode == 0
    before = digest(run)
    r = train(f"run_dir={run}", "upper.lambda_cost=3")
    assert r.returncode == 2
    assert f"run_dir: {run} already holds a run; continue it with resume={run}" in r.stderr
    assert "Traceback" not in r.stderr
    after = {k: v for k, v in digest(run).items() if k != ".lock"}
    assert after == {k: v for k, v in before.items() if k != ".lock"}  # nothing written
    # overwrite=true clears it: one run, the new one
    assert train(f"run_dir={run}", "upper.lambda_cost=3", "overwrite=true").returncode == 0
    state = load_latest(str(run))[0]
    assert state["config"]["upper"]["lambda_cost"] == 3.0 and state["iteration"] == 2
    assert len(os.listdir(run / "tb" / "outer")) == 1  # one run's events


def test_an_unnamed_run_folder_is_the_first_free_one(tmp_path):
    for _ in range(2):
        assert train(cwd=tmp_path).returncode == 0
    assert sorted(os.listdir(tmp_path / "runs")) == ["smoke", "smoke_1"]
    r = train(cwd=tmp_path)
    assert f"run folder: {os.path.join('runs', 'smoke_2')}" in r.stdout
    for name in ("smoke", "smoke_1", "smoke_2"):
        assert load_latest(str(tmp_path / "runs" / name))[0]["iteration"] == 2


def test_a_sweep_gives_each_job_its_own_folder(tmp_path):
    sweep = tmp_path / "sweep"
    r = _script.run([sys.executable, TRAIN, "-m", *FAST, f"run_dir={sweep}",
                     "upper.lambda_cost=0,25", "trainer.seed=0,1"], cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    jobs = sorted(p for p in os.listdir(sweep) if os.path.isdir(sweep / p))
    assert len(jobs) == 4
    seen = set()
    for j in jobs:
        state = load_latest(str(sweep / j))[0]
        c = state["config"]
        seen.add((c["upper"]["lambda_cost"], c["trainer"]["seed"]))
        assert f"upper.lambda_cost={c['upper']['lambda_cost']:g}" in j
        assert len(os.listdir(sweep / j / "tb" / "outer")) == 1
    assert seen == {(0.0, 0), (0.0, 1), (25.0, 0), (25.0, 1)}


def test_a_second_process_on_a_run_folder_stops_naming_the_holder(tmp_path):
    run = tmp_path / "run"
    first = _script.popen([sys.executable, TRAIN, *FAST, f"run_dir={run}",
                           "trainer.outer_iterations=100000"], cwd=ROOT)
    try:
        t0 = time.time()
        while not list_checkpoints(str(run)):
            assert time.time() - t0 < 60 and first.poll() is None
            time.sleep(0.05)
        r = train(f"run_dir={run}", f"resume={run}")
        assert r.returncode == 2
        assert f"run_dir: {run} is in use by process {first.pid}" in r.stderr
    finally:
        first.kill()
        first.wait()
    # the lock of the killed process is taken over by a resume
    done = load_latest(str(run))[0]["iteration"]
    r = train(f"resume={run}", f"trainer.outer_iterations={done + 1}")
    assert r.returncode == 0, r.stderr[-2000:]
    assert load_latest(str(run))[0]["iteration"] == done + 1


def test_resume_continues_in_its_folder_and_refuses_another_named_one(tmp_path):
    run, other = tmp_path / "run", tmp_path / "other"
    assert train(f"run_dir={run}").returncode == 0
    # another run_dir on the command line: one line, nothing written anywhere
    r = train(f"run_dir={other}", f"resume={run}", "trainer.outer_iterations=3")
    assert r.returncode == 2 and "a resumed run goes on in its own folder" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not other.exists()
    # the config's run_dir (not named) does not matter: the run goes on in its folder
    r = train(f"resume={run}", "trainer.outer_iterations=3")
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"run folder: {run}" in r.stdout
    assert load_latest(str(run))[0]["iteration"] == 3


def test_summary_json_is_strict_json(tmp_path):
    run = tmp_path / "run"
    assert train(f"run_dir={run}").returncode == 0

    def refuse(x):
        raise ValueError(f"not strict JSON: {x}")

    summary = json.loads((run / "summary.json").read_text(), parse_constant=refuse)
    assert summary["iterations"] == 2


def test_pruning_keeps_the_checkpoint_just_written(tmp_path):
    run = str(tmp_path)
    os.makedirs(os.path.join(run, "checkpoints"))
    foreign = os.path.join(run, "checkpoints", "ckpt_00000009.pt")
    torch.save({}, foreign)  # sorts after the run's own
    path = save_run_checkpoint({"i": 1}, run, 1, keep=1)
    assert os.path.exists(path)


def test_claim_errors_name_the_folder(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(RunFolderError, match=f"run_dir: {f} is a file"):
        claim(str(f))
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(RunFolderError, match="cannot write to"):
            claim(str(ro / "run"))
    lock = claim(str(tmp_path / "a"))
    with pytest.raises(RunFolderError, match=f"in use by process {os.getpid()}"):
        claim(str(tmp_path / "a"))
    lock.release()
    claim(str(tmp_path / "a")).release()


def test_a_killed_holders_lock_is_taken_over(tmp_path):
    run = tmp_path / "run"
    child = os.fork()
    if child == 0:
        claim(str(run))
        time.sleep(60)
        os._exit(0)
    t0 = time.time()
    while not (run / ".lock").exists() or not (run / ".lock").read_text().strip():
        assert time.time() - t0 < 10
        time.sleep(0.01)
    with pytest.raises(RunFolderError, match=f"in use by process {child}"):
        claim(str(run))
    os.kill(child, signal.SIGKILL)
    os.waitpid(child, 0)
    claim(str(run)).release()


SAC = os.path.join(ROOT, "scripts", "train_sac.py")


def train_sac(*args):
    return _script.run([sys.executable, SAC, "--config-name", "sac_smoke", "train.progress=false",
                        *args], cwd=ROOT)


def test_train_sac_keeps_one_run_per_folder_and_checks_its_resume(tmp_path):
    run = tmp_path / "sac"
    assert train_sac(f"run_dir={run}").returncode == 0
    before = (run / "ckpt.pt").read_bytes()
    r = train_sac(f"run_dir={run}")
    assert r.returncode == 2 and "continue it with train.resume=auto" in r.stderr
    assert (run / "ckpt.pt").read_bytes() == before
    # a resume that changes a fixed field lists each, with both values, before any work
    r = train_sac(f"run_dir={run}", "train.resume=auto", "sac.gamma=0.9", "sac.batch_size=32",
                  "train.total_frames=800")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "sac.gamma: 0.99 in the checkpoint, 0.9 requested" in r.stderr
    assert "sac.batch_size: 64 in the checkpoint, 32 requested" in r.stderr
    assert (run / "ckpt.pt").read_bytes() == before
    r = train_sac(f"run_dir={run}", "train.resume=auto", "train.total_frames=600")
    assert r.returncode == 0 and "resumed from" in r.stdout


def test_train_sac_refuses_a_resume_it_cannot_read(tmp_path):
    bilevel = tmp_path / "bilevel"
    assert train(f"run_dir={bilevel}").returncode == 0
    ckpt = load_latest(str(bilevel))[1]
    for resume, said in ((ckpt, "is not a train_sac.py checkpoint"),
                         (str(tmp_path / "none.pt"), "no checkpoint file at")):
        r = train_sac(f"run_dir={tmp_path / 'new'}", f"train.resume={resume}")
        assert r.returncode == 2 and said in r.stderr and "Traceback" not in r.stderr


@pytest.fixture
def small_disk(tmp_path):
    """A 900 kB tmpfs (skipped where this process cannot mount one)."""
    import subprocess

    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=900k", "tmpfs", str(mnt)],
                       capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    yield mnt
    subprocess.run(["umount", str(mnt)], capture_output=True)


def test_a_full_disk_is_one_line_naming_the_file_and_the_last_good_checkpoint(small_disk):
    run = small_disk / "run"
    r = train(f"run_dir={run}", "trainer.outer_iterations=30")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    last = load_latest(str(run))[1]
    assert "No space left on device" in lines[0]
    assert f"the last good checkpoint is {last}" in lines[0]
    # every lane-group file left belongs to a checkpoint that was written
    tags = {os.path.basename(c)[len("ckpt_"):-3] for c in list_checkpoints(str(run))}
    groups = {f.rsplit("_", 1)[-1][:-3] for f in os.listdir(run / "groups")}
    assert groups <= tags


@pytest.mark.parametrize("over,said", [
    (["device=cuda"], "device: this machine has no CUDA device"),
    (["upper.lambda_cost=1e308"], "upper.lambda_cost: must be <= 1000000.0"),
    (["upper.max_shift=1e30"], "upper.max_shift: must be within +-1e+06, got 1e+30"),
    (["upper.max_shift=30"], "upper.max_shift: must be at most the box's width 0.5"),
])
def test_absurd_values_stop_before_any_work(tmp_path, over, said):
    if over == ["device=cuda"] and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    run = tmp_path / "run"
    r = train(f"run_dir={run}", *over)
    assert r.returncode == 2 and said in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not run.exists()


def test_a_run_dir_name_too_long_is_one_clear_error(tmp_path):
    run = tmp_path / ("x" * 300)
    r = train(f"run_dir={run}")
    assert r.returncode == 2 and "cannot write to" in r.stderr and "Traceback" not in r.stderr


def test_a_run_cut_before_its_first_checkpoint_is_started_again(tmp_path):
    run = tmp_path / "run"
    (run / "tb" / "outer").mkdir(parents=True)
    (run / "tb" / "outer" / "events.out.tfevents.1.x").write_text("old events")
    r = train(f"run_dir={run}")
    assert r.returncode == 0, r.stderr[-2000:]
    assert not (run / "tb" / "outer" / "events.out.tfevents.1.x").exists()  # not mixed in
    assert load_latest(str(run))[0]["iteration"] == 2


@pytest.mark.parametrize("where", ["checkpoints/my_model.pth", "tb/notes.txt", "groups/g.pt"])
def test_a_users_files_in_a_runs_folders_are_never_removed(tmp_path, where):
    # a fresh folder holding only a user's files where a run writes: refused, nothing touched
    run = tmp_path / "run"
    (run / where).parent.mkdir(parents=True)
    (run / where).write_text("mine")
    r = train(f"run_dir={run}")
    assert r.returncode == 2 and f"holds files a run does not write ({where})" in r.stderr
    assert (run / where).read_text() == "mine" and not (run / "summary.json").exists()


def test_overwrite_removes_the_runs_own_files_only(tmp_path):
    run = tmp_path / "run"
    assert train(f"run_dir={run}").returncode == 0
    (run / "checkpoints" / "README.txt").write_text("mine")
    before = digest(run)
    r = train(f"run_dir={run}", "overwrite=true", "upper.lambda_cost=3")
    assert r.returncode == 2 and "checkpoints/README.txt" in r.stderr
    assert {k: v for k, v in digest(run).items() if k != ".lock"} == \
        {k: v for k, v in before.items() if k != ".lock"}
    os.unlink(run / "checkpoints" / "README.txt")
    assert train(f"run_dir={run}", "overwrite=true", "upper.lambda_cost=3").returncode == 0
    assert load_latest(str(run))[0]["config"]["upper"]["lambda_cost"] == 3.0


def test_train_sac_never_removes_a_users_files(tmp_path):
    run = tmp_path / "sac"
    (run / "policies").mkdir(parents=True)
    (run / "policies" / "keep.txt").write_text("mine")
    r = _script.run([sys.executable, os.path.join(ROOT, "scripts", "train_sac.py"),
                     "--config-name", "sac_smoke", f"run_dir={run}", "train.progress=false"],
                    cwd=ROOT)
    assert r.returncode == 2 and "policies/keep.txt" in r.stderr, r.stderr[-2000:]
    assert (run / "policies" / "keep.txt").read_text() == "mine"


def test_resuming_from_an_older_checkpoint_of_a_folder_is_refused(tmp_path):
    run = tmp_path / "run"
    assert train(f"run_dir={run}", "trainer.outer_iterations=3").returncode == 0
    old = list_checkpoints(str(run))[0]
    before = digest(run)
    r = train(f"resume={old}", "trainer.outer_iterations=5")
    assert r.returncode == 2 and "is not the newest checkpoint of its run folder" in r.stderr
    assert {k: v for k, v in digest(run).items() if k != ".lock"} == \
        {k: v for k, v in before.items() if k != ".lock"}


def test_a_killed_runs_lock_file_does_not_make_its_folder_busy(tmp_path):
    from bilevel_torchrl.trainer.run_folder import next_free

    run = tmp_path / "x"
    run.mkdir()
    (run / ".lock").write_text("12345\n")  # left by a process that died before any work
    assert next_free(str(run)) == str(run)
    claim(str(run)).release()
    assert (run / ".lock").exists()  # the lock file stays; the flock is what holds


def test_a_resume_with_nothing_left_keeps_its_checkpoint_in_the_summary(tmp_path):
    run = tmp_path / "run"
    assert train(f"run_dir={run}").returncode == 0
    r = train(f"resume={run}")  # the 2 iterations are done: nothing to run
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["checkpoint"].endswith("ckpt_00000002.pt")
    assert summary["resumed_from"] == summary["checkpoint"]
