"""What the trainer calls at fixed points of a fit, for the layers above it to attach (the API attaches the live
report): the engine itself imports nothing above it.

A callback subclasses :class:`Callback` and overrides the hooks it needs; every hook has a no-op default and runs on
the writing process only (rank 0 of a data-parallel run). A hook must not raise for a reason of its own (a view
of the run must never cost the run): one that can fail catches its error and says so through the trainer's log.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["Callback"]


class Callback:
    """Hooks the :class:`~domadapt.train.trainer.Trainer` calls; each does nothing unless overridden."""

    def on_fit_start(self, trainer: Any, step: int) -> None:
        """Before the first step of this process's training (``step`` > 0 when the run resumed)."""

    def on_sample(self, trainer: Any, step: int, grid: Path) -> None:
        """After the sample grid of ``step`` was written at ``grid`` (every ``train.sample_every`` steps)."""

    def on_fit_end(self, trainer: Any, step: int) -> None:
        """After the last step, when training ended normally (the budget, early stopping or ``stop_at_step``)."""
