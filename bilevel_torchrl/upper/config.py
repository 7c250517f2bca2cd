"""The upper MDP's typed config (seed 000's M_U): shifts, K, lambda_cost, N, resets.

Every field is checked in ``__post_init__``; a bad value raises ``ValueError``
naming the field and the value, before anything is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .._validate import MAX_STEPS
from .._validate import owned_choice as _choice
from .._validate import owned_integer as _int
from .._validate import owned_real as _real
from ..objective import OBJECTIVES

#: What an evaluation episode contributes to J (``UpperConfig.j_estimator``).
J_ESTIMATORS = ("undiscounted", "discounted")
#: What the lower level does at an upper reset (``UpperConfig.inner_reset``).
INNER_RESETS = ("none", "per_episode")
#: Observation features after the configuration (``UpperConfig.features``).
FEATURES = ("time", "return", "frames_trained")
#: The largest ``UpperConfig.lambda_cost`` (see its field doc).
LAMBDA_COST_MAX = 1e6


def _vector(owner: str, name: str, value, low=None, high=None, size: int | None = None,
            positive: bool = False) -> tuple[float, ...]:
    """A tuple of finite floats, each in ``[low[i], high[i]]`` when given (``size`` entries)."""
    where = f"{owner}.{name}"
    if isinstance(value, str) or not hasattr(value, "__len__"):
        raise ValueError(f"{where}: must be a list of numbers, got {value!r}")
    if size is not None and len(value) != size:
        raise ValueError(f"{where}: must have {size} entries (one per configuration dimension), "
                         f"got {len(value)}: {list(value)!r}")
    if len(value) == 0:
        raise ValueError(f"{where}: needs at least one entry, got {list(value)!r}")
    out = []
    for i, x in enumerate(value):
        kw = {} if low is None else {"low": low[i], "high": high[i]}
        if positive:
            kw = {"low": 0.0, "low_open": True}
        out.append(_real(owner, f"{name}[{i}]", x, **kw))
    return tuple(out)


def _point(owner: str, name: str, value, bound: float) -> tuple[float, float]:
    where = f"{owner}.{name}"
    try:
        x, y = value
    except (TypeError, ValueError):
        raise ValueError(f"{where}: must be a pair (x, y), got {value!r}") from None
    x = _real(owner, f"{name}[0]", x, low=-bound, high=bound)
    y = _real(owner, f"{name}[1]", y, low=-bound, high=bound)
    return (x, y)



@dataclass
class UpperConfig:
    """The upper-level MDP (seed 000's M_U) over a box of configurations: Reacher's targets
    by default, any d-dimensional box with ``low`` / ``high``."""

    max_shift: Any = 0.05
    """Bound of each component of the action (dx, dy), in m; a list gives one bound per
    configuration dimension (in each dimension's units). A float or a list (typed ``Any``
    for OmegaConf, which has no unions of a number and a list; checked here). At most the
    box's width in each dimension (a larger shift moves no further)."""

    horizon: int = 10
    """K: outer steps per outer episode."""

    lambda_cost: float = 0.1
    """Weight of the change cost C = lambda_cost * ||(dx, dy)||_2; at most
    ``LAMBDA_COST_MAX`` (1e6: far above any J this project measures, and below where the
    upper rewards overflow float32)."""

    reset_mode: str = "fixed"
    """Reset configuration: "fixed" (``start_config``) or "uniform" over the box."""

    start_config: tuple[float, ...] | None = None
    """Reset configuration for ``reset_mode="fixed"`` (d numbers); must lie in the box.
    null: the box's center ((0, 0) on Reacher's target box). Formerly ``start_target``."""

    bounds: float = 0.25
    """Targets live in [-bounds, bounds]^2 (seed 000: 0.25), unless ``low`` / ``high`` give
    another box."""

    low: tuple[float, ...] | None = None
    """Lower bounds of a d-dimensional configuration box (with ``high``); null: Reacher's
    target box [-bounds, bounds]^2."""

    high: tuple[float, ...] | None = None
    """Upper bounds of the configuration box (d numbers, each above its ``low``)."""

    cost_weights: tuple[float, ...] | None = None
    """Per-dimension weights w of the change cost lambda_cost * ||w * delta||_2 (d numbers
    >= 0), putting the dimensions' units on one scale; null: w = 1."""

    objective: str = "cooperative"
    """"cooperative": R = J - C; "adversarial": R = -J - C (the configurator hurts the agent)."""

    upper_discount: float = 0.9
    """The seed's upper-level discount lambda: the weight of later outer steps in the
    configurator's return sum_k lambda^k R_k (GAE's gamma in PPO; not GAE's lambda)."""

    phase_frames: int = 1000
    """N: inner frames per lane of the inner phase that follows each configuration change
    (formerly ``inner_frames``)."""

    features: tuple[str, ...] = ()
    """Extra observation features after the configuration: "time" (fraction of the K steps
    done), "return" (J of the current configuration) and/or "frames_trained" (the learner's
    state in the continual case: log(1 + F / (K N)) for the F inner frames per lane it has
    trained on since the run's start, or since the episode's start with ``inner_reset:
    per_episode``; K N is one outer episode's inner frames)."""

    j_estimator: str = "undiscounted"
    """What an inner evaluation episode contributes to J: "undiscounted" (its return, the
    sum of its rewards) or "discounted" (sum_t gamma^t r_t with the inner ``sac.gamma``:
    seed 000's J = mu0^T V, the discounted value from the start-state distribution,
    estimated by the episodes). Closed-form lanes (inner kind analytic, tabular) keep
    their own J."""

    inner_reset: str = "none"
    """What the lower level does at each upper reset: "none" (the inner learner carries on:
    the continual, non-stationary case) or "per_episode" (each lane group reloads the state
    it had when built, a fresh learner or the ``inner_init`` one, so that J depends only on
    the configuration sequence, as in seed 000)."""

    #: What the other fields are checked against: judged first when a config has bad
    #: fields (``_structured.build``).
    CONTEXT_FIELDS = ("low", "high")

    def __post_init__(self):
        o = "UpperConfig"
        self.horizon = _int(o, "horizon", self.horizon, 1, MAX_STEPS)
        self.lambda_cost = _real(o, "lambda_cost", self.lambda_cost, low=0.0,
                                 high=LAMBDA_COST_MAX)
        self.reset_mode = _choice(o, "reset_mode", self.reset_mode, ("fixed", "uniform"))
        self.bounds = _real(o, "bounds", self.bounds, low=0.0, low_open=True)
        if (self.low is None) != (self.high is None):
            raise ValueError(f"{o}.low, {o}.high: give both or neither, got low={self.low!r}, "
                             f"high={self.high!r}")
        if self.low is None:
            d = 2
            if self.start_config is None:
                self.start_config = (0.0, 0.0)
            self.start_config = _point(o, "start_config", self.start_config, self.bounds)
        else:
            self.low = _vector(o, "low", self.low)
            d = len(self.low)
            self.high = _vector(o, "high", self.high, size=d)
            for i, (a, b) in enumerate(zip(self.low, self.high, strict=True)):
                if not a < b:
                    raise ValueError(f"{o}.high[{i}]: must be > low[{i}] = {a}, got {b}")
            if self.start_config is None:
                self.start_config = tuple((a + b) / 2 for a, b in zip(self.low, self.high, strict=True))
            self.start_config = _vector(o, "start_config", self.start_config, self.low,
                                        self.high, size=d)
        if isinstance(self.max_shift, int | float) and not isinstance(self.max_shift, bool):
            self.max_shift = _real(o, "max_shift", self.max_shift, low=0.0, low_open=True)
        else:
            self.max_shift = _vector(o, "max_shift", self.max_shift, size=d, positive=True)
        lows = self.low if self.low is not None else (-self.bounds,) * d
        highs = self.high if self.high is not None else (self.bounds,) * d
        shifts = (self.max_shift,) * d if isinstance(self.max_shift, float) else self.max_shift
        for i, (m, a, b) in enumerate(zip(shifts, lows, highs, strict=True)):
            if m > b - a:
                where = "max_shift" if isinstance(self.max_shift, float) else f"max_shift[{i}]"
                box = "upper.low/upper.high" if self.low is not None else "upper.bounds"
                raise ValueError(f"{o}.{where}: must be at most the box's width {b - a:g} "
                                 f"(dimension {i}, from {box}), got {m:g}")
        if self.cost_weights is not None:
            self.cost_weights = _vector(o, "cost_weights", self.cost_weights, [0.0] * d,
                                        [float("inf")] * d, size=d)
        self.objective = _choice(o, "objective", self.objective, OBJECTIVES)
        self.upper_discount = _real(o, "upper_discount", self.upper_discount, low=0.0, high=1.0,
                                    high_open=True)
        self.phase_frames = _int(o, "phase_frames", self.phase_frames, 0)
        if isinstance(self.features, str):
            raise ValueError(f"{o}.features: must be a tuple of names, got {self.features!r}")
        feats = tuple(self.features)
        for f in feats:
            _choice(o, "features", f, FEATURES)
        if len(set(feats)) != len(feats):
            raise ValueError(f"{o}.features: names must not repeat, got {feats!r}")
        self.features = feats
        self.j_estimator = _choice(o, "j_estimator", self.j_estimator, J_ESTIMATORS)
        self.inner_reset = _choice(o, "inner_reset", self.inner_reset, INNER_RESETS)
