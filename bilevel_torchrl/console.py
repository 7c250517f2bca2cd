"""What the scripts print: TorchRL's INFO lines (``Initialized LazyTensorStorage ...``) stay
out of the console unless ``BILEVEL_LOG_LEVEL`` (DEBUG, INFO, WARNING, ...) asks for them."""

from __future__ import annotations

import logging
import os


def quiet_libraries(level: str | None = None) -> None:
    """Set TorchRL's logger to ``level`` (default: ``$BILEVEL_LOG_LEVEL``, else WARNING)."""
    name = (level or os.environ.get("BILEVEL_LOG_LEVEL") or "WARNING").upper()
    logging.getLogger("torchrl").setLevel(getattr(logging, name, logging.WARNING))
