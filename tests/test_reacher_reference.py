"""The Reacher flagship's numbers are unchanged under the same seed: seeded smoke runs of
every path of the 2-D target box (SAC + PPO, analytic PPO with uniform resets and noise, the
exact tabular grid oracle, random shifts against an adversarial objective) give the figures
that the 2-D-only code wrote in tests/data/reacher_reference.json (commit 120fdce, before the
upper level took d-dimensional configuration boxes)."""

import importlib.util
import json
import math
import os

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
_spec = importlib.util.spec_from_file_location(
    "make_reacher_reference", os.path.join(HERE, "data", "make_reacher_reference.py"))
ref_mod = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref_mod)

with open(os.path.join(HERE, "data", "reacher_reference.json")) as f:
    REFERENCE = json.load(f)


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_seeded_reacher_run_gives_the_reference_numbers(name):
    want = REFERENCE[name]
    assert want["overrides"] == ref_mod.RUNS[name]  # the same runs as the reference's
    got = ref_mod.run(want["overrides"])
    assert len(got) == len(want["history"])
    for i, (g, w) in enumerate(zip(got, want["history"], strict=True)):
        assert set(g) == set(w), (name, i)
        for k, val in w.items():
            if isinstance(val, float) and math.isnan(val):
                assert math.isnan(g[k]), (name, i, k)
            else:
                assert g[k] == pytest.approx(val, rel=1e-5, abs=1e-6), (name, i, k)
