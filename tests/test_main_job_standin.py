"""scripts/main_job_standin.py: the main job's PPO on the exact stand-in, its CSVs, and the
oracle's path there as the cost bands give it."""

import csv
import math
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import main_job_standin  # noqa: E402


def test_ppo_on_exact_j_never_beats_the_oracle_whose_path_is_the_cost_bands(tmp_path):
    assert main_job_standin.main(["--sigmas", "0", "--seeds", "0", "--out", str(tmp_path)]) == 0
    (row,) = list(csv.DictReader((tmp_path / "main_job_standin.csv").open()))
    assert float(row["final_S"]) <= 1.0 + 1e-6  # on exact J no plan beats the oracle's
    # at lambda_cost 25 the grid oracle moves twice along the diagonal (docs/cost_bands.csv)
    bands = [b for b in csv.DictReader(open(os.path.join(ROOT, "docs", "cost_bands.csv")))
             if float(b["lambda_low"]) <= 25.0 < float(b["lambda_high"])]
    assert len(bands) == 1 and int(bands[0]["moves"]) == 2
    assert float(row["oracle_plan_shift_distance"]) == pytest.approx(2 * math.sqrt(2) * 0.05,
                                                                     abs=1e-9)
    (s,) = list(csv.DictReader((tmp_path / "main_job_standin_summary.csv").open()))
    assert (s["method"], s["n"], float(s["iqm"])) == ("0.0", "1", float(row["final_S"]))
