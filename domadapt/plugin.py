"""Everything a plugin package needs from domadapt, in one module: the public surface for third parties.

A plugin distribution (a method, a constraint loss, a dataset, a transform, a task) imports from here, not from
domadapt's inner modules, which may move between versions::

    from domadapt.plugin import ConstraintLoss, bounded

    class TotalVariation(ConstraintLoss):
        needs = ("f_a", "f_b")
        ...

and registers its classes as entry points of its own ``pyproject.toml`` (see docs/plugins.md). Testing helpers
live in :mod:`domadapt.testing`. ``tests/test_layers.py`` fails when a shipped plugin's code imports anything
else from domadapt.
"""

from __future__ import annotations

from . import registry
from .config import bounded, build, show
from .data.augmentations import Transform
from .data.base import SPLITS, DomainDataset, TensorImages, check_split
from .data.image_folder import IMAGE_EXTENSIONS, list_images
from .data.imageio import READ_ERRORS, DepthNorm, ImageHeader, image_header, read_image
from .data.transforms import from_model_range, resize, resize_target
from .errors import (CheckpointError, DataError, DomadaptDeprecationWarning, DomadaptError, PluginError, RecipeError,
                     RunDirError, TrainingError, deprecated, renamed_attribute)
from .examples import tiny_recipe_data
from .hardware import Capability, cpu_info, cpu_summary, fused_conv, fused_conv_op, native_bf16, skip_unusable_triton
from .adaptation import (HEAD_ADAPTATION_PROTOCOLS, AdaptationLoop, GradientReverse, HeadAdaptation, HeadBatch,
                         HeadSpec, OptimizerGroup, check_adaptation_protocols, grad_reverse, resolve_adaptations,
                         split_head, train_adapted_head, probe_shape, adaptation_row)
from .head_training import HeadTraining
from .losses.base import ConstraintLoss
from .methods.base import (MODEL_RANGE, NONNEGATIVE, UNBOUNDED, Context, Method, TranslationContext, VisualRow,
                           check_domain, input_labels)
from .nets import InvariantModel, NLayerDiscriminator, ResnetGenerator, init_weights
from .nets.pretrained import find_pretrained_weights, pretrained_state_dict, quiet_partial_load
from .optim import make_adam
from .registry import PluginGroup, create, temporary
from .tasks import (NATIVE, PROTOCOL_TITLES, Batches, ReportFigure, ReportSection, Task, TaskEnv, TaskMemory,
                    TaskResult, dataset_targets)

__all__ = [
    # extension points
    "ConstraintLoss", "DomainDataset", "Method", "Context", "TranslationContext", "Task", "TaskEnv", "TaskResult",
    "Transform", "HeadAdaptation",
    # what they use: options, data and images
    "bounded", "build", "show", "TensorImages", "SPLITS", "check_split", "read_image", "image_header", "ImageHeader",
    "READ_ERRORS", "DepthNorm", "IMAGE_EXTENSIONS", "list_images", "resize", "resize_target", "from_model_range",
    # methods: the official networks, their outputs
    "ResnetGenerator", "NLayerDiscriminator", "InvariantModel", "init_weights", "VisualRow", "input_labels",
    "MODEL_RANGE", "NONNEGATIVE", "UNBOUNDED", "check_domain",
    # tasks: protocols, batches, report sections, training heads
    "NATIVE", "PROTOCOL_TITLES", "Batches", "dataset_targets", "ReportSection", "ReportFigure", "HeadTraining", "make_adam",
    "TaskMemory",
    # head adaptation: what a task gives an adapting head, and the training loop
    "HeadSpec", "HeadBatch", "OptimizerGroup", "split_head", "train_adapted_head", "AdaptationLoop",
    "resolve_adaptations", "check_adaptation_protocols", "HEAD_ADAPTATION_PROTOCOLS", "probe_shape", "adaptation_row",
    "GradientReverse", "grad_reverse",
    "find_pretrained_weights", "pretrained_state_dict", "quiet_partial_load",
    # what this machine offers the fast paths
    "Capability", "cpu_info", "cpu_summary", "native_bf16", "fused_conv", "fused_conv_op", "skip_unusable_triton",
    # plugins of other plugins (a task's descriptors), building and testing
    "registry", "create", "temporary", "PluginGroup", "tiny_recipe_data",
    # errors
    "DomadaptError", "RecipeError", "DataError", "PluginError", "CheckpointError", "TrainingError", "RunDirError",
    "DomadaptDeprecationWarning", "deprecated",
]

_RENAMED = {"DataSource": "DomainDataset"}  # old name -> new name; the old one still imports, with a message


def __getattr__(name: str):
    return renamed_attribute(__name__, globals(), _RENAMED, name)
