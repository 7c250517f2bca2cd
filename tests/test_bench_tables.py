"""The benchmark scripts' CSVs and the docs' tables rendered from them: the rows a small run
writes, and the renderers' ratios against the rows (an independent computation)."""

import csv
import os
import sys

import _script  # tests/_script.py: scripts as forked processes
import pytest

from bilevel_torchrl.experiments import bench_tables as bt

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_bench_tabular_writes_every_row_and_the_table_quotes_them(tmp_path):
    out = tmp_path / "t.csv"
    r = _script.run([sys.executable, os.path.join(ROOT, "scripts", "bench_tabular.py"),
                     "--m", "8", "--S", "8", "--iters", "3", "--csv", str(out)], cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = _read(out)
    assert [r["level"] for r in rows].count("lower") == 5 and len(rows) == 11
    assert all(r["m"] == "8" and r["iters"] == "3" for r in rows)
    for r in rows:  # each speed-up is its level's loop time over its own
        if r["speedup"]:
            base = next(b for b in rows if b["level"] == r["level"] and not b["speedup"])
            assert float(r["speedup"]) == pytest.approx(float(base["seconds"]) /
                                                        float(r["seconds"]))
        if r["max_abs_err"]:
            assert float(r["max_abs_err"]) < 1e-4  # every implementation agrees with the loop
    table = bt.tabular_table([rows])
    assert len(table) == 12 and table[1][-1] == "1.0x (the loop)"
    assert table[2][-1] == f"{float(rows[1]['speedup']):.1f}x"


def test_the_env_and_scaling_renderers_take_their_ratios_from_the_rows():
    envs = [dict(section="single", num_envs="1", system="Reacher-v5", steps_per_s="1000"),
            dict(section="single", num_envs="1", system="ConfigurableReacher",
                 steps_per_s="1250")]
    for n, g, r, c in ((1, 800, 200, 100), (4, 900, 450, 300)):
        envs += [dict(section="batched", num_envs=str(n), system=s, steps_per_s=str(v))
                 for s, v in (("gym vector", g), ("TorchRL rollout", r), ("collector", c))]
    single = bt.envs_single_table([envs])
    assert single[2][1] == "1250" and single[2][2].startswith("1.25x as fast (-20.0%")
    batched = bt.envs_batched_table([envs])
    assert batched[1] == ["1", "800", "200", "4.00", "100", "8.00"]
    assert batched[2][3:6] == ["2.00", "300", "3.00"]
    rows = [dict(label="L", section="variant", variant="serial G=1", build_s="0.1", wall_s="20",
                 steps_per_s="2", steady_steps_per_s="2.5", S="0.9", ref_iteration="31"),
            dict(label="L", section="variant", variant="ray G=2", build_s="5", wall_s="12",
                 steps_per_s="3", steady_steps_per_s="4", S="", ref_iteration="")]
    t = bt.scaling_variants_table("L")([rows])
    assert t[1][-1] == "0.900 (31)" and t[2][4] == "1.50x / 1.60x" and t[2][-1] == "-"
