"""Field validators of the typed configs.

Each returns the normalised value or raises ``ValueError`` whose message starts
with the field's full name and ends with the offending value, so that a bad
config fails before any work starts.
"""

from __future__ import annotations

import math
from numbers import Real
from typing import Any


def real(name: str, value: Any, *, low: float | None = None, high: float | None = None,
         low_open: bool = False, high_open: bool = False) -> float:
    """A finite float within the given (closed unless ``*_open``) bounds; a side left open
    (None) is still bounded by :data:`MAX_REAL`."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name}: must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: must be finite, got {value}")
    if low is not None and (value <= low if low_open else value < low):
        raise ValueError(f"{name}: must be {'>' if low_open else '>='} {low}, got {value}")
    if high is not None and (value >= high if high_open else value > high):
        raise ValueError(f"{name}: must be {'<' if high_open else '<='} {high}, got {value}")
    if abs(value) > MAX_REAL:
        raise ValueError(f"{name}: must be within +-{MAX_REAL:g}, got {value}")
    return value


def owned_real(owner: str, name: str, value: Any, **bounds) -> float:
    """:func:`real` of the field ``<owner>.<name>`` (a dataclass's own field)."""
    return real(f"{owner}.{name}", value, **bounds)


def owned_integer(owner: str, name: str, value: Any, low: int | None = None,
                  high: int | None = None) -> int:
    """:func:`integer` of the field ``<owner>.<name>``."""
    return integer(f"{owner}.{name}", value, low, MAX_COUNT if high is None else high)


def owned_choice(owner: str, name: str, value: Any, options: tuple[str, ...]) -> str:
    """:func:`choice` of the field ``<owner>.<name>``."""
    return choice(f"{owner}.{name}", value, options)


# The finite range of each kind of quantity a field holds: what a run on a real machine can
# use. A value beyond it (``1e308``, a width of a million) stops before any work; the run's
# memory, which several fields set together, is estimated and checked on top of these.
#: The largest count any field takes (frames, iterations, buffer sizes, seeds, ...): beyond it
#: no run on a real machine finishes.
MAX_COUNT = 10**9
#: The largest magnitude of any real field without a narrower range (coefficients, scales,
#: weights, costs): beyond it float32 losses and rewards overflow.
MAX_REAL = 1e6
#: The largest learning rate any optimizer takes (Adam above 1 only diverges).
MAX_LR = 1.0
#: A hidden layer's width, and the layers of one network.
MAX_WIDTH = 8192
MAX_LAYERS = 32
#: A batch's or minibatch's samples, a level buffer's entries.
MAX_BATCH = 2**20
#: Episodes behind one estimate (an evaluation, a J), optimizer epochs per update.
MAX_EPISODES = 10**6
MAX_EPOCHS = 10**4
#: CPUs or threads of one process or actor.
MAX_THREADS = 1024
#: Steps of one episode (an env's time limit, the outer horizon K), points of a grid axis.
MAX_STEPS = 10**6
MAX_GRID_AXIS = 1001


def integer(name: str, value: Any, low: int | None = None, high: int = MAX_COUNT) -> int:
    """An int (an integral float such as Hydra's ``1e5`` is accepted) in [``low``, ``high``]."""
    given = value
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name}: must be an integer, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"{name}: must be >= {low}, got {value}")
    if value > high:
        raise ValueError(f"{name}: must be <= {high}, got {given!r}")
    return value


def learning_rate(name: str, value: Any) -> float:
    """A learning rate: in (0, :data:`MAX_LR`]."""
    return real(name, value, low=0.0, low_open=True, high=MAX_LR)


def path(name: str, value: Any, *, what: str = "a path", optional: bool = True) -> str | None:
    """A path string: None or any string (empty: none given) when ``optional``, else a
    non-empty string."""
    if optional and (value is None or isinstance(value, str)):
        return value
    if not isinstance(value, str) or not value:
        raise ValueError(f"{name}: must be {what}, got {value!r}")
    return value


def boolean(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name}: must be true or false, got {value!r}")
    return value


def choice(name: str, value: Any, options: tuple[str, ...]) -> str:
    if value not in options:
        raise ValueError(f"{name}: must be one of {options}, got {value!r}")
    return value


def layers(name: str, value: Any) -> tuple[int, ...]:
    """Hidden-layer widths: a non-empty sequence of positive ints (see :data:`MAX_WIDTH`)."""
    try:
        widths = tuple(value)
    except TypeError:
        raise ValueError(f"{name}: must be a list of layer widths, got {value!r}") from None
    if not widths or any(isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in widths):
        raise ValueError(f"{name}: must be a non-empty list of positive ints, got {value!r}")
    if len(widths) > MAX_LAYERS or max(widths) > MAX_WIDTH:
        raise ValueError(f"{name}: at most {MAX_LAYERS} layers of at most {MAX_WIDTH} units "
                         f"each, got {value!r}")
    return widths


def device(name: str, value: Any) -> str:
    """"auto" (CUDA when present, else CPU) or a torch device string."""
    import torch

    if not isinstance(value, str):
        raise ValueError(f"{name}: must be a device string, got {value!r}")
    if value == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        dev = torch.device(value)
    except RuntimeError:
        raise ValueError(f"{name}: not a torch device, got {value!r}") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"{name}: this machine has no CUDA device (use cpu or auto), got "
                             f"{value!r}")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"{name}: this machine has {torch.cuda.device_count()} CUDA "
                             f"device(s), got {value!r}")
    return value
