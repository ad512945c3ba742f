"""The report while a run trains: refreshed at sample steps within a time budget."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

from ..train.callbacks import Callback
from . import write_report

__all__ = ["LiveReport"]


class LiveReport(Callback):
    """Refreshes ``run_dir/report.html`` (the self-reloading version) when asked, at most as often as keeps its
    cost within ``budget`` of the training time: after a refresh that took ``c`` seconds, the next waits until
    ``c / budget`` seconds have passed. A failing refresh is said once and never stops training.

    As a trainer callback (``train.report``; the API attaches it) it is asked at every sample grid."""

    def __init__(self, run_dir: str | Path, budget: float = 0.02, log: Callable[[str], Any] | None = None):
        self.run_dir = Path(run_dir)
        self.budget = budget
        self.log = log
        self.last_end: float | None = None
        self.last_cost = 0.0
        self.spent = 0.0
        self.refreshes = 0
        self.failed = False

    def on_sample(self, trainer: Any, step: int, grid: Path) -> None:
        self.refresh()

    def refresh(self) -> bool:
        """Write the report now if the budget allows; returns whether it was written."""
        if self.failed:
            return False
        now = time.perf_counter()
        if self.last_end is not None and now - self.last_end < self.last_cost / self.budget:
            return False
        try:
            write_report(self.run_dir, live=True)
        except Exception as exc:  # the report is a view of the run: it must never cost the run
            self.failed = True
            if self.log is not None:
                self.log(f"the live report could not be written ({type(exc).__name__}: {exc}); training goes on")
            return False
        end = time.perf_counter()
        self.last_cost, self.last_end = end - now, end
        self.spent += self.last_cost
        self.refreshes += 1
        return True
