"""Stopping a fit from outside: the first SIGINT (Ctrl-C) or SIGTERM asks the loop to stop after the step under
way, with a checkpoint; a second one interrupts at once. A trainer callback, installed on every process of a
data-parallel run (the trainer agrees the request across processes, so all of them write the same checkpoint).
"""

from __future__ import annotations

import signal
import threading
from typing import Any

from .callbacks import Callback

__all__ = ["StopOnSignal"]


class StopOnSignal(Callback):
    """Handles SIGINT and SIGTERM while the fit runs (from the main thread only: elsewhere Python cannot install
    handlers, and the callback does nothing); the previous handlers are restored when the loop is left."""

    every_process = True
    SIGNALS = ("SIGINT", "SIGTERM")

    def __init__(self):
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handle(self, signum, frame):
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def on_fit_start(self, trainer: Any, step: int) -> None:
        self.signum = None
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                num = getattr(signal, name, None)
                if num is not None:
                    self._old[num] = signal.signal(num, self._handle)

    def stop_requested(self, trainer: Any) -> int | None:
        return self.signum

    def on_close(self, trainer: Any) -> None:
        for num, old in self._old.items():
            signal.signal(num, old)
        self._old = {}
