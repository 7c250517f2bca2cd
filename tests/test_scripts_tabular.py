"""The tabular demo script as a user runs it: tables, JSON and the picture."""

import json
import os
import sys

import _script  # tests/_script.py: scripts as forked processes

from bilevel_torchrl.tabular import bilevel_value_iteration, configurable_gridworld

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(*args):
    return _script.run([sys.executable, os.path.join(ROOT, "scripts", "bilevel_vi.py"), *args],
                          capture_output=True, text=True, check=True, cwd=ROOT)


def test_bilevel_vi_json_matches_the_library(tmp_path):
    out = json.loads(run("--json", "--out", str(tmp_path), "--cost", "0.2").stdout)
    png = tmp_path / "policy.png"
    assert out["picture"] == str(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    res = bilevel_value_iteration(configurable_gridworld(cost_per_move=0.2), tol=1e-12)
    rows = out["gridworld"]["configs"]
    assert len(rows) == 22
    names = ["stay", "up", "down", "left", "right"]
    for k, row in enumerate(rows):
        assert abs(row["J"] - float(res.lower.returns[k])) < 1e-9
        assert abs(row["W"] - float(res.upper.values[k])) < 1e-9
        assert row["theta"] == names[int(res.upper.policy[k])]
    assert len(out["random"]["configs"]) == 8


def test_bilevel_vi_tables_and_bad_argument(tmp_path):
    text = run("--out", str(tmp_path)).stdout
    assert "Configurable gridworld 5x5" in text and "Theta" in text
    assert "Random bi-level MDP" in text
    bad = _script.run([sys.executable, os.path.join(ROOT, "scripts", "bilevel_vi.py"),
                          "--lam", "1.5", "--out", str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 2 and "error: argument --lam: must be < 1.0, got 1.5" in bad.stderr
    assert "Traceback" not in bad.stderr
