"""What the trainer calls at fixed points of a fit, for the layers above it to attach (the API attaches the live
report): the engine itself imports nothing above it.

A callback subclasses :class:`Callback` and overrides the hooks it needs; every hook has a no-op default. Hooks run
on the writing process only (rank 0 of a data-parallel run), unless the callback sets ``every_process``. A hook
must not raise for a reason of its own (a view of the run must never cost the run): one that can fail catches its
error and says so through the trainer's log. The exception is ``on_fit_start``, which may refuse the run with a
one-line :class:`~domadapt.errors.DomadaptError` (a logger the recipe asks for that cannot be used).

The trainer's standard callbacks (:func:`standard_callbacks`): stopping on SIGINT / SIGTERM
(:class:`~domadapt.train.signals.StopOnSignal`) and the recipe's ``train.loggers``
(:class:`~domadapt.train.loggers.RunLoggers`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["Callback", "standard_callbacks"]


class Callback:
    """Hooks the :class:`~domadapt.train.trainer.Trainer` calls; each does nothing unless overridden.

    Class attributes:
        every_process: called on every process of a data-parallel run, not only on the writing one (default
            ``False``).
    """

    every_process: bool = False

    def on_fit_start(self, trainer: Any, step: int) -> None:
        """Before the first step of this process's training (``step`` > 0 when the run resumed)."""

    def on_record(self, trainer: Any, step: int, record: dict[str, Any]) -> None:
        """After ``record`` (a line of ``metrics.jsonl``: the logged training terms, or a validation) was written
        at ``step``."""

    def on_sample(self, trainer: Any, step: int, grid: Path) -> None:
        """After the sample grid of ``step`` was written at ``grid`` (every ``train.sample_every`` steps)."""

    def stop_requested(self, trainer: Any) -> int | None:
        """After each step: a signal number when this callback asks the run to stop there (the trainer then
        writes a checkpoint and raises :class:`~domadapt.errors.Interrupted`), else ``None``."""
        return None

    def on_fit_end(self, trainer: Any, step: int) -> None:
        """After the last step, when training ended normally (the budget, early stopping or ``stop_at_step``)."""

    def on_close(self, trainer: Any) -> None:
        """When the training loop is left for any reason (an error or an interruption too): release what the
        callback holds."""


def standard_callbacks(recipe: Any, run_dir: str | Path) -> list[Callback]:
    """The callbacks every fit has unless its caller says otherwise: stopping on SIGINT / SIGTERM with a
    checkpoint, and the loggers ``recipe.train.loggers`` names (TensorBoard)."""
    from .loggers import RunLoggers
    from .signals import StopOnSignal

    return [StopOnSignal(), RunLoggers.for_recipe(run_dir, recipe)]
