"""Where a run's training log goes besides ``metrics.jsonl`` (``train.loggers``).

``jsonl`` is ``RUN/metrics.jsonl``, which the trainer always writes (the report and ``--resume`` read it).
``tensorboard`` also writes TensorBoard event files under ``RUN/tensorboard/``: every numeric value of each
``metrics.jsonl`` line as a scalar, each sample grid as an image and the resolved recipe as text. View them with
``tensorboard --logdir RUN/tensorboard`` (or the folder holding several runs).

Scalar tags are grouped by kind, so TensorBoard shows each group in its own section:

- ``loss/<term>``: the generator side's loss terms and their weighted sum (``loss/cycle_A``, ``loss/G_total``);
- ``D/<term>``: the discriminators' terms (``D/D_A``, ``D/D_place``);
- ``train/<name>``: the optimisation's state (``train/lr``, ``train/epoch``, ``train/pairs_per_s``).

:class:`RunLoggers` is a trainer callback (one of the standard ones): it opens its writer when the fit starts
(knowing then the step a resumed run starts from), logs every ``metrics.jsonl`` record and sample grid, and closes
when the loop is left. Used directly, it opens on construction; made with ``enabled=False`` every call does nothing.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable

from ..errors import RecipeError
from ..recipe import dump_recipe
from .callbacks import Callback

__all__ = ["RunLoggers", "scalar_tag", "TENSORBOARD_DIR"]

TENSORBOARD_DIR = "tensorboard"

# Values of a metrics.jsonl line that describe the optimisation rather than a loss term.
_TRAIN_KEYS = {"epoch", "lr", "pairs_per_s"}


def scalar_tag(key: str) -> str:
    """The TensorBoard tag of one ``metrics.jsonl`` value: ``train/…``, ``D/…`` or ``loss/…``."""
    if key in _TRAIN_KEYS:
        return f"train/{key}"
    if key.startswith("D_"):
        return f"D/{key}"
    return f"loss/{key}"


class RunLoggers(Callback):
    """The run's extra loggers: a TensorBoard ``SummaryWriter`` when ``names`` has ``tensorboard``.

    Args:
        run_dir: the run directory; events go to ``run_dir/tensorboard/``.
        names: ``train.loggers``; ``jsonl`` is the trainer's own ``metrics.jsonl`` and needs nothing here.
        start_step: the step training starts from (a resumed run's checkpoint step). Events of a resumed run are
            appended to the same folder, and those the earlier run logged after ``start_step`` (steps done again
            from the checkpoint) are dropped, so each step shows once. ``None``: not known yet; the writer opens
            when the fit starts (:meth:`on_fit_start`), from the step it starts at.
        enabled: False on processes that write no files: every call is then a no-op.

    Raises:
        RecipeError: naming ``train.loggers`` when ``tensorboard`` is asked for and cannot be imported.
    """

    def __init__(self, run_dir: str | Path, names: Iterable[str] = ("jsonl",), start_step: int | None = 0,
                 enabled: bool = True):
        self.run_dir = Path(run_dir)
        self.names = tuple(names)
        self.start_step = start_step or 0
        self.writer: Any = None
        self._wanted = enabled and "tensorboard" in self.names
        if self._wanted and start_step is not None:
            self.writer = self._summary_writer()

    @classmethod
    def for_recipe(cls, run_dir: str | Path, recipe: Any, start_step: int | None = 0, enabled: bool = True
                   ) -> "RunLoggers":
        """The loggers ``recipe.train.loggers`` names."""
        return cls(run_dir, recipe.train.loggers, start_step=start_step, enabled=enabled)

    @property
    def log_dir(self) -> Path:
        return self.run_dir / TENSORBOARD_DIR

    def _summary_writer(self) -> Any:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as exc:  # installed but broken (a protobuf it cannot use), or removed since the load
            reason = " ".join(str(exc).split())
            raise RecipeError(f"the tensorboard logger cannot be used: {reason}; pip install tensorboard, or "
                              f"remove it", "train.loggers") from None
        self.log_dir.mkdir(parents=True, exist_ok=True)
        # purge_step: TensorBoard hides the earlier events at steps >= it, the ones this run does again.
        purge = self.start_step + 1 if self.start_step > 0 else None
        return SummaryWriter(log_dir=str(self.log_dir), purge_step=purge, flush_secs=30)

    @property
    def enabled(self) -> bool:
        """Whether anything is written (a logger besides ``jsonl``, on the writing process)."""
        return self.writer is not None

    def scalars(self, step: int, record: dict[str, Any]) -> None:
        """Every finite numeric value of one ``metrics.jsonl`` record except ``step``, at ``step``."""
        if self.writer is None:
            return
        for key, value in record.items():
            if key == "step" or isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            if not math.isfinite(value):
                continue
            self.writer.add_scalar(scalar_tag(str(key)), float(value), global_step=step)

    def image(self, step: int, png_path: str | Path, tag: str = "samples") -> None:
        """The sample grid written to ``png_path`` (RGB, height x width x 3, uint8), at ``step``."""
        if self.writer is None:
            return
        import numpy as np
        from PIL import Image

        with Image.open(png_path) as im:
            pixels = np.asarray(im.convert("RGB"), dtype=np.uint8)
        self.writer.add_image(tag, pixels, global_step=step, dataformats="HWC")
        self.writer.flush()

    def recipe_text(self, text: str, step: int | None = None) -> None:
        """The resolved recipe (its YAML) as a text summary ``recipe``, in a code block; at ``step`` (default: the
        start step), so a resumed run records the recipe it went on with."""
        if self.writer is None:
            return
        fence = "```"
        while fence in text:
            fence += "`"
        self.writer.add_text("recipe", f"{fence}yaml\n{text.rstrip()}\n{fence}",
                             global_step=self.start_step if step is None else step)

    def flush(self) -> None:
        if self.writer is not None:
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    # ------------------------------------------------------------------------------- as a trainer callback
    def on_fit_start(self, trainer: Any, step: int) -> None:
        if self._wanted and self.writer is None:
            self.start_step = step
            self.writer = self._summary_writer()
        self.recipe_text(dump_recipe(trainer.recipe))

    def on_record(self, trainer: Any, step: int, record: dict[str, Any]) -> None:
        self.scalars(step, record)

    def on_sample(self, trainer: Any, step: int, grid: Path) -> None:
        self.image(step, grid)

    def on_close(self, trainer: Any) -> None:
        self.close()

    def __enter__(self) -> "RunLoggers":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
