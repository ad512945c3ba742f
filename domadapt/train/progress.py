"""The training progress bar: steps, ETA and the latest averaged losses, drawn with rich."""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
    TimeRemainingColumn

# The few terms worth a glance on one line; everything is in metrics.jsonl.
_SHOWN = ("G_total", "D_A", "D_B", "cycle_A", "domain_A", "ssim_disc_A", "triplet_divs_A", "D_app", "D_place",
          "reconstruction_all")


class TrainProgress:
    """A context manager around a rich ``Progress``; a no-op when disabled (other ranks, ``--quiet``)."""

    def __init__(self, total: int, completed: int = 0, enabled: bool = True, console: Console | None = None,
                 description: str = "training"):
        self.enabled = enabled
        self.total = total
        self.completed = completed
        self.description = description
        self.console = console
        self._progress: Progress | None = None
        self._task: Any = None

    def __enter__(self) -> "TrainProgress":
        if self.enabled:
            self._progress = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(), TextColumn("{task.fields[losses]}"),
                console=self.console, transient=False)
            self._progress.__enter__()
            self._task = self._progress.add_task(self.description, total=self.total, completed=self.completed,
                                                 losses="")
        return self

    def update(self, step: int, record: dict[str, Any] | None = None) -> None:
        if not self._progress:
            return
        fields = {}
        if record:
            fields["losses"] = " ".join(f"{k}={record[k]:.3f}" for k in _SHOWN if k in record)
        self._progress.update(self._task, completed=step, **fields)

    def advance(self, n: int = 1) -> None:
        if self._progress:
            self._progress.advance(self._task, n)

    def __exit__(self, *exc: Any) -> None:
        if self._progress:
            self._progress.__exit__(*exc)
