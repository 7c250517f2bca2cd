"""A run folder written by the code before the package's layers (commit 1cdcb69: checkpoint
format 2, the former key names upper.start_target and upper.inner_frames in its config)
resumes and evaluates with today's code, and the resumed run gives the numbers of an
uninterrupted run of today's code: the layering changed no result."""

import json
import os
import sys
import tarfile

import _script  # tests/_script.py: scripts as forked processes
import pytest

from bilevel_torchrl.checkpoint import load_checkpoint
from bilevel_torchrl.config import compose, load_config
from bilevel_torchrl.factory import make_trainer

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# scripts/train_bilevel.py --config-name smoke inner=analytic trainer.outer_iterations=2
#   trainer.progress=false trainer.tensorboard=false  (at commit 1cdcb69)
# (the run folder as a tar file: the repository tracks no checkpoints of its own)
TAR = os.path.join(ROOT, "tests", "data", "run_1cdcb69.tar")
OVER = ["inner=analytic", "trainer.progress=false", "trainer.tensorboard=false"]


def _run(cfg, resume=None):
    tr = make_trainer(cfg, resume=resume)
    try:
        return tr, tr.run()
    finally:
        tr.close()


def old_run(tmp_path) -> str:
    with tarfile.open(TAR) as t:
        t.extractall(tmp_path, filter="data")
    return str(tmp_path / "run_1cdcb69")


def test_the_old_checkpoint_holds_the_former_key_names(tmp_path):
    state = load_checkpoint(os.path.join(old_run(tmp_path), "checkpoints", "ckpt_00000002.pt"))
    assert state["iteration"] == 2
    assert {"start_target", "inner_frames"} <= set(state["config"]["upper"])


def test_an_old_run_resumes_to_the_numbers_of_an_uninterrupted_run(tmp_path):
    old = old_run(tmp_path)
    cfg = load_config(compose("smoke", OVER + [f"run_dir={old}", "trainer.outer_iterations=3"]))
    tr, resumed = _run(cfg, resume=old)
    assert tr.resumed_from.endswith("ckpt_00000002.pt") and tr.iteration == 3
    new = load_config(compose("smoke", OVER + [f"run_dir={tmp_path / 'new'}",
                                               "trainer.outer_iterations=3"]))
    _, fresh = _run(new)
    keys = ("episode_return", "J_mean", "J_final", "cost_mean", "oracle_W_star")
    got = [[h[k] for k in keys] for h in resumed]
    want = [[h[k] for k in keys] for h in fresh]
    # The old run's two iterations were computed on another machine, whose BLAS took other
    # code paths (float32 sums in another order): the closed-form analytic lane then differs
    # in the last bits of float32 (seen: 2.4e-7 relative), never more. 1e-5 relative is about
    # 80 float32 ulps: room for that rounding, and far below any change of the arithmetic a
    # new version of the code could make (the layering's promise: no result changed).
    assert len(got) == len(want) == 3
    for i, (g, w) in enumerate(zip(got, want, strict=True)):
        assert g == pytest.approx(w, rel=1e-5, abs=1e-6), (i, keys)


def test_evaluate_reads_an_old_run(tmp_path):
    r = _script.run([sys.executable, os.path.join(ROOT, "scripts", "evaluate.py"), old_run(tmp_path),
                     "--json", "--no-plot"], cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["iteration"] == 2 and "FutureWarning" not in r.stderr
