"""Head adaptation: methods that adapt a task head while it trains, from labelled source and unlabelled target
batches (the ``domadapt.adaptations`` plugin group).

An invariance learner (MDI, CycleGAN, FDN) changes the images and leaves the task head alone; a head adaptation
method (DANN, ADDA, self-ensembling, ...) changes how the head trains: it reads the head's features and logits on
both domains and adds losses of its own, with its own networks (domain discriminators, a teacher, a target encoder)
and optimiser groups. The two compose: a task can train an adapting head on a learner's invariant images.

The contract, for a task that trains heads (the classification task's ``task.adaptation``):

* The task builds the head, a :class:`HeadSpec` (classes, its supervised loss, its optimiser) and the
  :class:`HeadTraining` of the head, then calls :func:`train_adapted_head` with a stream of :class:`HeadBatch`
  (a labelled source batch and an unlabelled target batch per step). The task never reads target labels.
* The method (:class:`HeadAdaptation`) is built from its recipe options (``Config``), then
  :meth:`~HeadAdaptation.setup` sees the head and one batch (to size its networks), :meth:`~HeadAdaptation.groups`
  names its optimiser groups (``"head"`` is the head's, made by the task's optimiser settings), and each step
  :meth:`~HeadAdaptation.losses` returns one loss per group (the same tensor for several groups is one backward
  pass; each loss updates only its groups' parameters), then :meth:`~HeadAdaptation.after_step` (a teacher's
  moving average). :meth:`~HeadAdaptation.predictor` is the network that is scored (the head, a teacher, a target
  encoder with the head's classifier).
* A method that reads features (``needs_features``) needs a head split as ``head(x) == head.classifier(
  head.features(x))`` (:func:`split_head` checks it); one that reads only logits works with any head. ``dense``
  says whether it applies to per-pixel outputs (segmentation).
* The method is a module: its networks and buffers are in its ``state_dict``, so a checkpoint of the head's
  training holds them; its randomness draws from ``HeadBatch.generator``, seeded by the task, so the same seed gives
  the same head.
* Data parallel: where the task's :class:`HeadTraining` trains over several processes (``data_parallel``), every
  process is handed the same full batches; :class:`AdaptationLoop` gives the method this process's share of each
  (``HeadTraining.shard``) and, as its ``generator``, one of the process's own, seeded from the head's seed, the
  process and the epoch (the task's generator, which orders the data, stays the same on every process); the
  gradients are summed over the processes and the logged figures averaged, each weighted by its share of the batch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Iterable, Literal

import torch
from torch import nn

from .errors import RecipeError

__all__ = ["HeadAdaptation", "HeadBatch", "HeadSpec", "OptimizerGroup", "split_head", "train_adapted_head",
           "AdaptationLoop", "check_adaptation_protocols", "HEAD_ADAPTATION_PROTOCOLS", "probe_shape",
           "adaptation_row",
           "GradientReverse", "grad_reverse", "resolve_adaptations"]


HEAD_ADAPTATION_PROTOCOLS = ("head_adaptation", "adapted_head_adaptation")  # the tasks' protocols of this kind


@dataclass
class HeadSpec:
    """What a task tells a head adaptation method about its head.

    Attributes:
        task: the task's plugin name (``"classification"``).
        num_classes: the number of classes (outputs per sample or per pixel).
        dense: whether the head's logits are per pixel, ``(N, K, H, W)``, rather than ``(N, K)``.
        supervised: the task's supervised loss, ``supervised(logits, labels)`` (cross-entropy for classification).
        optimizer: the task's optimiser for the head's group: ``kind`` (``adam`` or ``sgd``), ``lr``,
            ``weight_decay``, ``betas``, ``momentum`` (:class:`OptimizerGroup` fields).
        value_range: the range of the head's inputs where known (``(-1, 1)`` for images in the model range;
            ``None`` for a learner's encodings), for methods that perturb inputs.
    """

    task: str
    num_classes: int
    dense: bool
    supervised: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    optimizer: dict[str, Any] = field(default_factory=dict)
    value_range: tuple[float, float] | None = None

    @classmethod
    def cross_entropy(cls, num_classes: int, *, task: str = "classification", dense: bool = False,
                      value_range: tuple[float, float] | None = (-1.0, 1.0), **optimizer: Any) -> HeadSpec:
        """A head trained with cross-entropy on its logits (per sample, or per pixel with ``dense``), in fp32;
        ``optimizer``: the head group's settings (``kind``, ``lr``, ... as :class:`OptimizerGroup` takes them;
        default Adam 1e-3)."""
        return cls(task=task, num_classes=num_classes, dense=dense, supervised=_cross_entropy,
                   optimizer={"kind": "adam", "lr": 1e-3, **optimizer}, value_range=value_range)


def _cross_entropy(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    return torch.nn.functional.cross_entropy(logits.float(), labels)


@dataclass
class HeadBatch:
    """One step's data: a labelled source batch and an unlabelled target batch, on the head's device.

    Attributes:
        source: source inputs (N, C, H, W), as the task prepares them (its own augmentation applied).
        labels: their labels ((N,) or (N, H, W)).
        target: target inputs (M, C, H, W), never labelled.
        step: the optimiser step, from 0; ``steps`` the total; ``epoch`` from 1.
        generator: a CPU generator for the method's own randomness (augmentations), seeded by the task.
    """

    source: torch.Tensor
    labels: torch.Tensor
    target: torch.Tensor
    step: int
    steps: int
    epoch: int
    generator: torch.Generator

    @property
    def progress(self) -> float:
        """The share of training done before this step, in [0, 1)."""
        return self.step / max(self.steps, 1)


@dataclass
class OptimizerGroup:
    """One optimiser group of a head adaptation method: its parameters and how they are optimised."""

    params: list[nn.Parameter]
    kind: Literal["adam", "sgd"] = "adam"
    lr: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.0
    momentum: float = 0.9


class HeadAdaptation(nn.Module):
    """Base class of the head adaptation methods (see the module docstring).

    Class attributes:
        Config: the dataclass of the method's options (``None``: none).
        needs_features: whether the method reads the head's features (then the head must be split, see
            :func:`split_head`).
        dense: whether it applies to per-pixel outputs (a segmentation head).
        tasks: the tasks it is made for (empty: any task that offers head adaptation).
    """

    Config: ClassVar[type | None] = None
    needs_features: ClassVar[bool] = True
    dense: ClassVar[bool] = False
    tasks: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config: Any = None):
        super().__init__()
        self.config = config if config is not None or self.Config is None else self.Config()
        self.spec: HeadSpec | None = None

    def setup(self, head: nn.Module, spec: HeadSpec, batch: HeadBatch) -> None:
        """Build the method's networks for ``head`` (sized from ``batch``, which is not trained on). Default:
        remember ``spec``."""
        self.spec = spec

    def groups(self, head: nn.Module) -> dict[str, OptimizerGroup]:
        """The optimiser groups, name -> group. Default: the head's parameters under the task's optimiser as
        ``"head"``; a method adds its own networks' groups (or replaces the head's)."""
        return {"head": OptimizerGroup(list(head.parameters()), **self.spec.optimizer)}

    def losses(self, head: nn.Module, batch: HeadBatch) -> tuple[dict[str, torch.Tensor], dict[str, float]]:
        """One step: the loss of each optimiser group (a group left out is not updated this step) and the
        figures to log (name -> float; detached), averaged per epoch into the task's details."""
        raise NotImplementedError

    def lr_factor(self, progress: float) -> float:
        """The factor of every group's learning rate at ``progress`` (in [0, 1)): a method's schedule. Default 1."""
        return 1.0

    def after_step(self, head: nn.Module, batch: HeadBatch) -> None:
        """Called after every update (a teacher's moving average). Default: nothing."""

    def predictor(self, head: nn.Module) -> nn.Module:
        """The network scored on the test split. Default: the head."""
        return head

    def source_predictor(self, head: nn.Module) -> nn.Module:
        """The network a task scores on source-domain images, its check that the classes are kept on the source
        (the digits task's ``source_test_accuracy``). Default: :meth:`predictor`. A method whose predictor reads
        target-domain images only (one that translates its input into the source domain first) gives its
        source-side counterpart here."""
        return self.predictor(head)

    @classmethod
    def conformance_example(cls, workdir: Any = None) -> dict[str, Any]:
        """Plain options for a tiny instance the conformance kit (``check_adaptation``) builds; files it needs
        go under ``workdir``, an empty folder. Default: ``{}``, the defaults."""
        return {}


def split_head(head: nn.Module, method: str) -> tuple[nn.Module, nn.Module]:
    """The head's ``features`` and ``classifier`` modules (``head(x) == classifier(features(x))``).

    Raises:
        RecipeError: at ``task.adaptation`` when the head has no such split, naming the method that needs it.
    """
    features, classifier = getattr(head, "features", None), getattr(head, "classifier", None)
    if not isinstance(features, nn.Module) or not isinstance(classifier, nn.Module):
        raise RecipeError(f"head adaptation {method!r} reads the head's features, but the head "
                          f"{type(head).__name__} has no 'features' and 'classifier' modules", "task.adaptation")
    return features, classifier


def probe_shape(head: nn.Module, net: nn.Module, x: torch.Tensor) -> torch.Size:
    """The shape (without the batch) of ``net``'s output on one sample of ``x``, run without gradients and with
    ``head`` (of which ``net`` is a part, or the whole) in eval mode, its mode restored: how a method sizes its
    own networks in :meth:`HeadAdaptation.setup` without touching the head's batch statistics."""
    was = head.training
    head.eval()
    try:
        with torch.no_grad():
            return net(x[:1]).shape[1:]
    finally:
        head.train(was)


def adaptation_row(protocol: str, name: str) -> str:
    """The row of head adaptation method ``name`` under ``protocol``: ``name`` on raw images
    (``head_adaptation``), ``adapted+<name>`` on a learner's encodings (``adapted_head_adaptation``)."""
    return name if protocol == "head_adaptation" else f"adapted+{name}"


class GradientReverse(torch.autograd.Function):
    """Identity forward; the gradient multiplied by ``-scale`` backward (Ganin and Lempitsky, ICML 2015)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, scale: float) -> torch.Tensor:  # type: ignore[override]
        ctx.scale = scale
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # type: ignore[override]
        return -ctx.scale * grad, None


def grad_reverse(x: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """``x`` forward, ``-scale`` times the gradient backward (the gradient reversal layer)."""
    return GradientReverse.apply(x, scale)


def resolve_adaptations(spec: Any, path: str = "task.adaptation") -> list[tuple[str, HeadAdaptation]]:
    """The head adaptation methods a recipe names: one mapping ``{name: se, ...}`` or a list of them, each built
    as the registry builds a plugin (a bad option is the recipe's one-line error at ``path``). Empty for ``None``.

    Raises:
        RecipeError: at ``path`` for a malformed entry, an unknown method, a bad option or a name given twice.
    """
    from . import registry
    from .config import build, show
    from .errors import PluginError

    if spec is None:
        return []
    items = spec if isinstance(spec, list) else [spec]
    out: list[tuple[str, HeadAdaptation]] = []
    for i, item in enumerate(items):
        where = f"{path}[{i}]" if isinstance(spec, list) else path
        if not isinstance(item, dict) or not isinstance(item.get("name"), str):
            raise RecipeError(f"expected a mapping with a head adaptation 'name', got {show(item)}", where)
        options = {k: v for k, v in item.items() if k != "name"}
        try:
            cls = registry.load("adaptations", item["name"])
        except PluginError as exc:
            raise RecipeError(str(exc), f"{where}.name") from None
        if not (isinstance(cls, type) and issubclass(cls, HeadAdaptation)):
            raise RecipeError(f"{item['name']!r} is not a head adaptation method ({cls!r})", f"{where}.name")
        if cls.Config is None:
            if options:
                raise RecipeError(f"head adaptation {item['name']!r} takes no options, got {sorted(options)}", where)
            method = cls()
        else:
            method = cls(build(cls.Config, options, where))
        if item["name"] in [n for n, _ in out]:
            raise RecipeError(f"head adaptation {item['name']!r} is named twice", where)
        out.append((item["name"], method))
    return out


class AdaptationLoop:
    """One adapting head's training, step by step: for a task that keeps its own epoch structure (a learning-rate
    schedule by epoch, a held-out criterion choosing the epoch to keep) around the method's steps.

    ``run`` is the task's entered :class:`~domadapt.head_training.HeadTraining`. The first :meth:`step` sizes the
    method's networks (:meth:`HeadAdaptation.setup`) on its batch and makes each group's optimiser by
    ``run.optimizer``; every step scales each group's learning rate by :meth:`HeadAdaptation.lr_factor` (on top of
    what :meth:`set_lr` set), computes the method's losses under the run's autocast, updates the groups by
    ``run.step_groups`` and calls :meth:`HeadAdaptation.after_step`. :attr:`history` holds the logged figures
    averaged per epoch, each over the steps that logged it.
    """

    def __init__(self, run: Any, method: HeadAdaptation, head: nn.Module, spec: HeadSpec):
        self.run, self.method, self.head, self.spec = run, method, head, spec
        self.base_lr: dict[str, float] = {}
        self.history: list[dict[str, float]] = []
        self._sums: dict[str, float] = {}
        self._counts: dict[str, int] = {}
        self._epoch: int | None = None
        self._pending: dict[str, float] = {}
        self._process_generator: tuple[int, torch.Generator] | None = None  # (epoch, generator), data parallel
        self.started = False

    def _share(self, batch: HeadBatch) -> HeadBatch:
        """This process's share of ``batch`` where the head trains data-parallel (see the module docstring); the
        batch itself otherwise."""
        run = self.run
        if getattr(run, "world", 1) == 1:
            return batch
        if self._process_generator is None or self._process_generator[0] != batch.epoch:
            # Reseeded each epoch from the seed, the process and the epoch: a checkpoint at an epoch's end needs
            # no state of it to continue exactly.
            seed = ((run.seed or 0) * 1_000_003 + run.rank * 7_919 + batch.epoch) % 2 ** 63
            self._process_generator = (batch.epoch, torch.Generator().manual_seed(seed))
        source, labels = run.shard(batch.source, batch.labels)
        (target,) = run.shard(batch.target, weigh=False)
        return HeadBatch(source, labels, target, batch.step, batch.steps, batch.epoch, self._process_generator[1])

    def start(self, batch: HeadBatch) -> None:
        """Size the method's networks on ``batch`` (not trained on here) and make every group's optimiser; the
        first :meth:`step` does it where it was not done."""
        if self.started:
            return
        method, head, run = self.method, self.head, self.run
        method.spec = self.spec
        method.setup(head, self.spec, batch)
        method.to(batch.source.device)
        for group, g in method.groups(head).items():
            run.optimizer(g.params, g.kind, g.lr, weight_decay=g.weight_decay, momentum=g.momentum, betas=g.betas,
                          group=group)
            self.base_lr[group] = self._pending.get(group, g.lr)
        self.started = True

    def set_lr(self, lr: float, group: str = "head") -> None:
        """Set a group's base learning rate (the task's schedule by epoch), from the next step on; the method's
        factor applies on top. Before the first step it replaces the rate the group is made with."""
        if self.started and group not in self.base_lr:
            raise KeyError(f"no optimiser group {group!r}; made: {', '.join(self.base_lr)}")
        (self.base_lr if self.started else self._pending)[group] = lr

    def _close_epoch(self) -> None:
        if self._counts:
            self.history.append({"epoch": self._epoch,
                                 **{k: v / self._counts[k] for k, v in self._sums.items()}})
        self._sums, self._counts = {}, {}

    def step(self, batch: HeadBatch) -> dict[str, float]:
        """One update from ``batch``; returns the method's logged figures of this step (averaged over the
        processes where the head trains data-parallel)."""
        batch = self._share(batch)
        self.start(batch)
        if batch.epoch != self._epoch:
            self._close_epoch()
            self._epoch = batch.epoch
        method, head, run = self.method, self.head, self.run
        factor = method.lr_factor(batch.progress)
        for group, lr in self.base_lr.items():
            run.set_lr(lr * factor, group)
        head.train()
        method.train()
        with run.autocast():
            losses, logs = method.losses(head, batch)
        run.step_groups(losses, batch.epoch)
        method.after_step(head, batch)
        if getattr(run, "world", 1) > 1:
            logs = run.mean_over_processes({k: float(v) for k, v in logs.items()})
        for k, v in logs.items():
            self._sums[k] = self._sums.get(k, 0.0) + float(v)
            self._counts[k] = self._counts.get(k, 0) + 1
        return dict(logs)

    def state(self) -> dict[str, Any]:
        """The loop's own state (its per-epoch history so far, the open epoch's sums, the base learning rates),
        plain data for a task's checkpoint; the method's and the optimisers' states are saved beside it."""
        return {"history": [dict(h) for h in self.history], "sums": dict(self._sums), "counts": dict(self._counts),
                "epoch": self._epoch, "base_lr": dict(self.base_lr)}

    def load_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state` into a started loop."""
        self.history = [dict(h) for h in state["history"]]
        self._sums, self._counts = dict(state["sums"]), dict(state["counts"])
        self._epoch = state["epoch"]
        self.base_lr.update(state["base_lr"])

    def predictor(self) -> nn.Module:
        """What is scored now (``method.predictor(head)``), in eval mode; the caller puts the head back in train
        mode by the next :meth:`step`."""
        net = self.method.predictor(self.head)
        net.eval()
        return net

    def source_predictor(self) -> nn.Module:
        """What is scored on source-domain images (``method.source_predictor(head)``), in eval mode."""
        net = self.method.source_predictor(self.head)
        net.eval()
        return net

    def finish(self) -> tuple[nn.Module, list[dict[str, float]]]:
        """The predictor in eval mode and the per-epoch history, the last epoch closed."""
        self._close_epoch()
        return self.predictor(), self.history


def check_adaptation_protocols(adaptation: Any, protocols: list[str], task: str, dense: bool,
                               example: str) -> list[tuple[str, HeadAdaptation]]:
    """A task's check of its ``adaptation`` option against its ``protocols``: the methods it names
    (:func:`resolve_adaptations`), refusing a head adaptation protocol without a method, methods without such a
    protocol, a method made for other tasks, and one that does not apply to the task's outputs (``dense``: per-pixel
    logits). ``example`` is the method a message suggests.

    Raises:
        ValueError: naming the bad value (the task's ``Config.check`` passes it on); RecipeError from
            :func:`resolve_adaptations`.
    """
    methods = resolve_adaptations(adaptation)
    wanted = [p for p in protocols if p in HEAD_ADAPTATION_PROTOCOLS]
    if wanted and not methods:
        raise ValueError(f"protocol {wanted[0]!r} adapts the head with task.adaptation, which is empty; give one, "
                         f"e.g. adaptation: {{name: {example}}}")
    if methods and not wanted:
        raise ValueError(f"adaptation names {', '.join(repr(n) for n, _ in methods)} but protocols {protocols!r} "
                         f"have neither 'head_adaptation' nor 'adapted_head_adaptation'")
    for name, method in methods:
        if method.tasks and task not in method.tasks:
            raise ValueError(f"head adaptation {name!r} is made for {', '.join(method.tasks)}, not {task}")
        if dense and not method.dense:
            raise ValueError(f"head adaptation {name!r} is made for per-sample outputs, not {task}'s per-pixel ones")
    return methods


def train_adapted_head(run: Any, method: HeadAdaptation, head: nn.Module, spec: HeadSpec,
                       batches: Iterable[HeadBatch], name: str = "head adaptation"
                       ) -> tuple[nn.Module, list[dict[str, float]]]:
    """Train ``head`` with ``method`` on ``batches`` under ``run`` (a :class:`~domadapt.head_training.HeadTraining`
    whose block is entered); return the network to score (``method.predictor(head)``, in eval mode) and the
    method's logged figures averaged over each epoch (``{"epoch": 1, "supervised": ..., ...}`` per epoch): an
    :class:`AdaptationLoop` over every batch.

    Raises:
        ValueError: when ``batches`` is empty, naming ``name``.
    """
    loop = AdaptationLoop(run, method, head, spec)
    for batch in batches:
        loop.step(batch)
    if not loop.started:
        raise ValueError(f"{name}: no batches to train on")
    return loop.finish()
