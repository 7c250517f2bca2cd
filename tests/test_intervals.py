"""The summaries of bilevel_torchrl.experiments.intervals against rliable and scipy: the IQM and
the probability of improvement are rliable's numbers, the intervals rliable's bootstrap,
reproducible, and the rows group, order and leave out what they should."""

import numpy as np
import pytest
import scipy.stats
from rliable import metrics

from bilevel_torchrl.experiments import intervals as I


@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, 10, 13, 40])
def test_iqm_and_improvement_are_rliables(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        x = rng.normal(size=(n, 1)).round(1)  # rounded: ties happen
        y = rng.normal(0.3, 1.0, size=(n + 1, 1)).round(1)
        assert I.iqm(x) == pytest.approx(metrics.aggregate_iqm(x), abs=1e-12)
        assert I.improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y),
                                                    abs=1e-12)
    assert I.improvement(x, x) == 0.5


def test_summary_points_are_the_plain_statistics_and_the_intervals_hold_them():
    a = [0.9, 0.8, 1.0, 0.95, 0.7, 0.85, 0.9, 0.99, 1.02, 0.88]
    b = [0.5, 0.6, 0.7, 0.8, 0.9, 0.4, 0.6, 0.7, 0.5, 0.6]
    state = np.random.get_state()
    rows = {r["method"]: r for r in I.summarize({"a": a, "b": b, "one": [1.0], "none": [None]},
                                                baseline="b")}
    assert np.array_equal(np.random.get_state()[1], state[1])  # the caller's RNG untouched
    ra = rows["a"]
    assert ra["n"] == 10 and ra["baseline"] == "b"
    assert ra["iqm"] == pytest.approx(scipy.stats.trim_mean(a, 0.25))
    assert ra["median"] == pytest.approx(np.median(a)) and ra["mean"] == pytest.approx(np.mean(a))
    for k in ("iqm", "median", "mean", "poi"):
        assert ra[f"{k}_low"] <= ra[k] <= ra[f"{k}_high"]
    # P(a > b): the share of the 100 pairs that a wins, ties half
    wins = sum((x > y) + 0.5 * (x == y) for x in a for y in b) / 100
    assert ra["poi"] == pytest.approx(wins)
    assert rows["b"]["poi"] == ""  # the baseline against itself
    assert rows["one"]["iqm"] == 1.0 and rows["one"]["iqm_low"] == "" and rows["one"]["n"] == 1
    assert rows["none"]["n"] == 0 and rows["none"]["iqm"] == ""
    # the same data, the same interval; another bootstrap seed, another one
    again = I.summarize({"a": a, "b": b}, baseline="b")[0]
    assert (again["iqm_low"], again["iqm_high"]) == (ra["iqm_low"], ra["iqm_high"])
    other = I.summarize({"a": a}, seed=1)[0]
    assert (other["iqm_low"], other["iqm_high"]) != (ra["iqm_low"], ra["iqm_high"])


def test_summarize_rows_groups_by_labels_and_compares_within_a_group():
    rows = [{"lam": lam, "method": m, "seed": s, "S": base + 0.01 * s, "d": s}
            for lam, off in ((25.0, 0.0), (100.0, 0.5)) for m, base in (("ppo", 1.0 + off),
                                                                         ("oracle", 0.5 + off))
            for s in range(4)]
    out = I.summarize_rows(rows, ["S", "d"], by=("lam",), baseline="oracle")
    assert [(r["lam"], r["metric"], r["method"]) for r in out] == [
        (lam, k, m) for lam in (25.0, 100.0) for k in ("S", "d") for m in ("ppo", "oracle")]
    s25 = out[0]
    assert s25["iqm"] == pytest.approx(scipy.stats.trim_mean([1.0, 1.01, 1.02, 1.03], 0.25))
    assert s25["poi"] == 1.0  # every ppo run above every oracle run of its lambda
    assert out[2]["poi"] == 0.5  # d: the same seeds, ties throughout
    assert I.ci_text(s25, 2) == f"{s25['iqm']:.2f} [{s25['iqm_low']:.2f}, {s25['iqm_high']:.2f}]"
    assert I.ci_text(s25, 2, "poi").startswith("1.00 [")
    assert I.ci_text({"iqm": ""}) == "-"


def test_too_few_or_bad_scores_are_named():
    with pytest.raises(ValueError, match="iqm_ci: needs two or more finite scores"):
        I.iqm_ci([1.0])
    with pytest.raises(ValueError, match="improvement_ci: needs two or more finite scores"):
        I.improvement_ci([1.0, float("nan")], [1.0, 2.0])
    # a profile of fewer than three runs a method is not drawn
    assert I.performance_profile({"a": [1.0, 2.0]}, "/nonexistent/x.png", "S", "t") is None
