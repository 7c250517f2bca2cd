"""Interval estimates of a score over seeds, from rliable (Agarwal et al., NeurIPS 2021).

The interquartile mean (IQM: the mean of the middle 50% of runs) with a 95% percentile
bootstrap confidence interval over runs. The bootstrap draws from a fixed seed, so a table
renders the same interval every time from the same CSV.
"""

from __future__ import annotations

import functools

import numpy as np

REPS = 2000      # bootstrap replications: rliable's default of 50 000 takes about half a
                 # minute here (arch resamples in Python). On the main job's ten final-evaluation
                 # scores, seeds 0-4 of the bootstrap at 2 000 put each end within 0.01 of the
                 # 50 000-draw interval (seed 0, the one used: within 0.002).
SEED = 0


@functools.lru_cache(maxsize=256)
def _iqm_ci(x: tuple[float, ...], reps: int, seed: int) -> tuple[float, float, float]:
    import warnings

    from rliable import library as rly
    from rliable import metrics

    # rliable 1.2's StratifiedBootstrap draws its resamples from NumPy's global generator
    # (update_indices calls np.random.choice), whatever random_state says: seed that one, and
    # give the caller's state back.
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():  # arch: RandomState will give way to Generator
            warnings.simplefilter("ignore", FutureWarning)
            point, ci = rly.get_interval_estimates(
                {"x": np.asarray(x).reshape(-1, 1)},
                lambda s: np.array([metrics.aggregate_iqm(s)]),
                reps=reps, random_state=np.random.RandomState(seed))
    finally:
        np.random.set_state(state)
    return float(point["x"][0]), float(ci["x"][0, 0]), float(ci["x"][1, 0])


def iqm_ci(xs, reps: int = REPS, seed: int = SEED) -> tuple[float, float, float]:
    """``(IQM, low, high)`` of the scores ``xs`` (one per run), the interval a 95% percentile
    bootstrap over runs (rliable's ``get_interval_estimates``)."""
    x = np.asarray(list(xs), dtype=float)
    if x.ndim != 1 or len(x) < 2 or not np.isfinite(x).all():
        raise ValueError(f"iqm_ci: needs two or more finite scores, got {x.tolist()}")
    return _iqm_ci(tuple(x.tolist()), reps, seed)


def iqm_text(xs, digits: int = 3) -> str:
    """``IQM [low, high]`` of ``xs`` as text, ``digits`` decimals."""
    m, lo, hi = iqm_ci(xs)
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
