"""The conformance kit: one call per extension point that checks a plugin against domadapt's contracts.

``check_method``, ``check_loss``, ``check_dataset``, ``check_task`` and ``check_transform`` each build the plugin
from a tiny configuration, run it on tiny data and check what the engine relies on. A check that fails raises
:class:`ConformanceError` (an ``AssertionError``, so pytest shows it as a failed test) naming the plugin and what
went wrong; one that passes returns a :class:`ConformanceResult` listing what it checked.

Each check is a module of its own (``check_transforms``, ``check_datasets``, ``check_methods``, ``check_losses``,
``check_tasks``, ``check_adaptations``; what they share is in ``check_common``); this module gathers them and is the list of
their contracts.

The tiny configuration is, in order: the ``options`` passed to the check, else the plugin's
``conformance_example(workdir)`` classmethod (a task's ``conformance_recipe(workdir)``), else the plugin's
defaults. ``workdir`` is an empty folder for files the example writes (a dataset's tiny copy of its published
layout); pytest's ``tmp_path`` is the natural one, and a fresh temporary folder is used when none is given.

What each check covers:

* every kind: the plugin is created through :func:`domadapt.registry.create`, the recipe's own config builder,
  and an unknown option is a :class:`~domadapt.errors.RecipeError` at its key path;
* ``check_transform``: a (C, H, W) image in [0, 1] comes back (C, H', W'), float32, in [0, 1], for C = 1 and 3
  and a non-square input; the input is not modified; the same seed gives the same output; no global random state
  (torch, Python, NumPy) is touched;
* ``check_dataset``: a description; ``num_classes`` and ``class_names`` agree; every split loads, is not empty,
  and its items are ``(image, target)`` with a floating (C, H, W) image in [0, 1] and a target that is a class id
  (within ``num_classes``, or -1), a tensor or a dict; ``target(i)``, where offered, equals the item's target;
  loading twice gives the same items; an unknown split is an error that names it;
* ``check_method``: the smallest usual image size its ``check_image_size`` accepts is found; seeded construction is
  deterministic; generator and discriminator nets are disjoint and own every trainable parameter; the context is
  lazy (no net runs before a tensor is read); every tensor of ``produces()`` is finite; gradients of the context
  tensors reach every generator net and no discriminator net; ``encode`` returns (N, ``encoded_channels()``, h, w)
  within the declared ``output_range``; ``visuals`` rows are image batches; the state dict survives a
  weights-only save and load into a differently seeded instance;
* ``check_loss``: a tiny recipe with a method that produces what the loss needs (the first registered one, or
  the one named) is accepted; the loss reads only the context tensors it declares; its terms are finite scalars;
  with the discriminators frozen (as in the generator step) its gradient reaches the generators and not the
  discriminators; its discriminator terms (``uses_discriminators``) train the discriminators only; it is
  deterministic under a seed; its extra state survives a weights-only checkpoint round trip; and a tiny run
  interrupted and resumed ends exactly where the uninterrupted run does;
* ``check_adaptation``: created as a recipe creates it (an unknown option refused), it trains a tiny split head
  (batch norm and dropout in it) through :func:`domadapt.adaptation.train_adapted_head` on two epochs of labelled
  source and unlabelled target batches; no parameter is in two optimiser groups; its predictor is a module in eval
  mode giving finite (N, classes) logits, and so is its source predictor on source images; its logged figures are
  floats averaged per epoch; the same seed gives the same predictor and logs in a fresh instance; its
  ``state_dict`` round-trips;
* ``check_task``: its tiny recipe is accepted and an unknown ``task`` option is refused at its key path; a tiny
  ``fit`` gives a :class:`~domadapt.tasks.TaskResult` whose rows are numbers, which ``metrics.json`` holds and
  which survives ``to_dict`` / ``from_dict``; its table renders; running the task again with the same seed gives
  the same rows; its report sections hold captioned PNG figures.
"""

from __future__ import annotations

from .check_adaptations import check_adaptation
from .check_common import IMAGE_SIZES, UNKNOWN_KEY, ConformanceError, ConformanceResult
from .check_losses import check_loss
from .check_methods import check_method
from .check_datasets import check_dataset
from .check_tasks import check_task
from .check_transforms import check_transform

__all__ = ["ConformanceError", "ConformanceResult", "check_method", "check_loss", "check_dataset", "check_task",
           "check_transform", "check_adaptation", "UNKNOWN_KEY", "IMAGE_SIZES"]
