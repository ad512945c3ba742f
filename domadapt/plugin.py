"""Everything a plugin package needs from domadapt, in one module: the public surface for third parties.

A plugin distribution (a method, a constraint loss, a data source, a transform, a task) imports from here, not from
domadapt's inner modules, which may move between versions::

    from domadapt.plugin import ConstraintLoss, bounded

    class TotalVariation(ConstraintLoss):
        needs = ("f_a", "f_b")
        ...

and registers its classes as entry points of its own ``pyproject.toml`` (see docs/plugins.md). Testing helpers
live in :mod:`domadapt.testing`.
"""

from __future__ import annotations

from .config import bounded
from .data.augmentations import Transform
from .data.base import SPLITS, DataSource, TensorImages, check_split
from .data.imageio import DepthNorm, read_image
from .errors import CheckpointError, DataError, DomadaptError, PluginError, RecipeError, RunDirError, TrainingError
from .hardware import Capability, cpu_info, cpu_summary, fused_conv, fused_conv_op, native_bf16
from .losses.base import ConstraintLoss
from .methods.base import (MODEL_RANGE, NONNEGATIVE, UNBOUNDED, Context, Method, TranslationContext, VisualRow,
                           check_domain)
from .registry import create, temporary
from .tasks import NATIVE, ReportFigure, ReportSection, Task, TaskEnv, TaskResult

__all__ = [
    # extension points
    "ConstraintLoss", "DataSource", "Method", "Context", "TranslationContext", "Task", "TaskEnv", "TaskResult",
    "Transform",
    # what they use
    "bounded", "TensorImages", "SPLITS", "check_split", "read_image", "DepthNorm", "VisualRow", "MODEL_RANGE",
    "NONNEGATIVE", "UNBOUNDED", "check_domain", "ReportSection", "ReportFigure", "NATIVE",
    # what this machine offers the fast paths
    "Capability", "cpu_info", "cpu_summary", "native_bf16", "fused_conv", "fused_conv_op",
    # building and testing
    "create", "temporary",
    # errors
    "DomadaptError", "RecipeError", "DataError", "PluginError", "CheckpointError", "TrainingError", "RunDirError",
]
