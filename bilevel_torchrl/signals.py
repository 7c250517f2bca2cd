"""SIGINT and SIGTERM as a request to stop: the nested trainer's and train_sac.py's one hook."""

from __future__ import annotations

import os
import signal
from collections.abc import Callable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopHandlers:
    """While installed, SIGINT and SIGTERM call ``handler(signum)`` instead of ending the
    process, so that the work in progress ends at a clean point; :meth:`restore` puts the
    former handlers back. Off the main thread (where Python allows no handler) and off POSIX
    it installs nothing."""

    def __init__(self, handler: Callable[[int], None]):
        self.handler = handler
        self._old: dict = {}

    def install(self) -> StopHandlers:
        if os.name != "posix":
            return self
        try:
            for s in STOP_SIGNALS:
                self._old[s] = signal.signal(s, lambda signum, frame: self.handler(int(signum)))
        except ValueError:  # not the main thread
            self.restore()
        return self

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}
