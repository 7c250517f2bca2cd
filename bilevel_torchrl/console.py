"""The scripts' console: TorchRL's INFO lines (``Initialized LazyTensorStorage ...``) stay
out of it unless ``BILEVEL_LOG_LEVEL`` (DEBUG, INFO, WARNING, ...) asks for them, and every
numeric command-line argument is bounded as a config field is (:func:`count`, :func:`real`),
so that a bad one stops with argparse's one line naming it (exit 2) before any work."""

from __future__ import annotations

import argparse
import logging
import os

from . import _validate


def count(low: int = 0, high: int = _validate.MAX_COUNT):
    """An argparse ``type``: an int in [``low``, ``high``]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in [{low}, {high}], got {value}")
        return value

    parse.__name__ = "count"
    return parse


def real(low: float = -_validate.MAX_REAL, high: float = _validate.MAX_REAL,
         high_open: bool = False):
    """An argparse ``type``: a finite float in [``low``, ``high``] (``high`` excluded with
    ``high_open``: a discount)."""
    def parse(text: str) -> float:
        try:
            return _validate.real("value", float(text), low=low, high=high, high_open=high_open)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err).removeprefix("value: ")) from None

    parse.__name__ = "real"
    return parse


def quiet_libraries(level: str | None = None) -> None:
    """Set TorchRL's logger to ``level`` (default: ``$BILEVEL_LOG_LEVEL``, else WARNING)."""
    name = (level or os.environ.get("BILEVEL_LOG_LEVEL") or "WARNING").upper()
    logging.getLogger("torchrl").setLevel(getattr(logging, name, logging.WARNING))


def path_arg(text: str) -> str:
    """An argparse ``type``: a non-empty path (an empty one names no folder: ``os.makedirs('')``
    fails)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must be a non-empty path, got {text!r}")
    return text
