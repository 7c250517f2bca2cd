"""Interval estimates of a score over seeds, from rliable (Agarwal et al., NeurIPS 2021).

The interquartile mean (IQM: the mean of the middle 50% of runs), the median and the mean,
each with a 95% stratified bootstrap confidence interval over runs (one task: the strata are
the runs), the probability of improvement of one method over another with its CI, and
performance profiles. The bootstrap draws from a fixed seed, so a table renders the same
interval every time from the same CSV. :func:`summarize` is the one summary of every
experiment script and of ``scripts/report.py``.
"""

from __future__ import annotations

import contextlib
import functools

import numpy as np

REPS = 2000      # bootstrap replications: rliable's default of 50 000 takes about half a
                 # minute here (arch resamples in Python). On the main job's ten final-evaluation
                 # scores, seeds 0-4 of the bootstrap at 2 000 put each end within 0.01 of the
                 # 50 000-draw interval (seed 0, the one used: within 0.002).
SEED = 0


@contextlib.contextmanager
def _seeded(seed: int):
    """rliable 1.2's bootstraps draw their resamples from NumPy's global generator
    (update_indices calls np.random.choice), whatever random_state says: seed that one, and
    give the caller's state back; arch's FutureWarning (RandomState will give way to
    Generator) kept out."""
    import warnings

    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        np.random.set_state(state)


def _estimates(data: dict, func, reps: int, seed: int) -> tuple[dict, dict]:
    """rliable's ``get_interval_estimates`` of ``func`` over ``data``, its draws seeded."""
    from rliable import library as rly

    with _seeded(seed):
        return rly.get_interval_estimates(data, func, reps=reps,
                                          random_state=np.random.RandomState(seed))


def iqm(s: np.ndarray) -> float:
    """rliable's ``aggregate_iqm`` (scipy's ``trim_mean`` at 25%: the mean of the sorted
    scores without the lowest and highest ``int(n / 4)``), computed without scipy's
    per-call argument checks, which cost 90% of a bootstrap's time here; tests/test_intervals.py
    shows it equal to rliable's."""
    x = np.sort(np.asarray(s, dtype=float).ravel())
    cut = int(0.25 * len(x))
    return float(x[cut:len(x) - cut].mean())


def improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's ``probability_of_improvement`` for one task: the Mann-Whitney U statistic of
    X over Y (pairs with x > y, ties counted half) over the number of pairs, without scipy's
    per-call checks (the same number: tests/test_intervals.py)."""
    x, y = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    d = x[:, None] - y[None, :]
    return float(((d > 0).sum() + 0.5 * (d == 0).sum()) / d.size)


def _aggregates(s: np.ndarray) -> np.ndarray:
    """IQM (as :func:`iqm`), median and mean of one resample, from one sort. The median is
    over runs: rliable's aggregate_median is the median over tasks of each task's mean,
    which with one task is the mean."""
    x = np.sort(s.ravel())
    n = len(x)
    cut = int(0.25 * n)
    med = x[n // 2] if n % 2 else 0.5 * (x[n // 2 - 1] + x[n // 2])
    return np.array([x[cut:n - cut].mean(), med, x.mean()])


@functools.lru_cache(maxsize=512)
def _aggregate_cis(x: tuple[float, ...], reps: int, seed: int) -> tuple[tuple[float, ...], ...]:
    point, ci = _estimates({"x": np.asarray(x).reshape(-1, 1)}, _aggregates, reps, seed)
    return tuple((float(point["x"][i]), float(ci["x"][0, i]), float(ci["x"][1, i]))
                 for i in range(3))


def _poi(x, y) -> np.ndarray:
    return np.array([improvement(x, y)])


@functools.lru_cache(maxsize=512)
def _poi_ci(x: tuple[float, ...], y: tuple[float, ...], reps: int, seed: int
            ) -> tuple[float, float, float]:
    point, ci = _estimates({"p": [np.asarray(x).reshape(-1, 1), np.asarray(y).reshape(-1, 1)]},
                           _poi, reps, seed)
    return float(point["p"][0]), float(ci["p"][0, 0]), float(ci["p"][1, 0])


def _scores(xs, what: str = "scores") -> tuple[float, ...]:
    x = np.asarray([np.nan if v is None else v for v in xs], dtype=float)
    if x.ndim != 1 or len(x) < 2 or not np.isfinite(x).all():
        raise ValueError(f"{what}: needs two or more finite scores, got {x.tolist()}")
    return tuple(x.tolist())


def iqm_ci(xs, reps: int = REPS, seed: int = SEED) -> tuple[float, float, float]:
    """``(IQM, low, high)`` of the scores ``xs`` (one per run), the interval a 95% percentile
    bootstrap over runs (rliable's ``get_interval_estimates``)."""
    return _aggregate_cis(_scores(xs, "iqm_ci"), reps, seed)[0]


def improvement_ci(xs, ys, reps: int = REPS, seed: int = SEED) -> tuple[float, float, float]:
    """``(P(X > Y), low, high)``: rliable's probability of improvement of the runs ``xs`` over
    the runs ``ys`` (the Mann-Whitney U statistic over all pairs, ties counted half), its 95%
    interval a bootstrap of each side's runs. X "beats" Y only where ``low > 0.5``."""
    return _poi_ci(_scores(xs, "improvement_ci"), _scores(ys, "improvement_ci"), reps, seed)


#: The columns of :func:`summarize`'s rows, after the group's keys.
COLUMNS = ("n", "iqm", "iqm_low", "iqm_high", "median", "median_low", "median_high", "mean",
           "mean_low", "mean_high", "poi", "poi_low", "poi_high", "baseline")


def summarize(scores: dict, baseline: str | None = None, reps: int = REPS, seed: int = SEED
              ) -> list[dict]:
    """One row per method of ``scores`` (method -> one score per run; None, NaN and inf left
    out): ``n``, IQM, median and mean with their 95% stratified bootstrap CIs, and, against
    ``baseline`` (a key of ``scores``), the probability of improvement with its CI (empty for
    the baseline itself, and where either side has fewer than two runs). A method with one
    run has its value and no interval; with none, only ``n = 0``."""
    rows = []
    base = _finite(scores.get(baseline, ())) if baseline is not None else ()
    for method, xs in scores.items():
        x = _finite(xs)
        row = {"method": method, "n": len(x), "baseline": baseline or ""}
        if len(x) >= 2:
            for name, (m, lo, hi) in zip(("iqm", "median", "mean"),
                                         _aggregate_cis(x, reps, seed), strict=True):
                row.update({name: m, f"{name}_low": lo, f"{name}_high": hi})
        elif len(x) == 1:
            row.update({"iqm": x[0], "median": x[0], "mean": x[0]})
        if method != baseline and len(x) >= 2 and len(base) >= 2:
            row.update(dict(zip(("poi", "poi_low", "poi_high"), _poi_ci(x, base, reps, seed),
                                strict=True)))
        rows.append({k: row.get(k, "") for k in ("method", *COLUMNS)})
    return rows


def summarize_rows(rows: list[dict], metrics, by=(), baseline: str | None = None,
                   method: str = "method", reps: int = REPS, seed: int = SEED) -> list[dict]:
    """:func:`summarize` of per-run ``rows`` (one per run: its labels and its scores): one row
    per group of ``by`` (in first-seen order), metric of ``metrics`` and method (the
    ``method`` column, first-seen order), with the group's labels, ``metric``, ``method`` and
    :data:`COLUMNS`. The probability of improvement is each method's against ``baseline``
    within the same group and metric."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in by), []).append(r)
    out = []
    for key, rs in groups.items():
        for m in metrics:
            scores: dict[str, list] = {}
            for r in rs:
                scores.setdefault(r[method], []).append(r.get(m))
            base = baseline if baseline in scores else None
            for row in summarize(scores, baseline=base, reps=reps, seed=seed):
                out.append({**dict(zip(by, key, strict=True)), "metric": m, **row})
    return out


def ci_text(row: dict, digits: int = 3, key: str = "iqm") -> str:
    """``IQM [low, high]`` of a :func:`summarize` row (its ``key``: iqm, median, mean, poi),
    the value alone where the row has no interval, "-" where it has no value."""
    v = row.get(key, "")
    if v in ("", None):
        return "-"
    lo, hi = row.get(f"{key}_low", ""), row.get(f"{key}_high", "")
    f = lambda x: f"{float(x):.{digits}f}"  # noqa: E731
    return f(v) if lo in ("", None) else f"{f(v)} [{f(lo)}, {f(hi)}]"


def _finite(xs) -> tuple[float, ...]:
    x = np.asarray([np.nan if v is None or v == "" else float(v) for v in xs], dtype=float)
    return tuple(x[np.isfinite(x)].tolist())


PROFILE_RUNS = 3  # runs a method needs to be drawn in a performance profile


def performance_profile(scores: dict, path: str, xlabel: str, title: str,
                        reps: int = REPS, seed: int = SEED) -> str | None:
    """rliable's performance profile of ``scores`` (method -> one score per run): the share of
    runs above each threshold tau, with its 95% bootstrap band, written to ``path``; the
    methods with :data:`PROFILE_RUNS` runs or more (none: nothing written, None returned)."""
    from rliable import library as rly
    from rliable import plot_utils

    from ..plotting import pyplot, save_figure

    data = {m: np.asarray(x).reshape(-1, 1) for m, x in
            ((m, _finite(xs)) for m, xs in scores.items()) if len(x) >= PROFILE_RUNS}
    if not data:
        return None
    lo = min(float(v.min()) for v in data.values())
    hi = max(float(v.max()) for v in data.values())
    pad = 0.05 * (hi - lo or 1.0)
    taus = np.linspace(lo - pad, hi + pad, 101)
    with _seeded(seed):
        profiles, cis = rly.create_performance_profile(data, taus, reps=reps)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    plot_utils.plot_performance_profiles(profiles, taus, performance_profile_cis=cis, ax=ax,
                                         xlabel=xlabel, ylabel="fraction of runs with score > tau")
    ax.set_title(f"{title} (n = {', '.join(f'{m} {len(v)}' for m, v in data.items())})",
                 fontsize=9)
    ax.legend(fontsize=7, loc="lower left")  # the lines carry their method's name
    fig.tight_layout()
    return save_figure(fig, path)


def iqm_text(xs, digits: int = 3) -> str:
    """``IQM [low, high]`` of ``xs`` as text, ``digits`` decimals."""
    m, lo, hi = iqm_ci(xs)
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
