"""The task contract: a task head trained on encoded source data and evaluated on encoded target data.

A task is a plugin in the ``domadapt.tasks`` group. The core gives it a :class:`TaskEnv` (the trained method, the
two data sources, the device, a seed, the run directory) and gets back a :class:`TaskResult`: one row per
protocol (``source_only``, ``adapted``, ``target_only``, ...) of headline metrics for the paper-style table, and
full details (per-class figures, confusion matrices) for ``metrics.json``.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar

import torch
from rich.table import Table
from torch.utils.data import Dataset

from .data.base import TensorImages
from .data.transforms import prepare

__all__ = ["Task", "TaskEnv", "TaskResult", "PROTOCOL_TITLES"]

PROTOCOL_TITLES = {
    "source_only": "Source only",
    "adapted": "Adapted",
    "target_only": "Target only",
    "translated": "Translated",
}


@dataclass
class TaskEnv:
    """What a task gets from the core.

    Attributes:
        method: the trained invariance learner, in eval mode, on ``device``.
        method_name: its registered name (for the table's "adapted" row title).
        source, target: the data sources of domain A (labelled) and domain B.
        image_size, channels, interpolation: the recipe's image preparation.
        device: where to run.
        seed: the recipe's seed; a task seeds its own head from it.
        run_dir: where the task may write files (plots, features), or ``None``.
        autocast: a factory of the precision context to run nets under.
        precision: the run's resolved precision (``domadapt.train.precision.Precision``: ``dtype`` None for
            fp32, ``uses_scaler`` for CUDA fp16), for tasks that train heads under it; ``None`` means fp32.
        progress: a factory ``progress(description, total)`` returning a context manager with ``advance()``.
    """

    method: Any
    method_name: str
    source: Any
    target: Any
    image_size: int
    channels: int
    device: torch.device
    seed: int = 0
    interpolation: str = "bilinear"
    run_dir: Path | None = None
    autocast: Callable[[], Any] = contextlib.nullcontext
    precision: Any = None
    progress: Callable[[str, int], Any] | None = None
    batch_size: int = 256

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        return prepare(x, self.channels, self.image_size, self.interpolation)

    def raw(self, dataset: Dataset) -> tuple[torch.Tensor, torch.Tensor]:
        """All images of ``dataset`` prepared as the method sees them (resized, [-1, 1]) and their labels, on CPU."""
        if isinstance(dataset, TensorImages):
            images, labels = dataset.all()
            prepared = [self._prepare(chunk) for chunk in images.split(1024)]
            return (torch.cat(prepared) if prepared else images), labels.long()
        images, labels = [], []
        for i in range(len(dataset)):
            img, label = dataset[i]
            images.append(self._prepare(img))
            labels.append(label)
        return torch.stack(images), torch.as_tensor(labels, dtype=torch.long)

    @torch.no_grad()
    def encode(self, images: torch.Tensor, domain: str) -> torch.Tensor:
        """``method.encode`` over prepared images in batches; returns float32 on CPU."""
        out = []
        for chunk in images.split(self.batch_size):
            with self.autocast():
                out.append(self.method.encode(chunk.to(self.device), domain).float().cpu())
        return torch.cat(out) if out else images[:0]


@dataclass
class TaskResult:
    """A task's results.

    Attributes:
        task: the task name.
        rows: protocol -> headline metric name -> value (the table; values in percent where the paper's are).
            A metric ``name`` with a companion ``name_std`` (a mean over repeated heads and its standard
            deviation) prints as one column, ``mean ± std``.
        details: everything else worth keeping, JSON-serialisable.
        title: the table's title.
    """

    task: str
    rows: dict[str, dict[str, float]]
    details: dict[str, Any] = field(default_factory=dict)
    title: str = ""

    def table(self, method_name: str = "adapted") -> Table:
        columns: list[str] = []
        for metrics in self.rows.values():
            columns += [c for c in metrics if c not in columns]
        spread = {c for c in columns if f"{c}_std" in columns}
        columns = [c for c in columns if not (c.endswith("_std") and c[:-4] in spread)]

        def cell(metrics: dict[str, float], c: str) -> str:
            if c not in metrics:
                return "-"
            if c in spread and f"{c}_std" in metrics:
                return f"{metrics[c]:.1f} ± {metrics[f'{c}_std']:.1f}"
            return f"{metrics[c]:.1f}"
        table = Table(title=self.title or self.task)
        table.add_column("protocol")
        for c in columns:
            table.add_column(c, justify="right")
        for protocol, metrics in self.rows.items():
            name = PROTOCOL_TITLES.get(protocol, protocol)
            if protocol == "adapted":
                name = f"Adapted ({method_name})"
            table.add_row(name, *(cell(metrics, c) for c in columns))
        return table

    def to_dict(self) -> dict[str, Any]:
        return {"task": self.task, "title": self.title, "rows": self.rows, "details": self.details}


class Task:
    """Base class of the tasks: set ``Config`` (a dataclass of options) and implement :meth:`run`."""

    Config: ClassVar[type | None] = None

    def __init__(self, config: Any = None):
        self.config = config if config is not None or self.Config is None else self.Config()

    def run(self, env: TaskEnv) -> TaskResult:  # pragma: no cover - interface
        raise NotImplementedError
