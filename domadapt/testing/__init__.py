"""The testing kit for domadapt and its plugins: the conformance checks, a generated two-domain dataset and
tiny recipes.

* :func:`check_method`, :func:`check_loss`, :func:`check_dataset`, :func:`check_task`, :func:`check_transform`
  and :func:`check_adaptation` check a registered plugin against the engine's contracts (see
  :mod:`domadapt.testing.conformance`); installed with domadapt, this package is also a pytest plugin whose
  ``domadapt_kit`` fixture runs them in pytest's temporary folder (see :mod:`domadapt.testing.pytest_plugin`).
* :func:`tiny_recipe_data` is the plain data of a recipe that trains in about a second.
* :func:`report_figure_size` checks one figure of a task's report sections; :func:`saved_task_result` reads the
  task's result a finished run saved.
* :func:`ddp_fit_command` and :func:`ddp_fit` run ``domadapt fit`` in several CPU processes (DDP over gloo) through
  ``torch.distributed.run``, on a free local port.

``synthetic_shapes`` is generated data and is named as such: each image is a bright square or disc at a random
place (label 0 = square, 1 = disc). Domain ``A`` draws it light on dark; domain ``B`` draws the same kind of scene
inverted and blurred, a crude stand-in for a second sensing modality. It is not a real dataset.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Literal

import torch
import torch.nn.functional as F

from ..config import bounded
from ..data.base import DomainDataset, TensorImages, check_split
from ..errors import renamed_attribute
from ..examples import tiny_recipe_data
from .conformance import (ConformanceError, ConformanceResult, check_adaptation, check_dataset, check_loss,
                          check_method, check_task, check_transform)

__all__ = ["SyntheticShapes", "tiny_recipe_data", "report_figure_size", "saved_task_result", "ddp_fit_command",
           "ddp_fit", "DDP_ENV", "check_method", "check_loss", "check_dataset", "check_task", "check_transform",
           "check_adaptation", "ConformanceError", "ConformanceResult", "stop_after_head_checkpoint"]


class SyntheticShapes(DomainDataset):
    """Generated squares and discs; domain ``B`` is inverted and blurred (a synthetic stand-in, not real data)."""

    description = "generated squares and discs (synthetic; domain B inverted and blurred)"
    num_classes = 2
    class_names = ("square", "disc")

    @dataclass
    class Config:
        domain: Literal["A", "B"] = "A"
        size: int = bounded(16, min=8)
        count: int = bounded(32, min=1)
        channels: int = bounded(1, min=1, max=3)
        seed: int = 0

    def load(self, split: str) -> TensorImages:
        check_split(split, "synthetic_shapes")
        c = self.config
        g = torch.Generator().manual_seed(c.seed * 7919 + (0 if split == "train" else 1) + (0 if c.domain == "A"
                                                                                          else 104729))
        n, s = c.count, c.size
        labels = torch.randint(0, 2, (n,), generator=g)
        yy, xx = torch.meshgrid(torch.arange(s), torch.arange(s), indexing="ij")
        images = torch.zeros(n, 1, s, s)
        for i in range(n):
            r = int(torch.randint(s // 6, s // 3 + 1, (), generator=g))
            cy, cx = (int(v) for v in torch.randint(r, s - r, (2,), generator=g))
            if labels[i] == 0:
                mask = ((yy - cy).abs() <= r) & ((xx - cx).abs() <= r)
            else:
                mask = (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r
            images[i, 0] = mask.float() * (0.7 + 0.3 * torch.rand((), generator=g))
        images = images + 0.05 * torch.rand(images.shape, generator=g)
        if c.domain == "B":
            kernel = torch.ones(1, 1, 3, 3) / 9
            images = 1.0 - F.conv2d(images, kernel, padding=1)
        images = images.clamp(0, 1).expand(-1, c.channels, -1, -1).contiguous()
        return TensorImages(images, labels)


def saved_task_result(run_dir: Any) -> Any:
    """The :class:`~domadapt.tasks.TaskResult` a finished run saved in ``run_dir/metrics.json``."""
    from ..rundir import RunDir
    from ..tasks import TaskResult

    return TaskResult.from_dict(RunDir(run_dir).read_metrics())


#: The environment of :func:`ddp_fit`'s processes: one thread each (two processes share a 2-core machine).
DDP_ENV = {"OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def free_port() -> int:
    """A TCP port of 127.0.0.1 that is free when called."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ddp_fit_command(recipe_file: Any, out: Any, *extra: str, processes: int = 2, nnodes: int = 1,
                    node_rank: int = 0, port: int | None = None) -> list[str]:
    """The command line of ``domadapt fit RECIPE --out OUT --quiet EXTRA...`` in ``processes`` CPU processes
    (``torch.distributed.run`` on 127.0.0.1 and ``port``, default a port free when called). With ``nnodes`` above
    1 it is node ``node_rank``'s command of a multi-node run (every node's command needs the same ``port``)."""
    import sys

    nodes = [f"--nnodes={nnodes}", f"--node_rank={node_rank}"] if nnodes > 1 else []
    return [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={processes}", *nodes,
            "--master_addr=127.0.0.1", f"--master_port={port or free_port()}", "-m", "domadapt", "fit",
            str(recipe_file), "--out", str(out), "--quiet", *extra]


def ddp_fit(recipe_file: Any, out: Any, *extra: str, processes: int = 2, timeout: float = 300):
    """Runs :func:`ddp_fit_command` to its end with :data:`DDP_ENV`; fails (``AssertionError``, with the end of its
    output) unless it exits with 0. Returns the ``subprocess.CompletedProcess``."""
    import os
    import subprocess

    proc = subprocess.run(ddp_fit_command(recipe_file, out, *extra, processes=processes), capture_output=True,
                          text=True, env={**os.environ, **DDP_ENV}, timeout=timeout)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return proc


def stop_after_head_checkpoint(monkeypatch: Any, when: Callable[[Any], bool] = lambda training: True) -> None:
    """Make the next :meth:`HeadTraining.save_checkpoint <domadapt.head_training.HeadTraining.save_checkpoint>`
    for which ``when(training)`` holds write its checkpoint and then raise ``KeyboardInterrupt``, as a process
    killed right after a head's epoch; for tests of a task's head checkpoints (``monkeypatch``: pytest's)."""
    from domadapt.head_training import HeadTraining

    saved = HeadTraining.save_checkpoint

    def save_then_stop(self, *args, **kw):
        saved(self, *args, **kw)
        if when(self):
            monkeypatch.setattr(HeadTraining, "save_checkpoint", saved)
            raise KeyboardInterrupt

    monkeypatch.setattr(HeadTraining, "save_checkpoint", save_then_stop)


def report_figure_size(figure: Any) -> tuple[int, int]:
    """The (width, height) of a :class:`~domadapt.tasks.ReportFigure`'s image, failing unless it is a PNG with a
    caption (for a task's tests of its :meth:`~domadapt.tasks.Task.report_sections`)."""
    import io
    from pathlib import Path

    from PIL import Image

    assert figure.caption, "a report figure needs a caption"
    data = figure.png if figure.png is not None else Path(figure.path).read_bytes()
    with Image.open(io.BytesIO(data)) as im:
        assert im.format == "PNG", f"{figure.caption!r} is {im.format}, not PNG"
        return im.size

# Old name -> new name; the old one still imports, with a message.
_RENAMED = {"DataSource": "DomainDataset", "ConformanceReport": "ConformanceResult"}


def __getattr__(name: str):
    return renamed_attribute(__name__, globals(), _RENAMED, name)
