"""The digit classification task: a small classifier trained on one domain's labels and scored on the other's.

Protocols, as in the unsupervised domain-adaptation literature (e.g. French, Mackiewicz, Fisher,
"Self-ensembling for visual domain adaptation", ICLR 2018, Table 1):

* ``source_only``: the head learns from raw labelled source (domain A) images; scored on raw target test images.
  The lower bound: what no adaptation gives.
* ``adapted``: the head learns from ``method.encode(source, "A")``; scored on ``method.encode(target test, "B")``.
  The invariance learner's result: target labels are never used.
* ``target_only``: the head learns from raw labelled target train images; scored on raw target test images.
  The upper bound (supervised on the target domain).
* ``head_adaptation``: the head adapts while it trains (``task.adaptation``: DANN, ADDA, self-ensembling, ...,
  the ``domadapt.adaptations`` plugins): labelled raw source and unlabelled raw target train images; scored on raw
  target test images. One row per adaptation method, named by it (``se``, ``dann``).
* ``adapted_head_adaptation``: the same on the method's encodings (``method.encode(source, "A")`` labelled,
  ``method.encode(target train, "B")`` unlabelled, scored on ``method.encode(target test, "B")``): invariant images
  with an adapting head. Rows ``adapted+<method>`` (``adapted+se``: MDI + SE).

The head sees exactly what :meth:`TaskEnv.raw` and :meth:`TaskEnv.encode` give, for both domains: no per-domain
statistics are computed anywhere. The score reported is the last epoch's; the target test set never selects a
model. Every protocol is seeded from ``env.seed`` alone (its ``repeats`` heads from ``env.seed``, ``env.seed + 1``,
...), so a protocol's result does not depend on which others run, and the same seed gives the same numbers (up to
nondeterministic GPU kernels). Heads train under the run's mixed precision unless ``mixed_precision`` is off.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Literal

import torch
import torch.nn.functional as F

from domadapt.plugin import (HEAD_ADAPTATION_PROTOCOLS, MODEL_RANGE, PROTOCOL_TITLES, AdaptationLoop, DataError,
                             HeadBatch, HeadSpec, HeadTraining, RecipeError, ReportFigure, ReportSection, Task, TaskEnv,
                             TaskResult, bounded, adaptation_row, check_adaptation_protocols, resolve_adaptations)

from .metrics import accuracy, confusion_matrix, json_floats, per_class_accuracy
from .nets import create_classifier

__all__ = ["ClassificationTask", "HeadInputs", "PROTOCOLS", "DEFAULT_PROTOCOLS", "HEAD_ADAPTATION", "translate"]

PROTOCOLS = ("source_only", "adapted", "target_only", "head_adaptation", "adapted_head_adaptation")
DEFAULT_PROTOCOLS = PROTOCOLS[:3]  # without an adaptation method
HEAD_ADAPTATION = HEAD_ADAPTATION_PROTOCOLS  # the protocols that take task.adaptation


@dataclass
class HeadInputs:
    """What a protocol's head trains and is tested on: (N, C, H, W) float32 inputs and int64 labels, on CPU.

    ``source_test_x`` / ``source_test_y``: for the protocols that train on the source (``source_only``,
    ``adapted``), the source test split prepared like the training inputs (raw, or encoded as domain A), when the
    source has a non-empty, labelled test split; else ``None``. Scored as a check on the training domain only
    (does the representation keep the classes?); it never selects anything.

    ``target_x``: for the head adaptation protocols, the target train split prepared like the test inputs,
    without its labels (the adaptation's unlabelled batches); else ``None``.
    """

    train_x: torch.Tensor
    train_y: torch.Tensor
    test_x: torch.Tensor
    test_y: torch.Tensor
    source_test_x: torch.Tensor | None = None
    source_test_y: torch.Tensor | None = None
    target_x: torch.Tensor | None = None


def translate(x: torch.Tensor, max_shift: int, generator: torch.Generator) -> torch.Tensor:
    """Shift each image of a batch by a random whole number of pixels in [-max_shift, max_shift] on both axes.

    Edges are replicated rather than filled with a constant: inputs may be [-1, 1] images or encoded feature maps,
    whose background value is not known here.
    """
    if max_shift <= 0:
        return x
    n, _, h, w = x.shape
    padded = F.pad(x, (max_shift,) * 4, mode="replicate")
    offsets = torch.randint(0, 2 * max_shift + 1, (n, 2), generator=generator)
    return torch.stack([padded[i, :, dy:dy + h, dx:dx + w] for i, (dy, dx) in enumerate(offsets.tolist())])


def _short_name(source: object) -> str:
    return getattr(source, "short_name", None) or type(source).__name__.removesuffix("Dataset")


def _fmt(value: object) -> str:
    return f"{value:.1f}" if isinstance(value, (int, float)) else "-"


class ClassificationTask(Task):
    """Digit classification with the source-only / adapted / target-only protocols (see the module docstring).

    Under ``torchrun`` with several processes the task runs on every process and each head trains data-parallel
    (``data_parallel``): every process draws the same batches and trains on its share of each; rank 0 scores and
    writes."""

    data_parallel = True

    @dataclass
    class Config:
        """Options of the classification task.

        Attributes:
            net: the head, ``"se"`` (French et al. 2018 digits network) or ``"lenet"`` (LeNet-5 style).
            epochs: training epochs of each head.
            batch_size: head training batch size.
            lr: Adam learning rate (Kingma & Ba, ICLR 2015).
            weight_decay: Adam's L2 weight decay.
            protocols: which protocols to run, in the order the table shows them.
            augment: shift training images by up to 2 pixels at random (never the test images).
            repeats: heads trained per protocol, with seeds ``seed``, ``seed + 1``, ...; the table reports their
                mean accuracy and its standard deviation. A head's accuracy under domain shift can move by
                many points with its seed alone (docs/results.md), so one head's figure is a poor basis for
                comparing protocols.
            mixed_precision: train and score the heads under the run's mixed precision (bf16 / fp16 autocast,
                channels_last, as ``train.precision`` resolved); ``false``: always fp32.
            adaptation: the head adaptation methods of the ``head_adaptation`` and ``adapted_head_adaptation``
                protocols: one ``{name: se, ...options}`` or a list of them (a row each); ``null``: none. Each
                step of an adapting head draws a labelled source batch and an unlabelled target batch of
                ``batch_size``; an epoch is a pass over the source train split, as for the other protocols.
            checkpoint_heads: save each head's whole state at the end of every epoch under
                ``<run>/task_checkpoints/classification/`` (about twice the head's size, with an adapting method's
                networks), so that a run stopped during its task continues each head from its last epoch and ends
                exactly as an uninterrupted one; a finished head is taken as it ended. ``false``: none.
        """

        net: Literal["se", "lenet"] = "se"
        epochs: int = bounded(20, min=1)
        batch_size: int = bounded(64, min=1)
        lr: float = bounded(1e-3, min=0.0, min_exclusive=True)
        weight_decay: float = bounded(0.0, min=0.0)
        protocols: list[str] = field(default_factory=lambda: list(DEFAULT_PROTOCOLS))
        augment: bool = False
        repeats: int = bounded(1, min=1)
        mixed_precision: bool = True
        adaptation: Any = None
        checkpoint_heads: bool = True

        def check(self) -> None:
            """Raise ValueError naming the first bad option (recipes get this through ``domadapt.config.build``)."""
            if self.net not in ("se", "lenet"):
                raise ValueError(f"net is {self.net!r}; expected 'se' or 'lenet'")
            for name in ("epochs", "batch_size", "repeats"):
                value = getattr(self, name)
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ValueError(f"{name} is {value!r}; expected a positive integer")
            if not self.lr > 0 or not self.weight_decay >= 0:
                raise ValueError(f"lr is {self.lr!r} and weight_decay {self.weight_decay!r}; expected lr > 0 and "
                                 f"weight_decay >= 0")
            if not self.protocols:
                raise ValueError(f"protocols is empty; expected some of {', '.join(PROTOCOLS)}")
            for p in self.protocols:
                if p not in PROTOCOLS:
                    raise ValueError(f"unknown protocol {p!r} in protocols; accepted: {', '.join(PROTOCOLS)}")
            if len(set(self.protocols)) != len(self.protocols):
                raise ValueError(f"protocols {self.protocols!r} name a protocol twice")
            check_adaptation_protocols(self.adaptation, self.protocols, "classification", dense=False,
                                       example="se")

    def __init__(self, config: ClassificationTask.Config | None = None):
        super().__init__(config)
        self._raw: dict[tuple[str, str], tuple[torch.Tensor, torch.Tensor]] = {}

    # ---- inputs -------------------------------------------------------------------------------------------------

    def _load(self, env: TaskEnv, domain: str, split: str) -> tuple[torch.Tensor, torch.Tensor]:
        key = (domain, split)
        if key not in self._raw:
            source = env.source if domain == "A" else env.target
            images, labels = env.raw(source.load(split))
            where = f"the {'source' if domain == 'A' else 'target'} {split} split ({_short_name(source)})"
            if images.shape[0] == 0:
                raise DataError(f"{where} is empty; the classification task needs images there")
            self._raw[key] = (images.float(), labels.long())
        return self._raw[key]

    def _source_test(self, env: TaskEnv) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The source test split when it is non-empty and labelled, else ``None`` (it is optional)."""
        if ("A", "test") not in self._raw:
            images, labels = env.raw(env.source.load("test"))
            if images.shape[0] == 0 or bool((labels < 0).any()):
                return None
            self._raw[("A", "test")] = (images.float(), labels.long())
        return self._raw[("A", "test")]

    @staticmethod
    def _labelled(labels: torch.Tensor, where: str, protocol: str) -> torch.Tensor:
        if bool((labels < 0).any()):
            raise DataError(f"{where} has unlabelled images (label -1) but protocol {protocol!r} needs its labels; "
                            f"use a labelled source or drop {protocol!r} from task.protocols")
        return labels

    def inputs(self, env: TaskEnv, protocol: str) -> HeadInputs:
        """The exact tensors a protocol's head is trained and tested on.

        Args:
            env: the task environment.
            protocol: one of :data:`PROTOCOLS`.

        Raises:
            ValueError: for an unknown protocol.
            DataError: when a split the protocol needs is empty or unlabelled.
            RecipeError: when the method's encodings are not (N, C, H, W) maps of one shape for both domains.
        """
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {protocol!r}; accepted: {', '.join(PROTOCOLS)}")
        test_x, test_y = self._load(env, "B", "test")
        self._labelled(test_y, "the target test split", protocol)
        if protocol == "target_only":
            train_x, train_y = self._load(env, "B", "train")
            return HeadInputs(train_x, self._labelled(train_y, "the target train split", protocol), test_x, test_y)
        train_x, train_y = self._load(env, "A", "train")
        self._labelled(train_y, "the source train split", protocol)
        source_test = self._source_test(env)
        source_x = source_test[0] if source_test is not None else None
        target_x = self._load(env, "B", "train")[0] if protocol in HEAD_ADAPTATION else None
        if protocol in ("adapted", "adapted_head_adaptation"):
            train_x, test_x = env.encode(train_x, "A"), env.encode(test_x, "B")
            if target_x is not None:
                target_x = env.encode(target_x, "B")
            if train_x.ndim != 4 or train_x.shape[1:] != test_x.shape[1:]:
                raise RecipeError(f"method {env.method_name!r} encodes domain A to {tuple(train_x.shape[1:])} and "
                                  f"domain B to {tuple(test_x.shape[1:])}; the classification task needs (C, H, W) "
                                  f"feature maps of one shape for both domains", "task")
            if source_x is not None:
                source_x = env.encode(source_x, "A")
        return HeadInputs(train_x.float(), train_y, test_x.float(), test_y,
                          source_x.float() if source_x is not None else None,
                          source_test[1] if source_test is not None else None,
                          target_x.float() if target_x is not None else None)

    # ---- training -----------------------------------------------------------------------------------------------

    @staticmethod
    def row_name(protocol: str, adaptation: str) -> str:
        """The row of a head adaptation protocol: the method's name on raw images, ``adapted+<name>`` on the
        encodings."""
        return adaptation_row(protocol, adaptation)

    def _num_classes(self, env: TaskEnv) -> int | None:
        declared = {k for k in (getattr(env.source, "num_classes", None), getattr(env.target, "num_classes", None))
                    if k is not None}
        if len(declared) > 1:
            raise RecipeError(f"the source has {env.source.num_classes} classes and the target "
                              f"{env.target.num_classes}; classification needs the same classes in both", "data")
        return declared.pop() if declared else None

    def _epoch_batches(self, data: HeadInputs, device: torch.device, layout: torch.memory_format, steps: int,
                       shuffle: torch.Generator, epoch: int, step: int, order: list[torch.Tensor]
                       ) -> Iterator[HeadBatch]:
        """One epoch of an adapting head's batches: each step's labelled source batch (the epoch a pass over the
        source, shuffled as the other protocols' heads are) and unlabelled target batch (a cycle through shuffled
        target train images; ``order[0]``, the target images not yet drawn, is updated as they are)."""
        cfg = self.config
        n, m = data.train_x.shape[0], data.target_x.shape[0]
        for idx in torch.randperm(n, generator=shuffle).split(cfg.batch_size):
            x = data.train_x[idx]
            if cfg.augment:
                x = translate(x, 2, shuffle)
            if order[0].numel() < cfg.batch_size:
                order[0] = torch.cat((order[0], torch.randperm(m, generator=shuffle)))
            t, order[0] = data.target_x[order[0][:cfg.batch_size]], order[0][cfg.batch_size:]
            yield HeadBatch(x.to(device).contiguous(memory_format=layout), data.train_y[idx].to(device),
                            t.to(device).contiguous(memory_format=layout), step, steps, epoch + 1, shuffle)
            step += 1

    def _checkpoint(self, env: TaskEnv, row: str, data: HeadInputs, seed: int,
                    adaptation: tuple[str, Any] | None) -> tuple[Path | None, Any]:
        """Where a head's checkpoint goes and what its training is (the options that train it, the net, row,
        seed, the learner's name, the adapting method's options and a digest of the first inputs)."""
        cfg = self.config
        if not cfg.checkpoint_heads or env.checkpoint_dir is None:
            return None, None
        options = {k: v for k, v in dataclasses.asdict(cfg).items()
                   if k not in ("checkpoint_heads", "repeats", "protocols", "adaptation")}
        if adaptation is not None:
            own = getattr(adaptation[1], "config", None)
            options["adaptation"] = [adaptation[0], dataclasses.asdict(own) if dataclasses.is_dataclass(own)
                                     else repr(own)]
        digest = hashlib.sha256()
        tensors = [data.train_x, data.train_y] + ([data.target_x] if adaptation is not None else [])
        for t in tensors:
            digest.update(t[:4].float().numpy().tobytes())
            digest.update(str(tuple(t.shape)).encode())
        key = json.loads(json.dumps({"net": cfg.net, "row": row, "seed": seed, "method": env.method_name,
                                     "options": options, "inputs": digest.hexdigest()[:32]}, default=str))
        return env.checkpoint_dir / "classification" / f"{cfg.net}_{row}_seed{seed}.pt", key

    def _fit_and_score(self, env: TaskEnv, protocol: str, data: HeadInputs, num_classes: int, seed: int,
                       adaptation: tuple[str, Any] | None = None) -> dict:
        cfg = self.config
        device = torch.device(env.device)
        n = data.train_x.shape[0]
        per_epoch = -(-n // cfg.batch_size)
        steps = cfg.epochs * per_epoch
        precision = env.precision if cfg.mixed_precision and getattr(env.precision, "dtype", None) else None
        row = protocol if adaptation is None else self.row_name(protocol, adaptation[0])
        title = f"classification head ({row})" if cfg.repeats == 1 else f"classification head ({row}, seed {seed})"
        path, key = self._checkpoint(env, row, data, seed, adaptation)
        # The head is seeded inside the block and the caller's random state (the core's run) restored after it;
        # under reduced precision it runs channels_last (AMX on CPU, tensor cores on CUDA).
        with HeadTraining(f"classification head ({row})", steps, device, precision=precision,
                          progress=env.progress, seed=seed, title=title, checkpoint=path, checkpoint_key=key,
                          data_parallel=True) as run:
            layout = run.layout
            shuffle = torch.Generator().manual_seed(seed)
            head = create_classifier(cfg.net, in_channels=data.train_x.shape[1], num_classes=num_classes,
                                     image_size=tuple(data.train_x.shape[-2:])).to(device).float()
            head = head.to(memory_format=layout)
            modules: dict[str, torch.nn.Module] = {"head": head}
            loop, order = None, [torch.empty(0, dtype=torch.long)]
            if adaptation is not None:
                spec = HeadSpec.cross_entropy(num_classes, lr=cfg.lr, weight_decay=cfg.weight_decay,
                                              value_range=MODEL_RANGE if protocol == "head_adaptation" else None)
                loop = AdaptationLoop(run, adaptation[1], head, spec)
                modules["adaptation"] = adaptation[1]
            else:
                run.optimizer(head.parameters(), "adam", cfg.lr, weight_decay=cfg.weight_decay)
            first_epoch, done = 0, False

            def build_method() -> None:
                # The method sizes its networks and makes its optimiser groups on a first batch before their state
                # can be read (what it draws is replaced by the checkpoint's state). Without a checkpoint the
                # first step does it, as in a training without checkpoints.
                probe = torch.Generator().manual_seed(seed)
                loop.start(next(self._epoch_batches(data, device, layout, steps, probe, 0, 0, [order[0].clone()])))

            saved = run.load_checkpoint(modules, {"shuffle": shuffle},
                                        prepare=build_method if loop is not None else None)
            if saved is not None:
                first_epoch, done, order = saved["epoch"], saved["done"], [saved["order"]]
                if loop is not None:
                    loop.load_state(saved["loop"])
                env.log(f"{title}: continued from its checkpoint after epoch {first_epoch}"
                        + (" (finished)" if done else ""))
            for epoch in range(first_epoch, 0 if done else cfg.epochs):
                head.train()
                if loop is not None:
                    for batch in self._epoch_batches(data, device, layout, steps, shuffle, epoch, epoch * per_epoch,
                                                     order):
                        loop.step(batch)
                else:
                    for idx in torch.randperm(n, generator=shuffle).split(cfg.batch_size):
                        x = data.train_x[idx]
                        if cfg.augment:
                            x = translate(x, 2, shuffle)
                        # Every process draws the same batch; data parallel, each trains on its share of it.
                        x, y = run.shard(x, data.train_y[idx])
                        with run.autocast():
                            logits = head(x.to(device).contiguous(memory_format=layout))
                        run.step(F.cross_entropy(logits.float(), y.to(device)), epoch + 1)
                run.save_checkpoint(modules, {"shuffle": shuffle}, {
                    "epoch": epoch + 1, "done": epoch + 1 == cfg.epochs, "order": order[0],
                    "loop": loop.state() if loop is not None else None})
            if loop is not None:
                if not loop.started:
                    raise DataError(f"{title}: no batches to train on")
                net, history = loop.finish()
                source_net = loop.source_predictor()  # the method's network for source images
            else:
                net, history = head, None
                source_net = head
            # The last epoch's head (or what the adaptation method scores: a teacher) is scored: no model
            # selection on the target test set.
            net.eval()

            def predict(model: torch.nn.Module, images: torch.Tensor) -> torch.Tensor:
                with torch.no_grad(), run.autocast():
                    return torch.cat([model(x.to(device).contiguous(memory_format=layout)).argmax(1).cpu()
                                      for x in images.split(env.batch_size)])

            pred = predict(net, data.test_x)
            source_pred = predict(source_net, data.source_test_x) if data.source_test_x is not None else None
        cm = confusion_matrix(pred, data.test_y, num_classes)
        out = {
            "seed": seed,
            "accuracy": accuracy(cm) * 100.0,
            "per_class_accuracy": json_floats(per_class_accuracy(cm), 100.0),
            "confusion_matrix": cm.tolist(),
        }
        if history is not None:
            out["adaptation_log"] = history  # the method's figures (its losses, a mask rate) per epoch
        if source_pred is not None:
            out["source_test_accuracy"] = float((source_pred == data.source_test_y).double().mean()) * 100.0
        return out

    @staticmethod
    def _summary(heads: list[dict], num_classes: int, train_size: int, test_size: int) -> dict:
        """One protocol's figures over its heads: mean accuracy, its (sample) standard deviation, per-class
        accuracy of the summed confusion matrix, the summed matrix, and every head's own figures."""
        acc = torch.tensor([h["accuracy"] for h in heads], dtype=torch.float64)
        cm = torch.zeros(num_classes, num_classes, dtype=torch.long)
        for h in heads:
            cm += torch.tensor(h["confusion_matrix"], dtype=torch.long)
        out = {"accuracy": float(acc.mean())}
        if len(heads) > 1:
            out["accuracy_std"] = float(acc.std())
        if all("source_test_accuracy" in h for h in heads):
            out["source_test_accuracy"] = float(torch.tensor([h["source_test_accuracy"] for h in heads],
                                                             dtype=torch.float64).mean())
        out.update({
            "per_class_accuracy": json_floats(per_class_accuracy(cm), 100.0),
            "confusion_matrix": cm.tolist(),
            "train_size": train_size,
            "test_size": test_size,
        })
        if len(heads) > 1:
            out["heads"] = heads
        elif "adaptation_log" in heads[0]:
            out["adaptation_log"] = heads[0]["adaptation_log"]
        return out

    @classmethod
    def conformance_recipe(cls, workdir):
        """The kit's tiny passthrough recipe on generated squares and discs, with one epoch of LeNet heads."""
        from domadapt.plugin import tiny_recipe_data

        return tiny_recipe_data(method={"name": "passthrough"}, losses={},
                                train={"device": "cpu", "epochs": 1, "decay_epochs": 0},
                                task={"net": "lenet", "epochs": 1, "batch_size": 8})

    def run(self, env: TaskEnv) -> TaskResult:
        """Train and score one head per configured protocol.

        Returns:
            ``rows``: protocol -> ``{"accuracy": percent}``, the mean over the ``repeats`` heads, with
            ``"accuracy_std"`` (their sample standard deviation) when there are several; ``details``: protocol ->
            accuracy (and its spread), per-class accuracy (percent, ``None`` for a class absent from the test set)
            and confusion matrix (true rows, predicted columns) summed over the heads, train and test sizes, for
            the protocols trained on the source ``source_test_accuracy`` (mean over the heads, on the source test
            split prepared like their training inputs, scored by a head adaptation method's
            ``source_predictor``; present when that split is non-empty and labelled), and
            with several heads ``heads``: each head's seed, accuracy, per-class accuracy and confusion matrix.

        Raises:
            RecipeError, DataError, TrainingError: see :meth:`inputs`; a loss that is not finite.
        """
        self.config.check()
        self._raw.clear()
        declared = self._num_classes(env)
        details: dict[str, dict] = {}
        row_titles: dict[str, str] = {}
        try:
            for protocol in self.config.protocols:
                data = self.inputs(env, protocol)
                k = declared or int(max(data.train_y.max(), data.test_y.max())) + 1
                for name, labels in (("train", data.train_y), ("test", data.test_y)):
                    if int(labels.max()) >= k:
                        raise DataError(f"protocol {protocol!r}: a {name} label is {int(labels.max())} but the "
                                        f"sources declare {k} classes (labels 0-{k - 1})")
                if protocol in HEAD_ADAPTATION:
                    for j, (name, _) in enumerate(resolve_adaptations(self.config.adaptation)):
                        # A fresh method for every head: nothing learnt carries from one seed to the next.
                        heads = [self._fit_and_score(env, protocol, data, k, env.seed + i,
                                                     resolve_adaptations(self.config.adaptation)[j])
                                 for i in range(self.config.repeats)]
                        row = self.row_name(protocol, name)
                        details[row] = self._summary(heads, k, data.train_x.shape[0], int(data.test_y.shape[0]))
                        details[row]["adaptation"] = name
                        row_titles[row] = (f"{name} (head adaptation)" if protocol == "head_adaptation"
                                           else f"adapted + {name}")
                    continue
                heads = [self._fit_and_score(env, protocol, data, k, env.seed + i)
                         for i in range(self.config.repeats)]
                details[protocol] = self._summary(heads, k, data.train_x.shape[0], int(data.test_y.shape[0]))
        finally:
            self._raw.clear()  # the raw images can be large (60,000 MNIST digits); do not keep them
        rows = {p: {key: d[key] for key in ("accuracy", "accuracy_std") if key in d} for p, d in details.items()}
        title = f"Digit classification: {_short_name(env.source)} -> {_short_name(env.target)}"
        return TaskResult(task="classification", rows=rows, details=details, title=title, row_titles=row_titles)

    # ---- the run report -----------------------------------------------------------------------------------------

    _TRAINED_ON = {
        "source_only": "head trained on raw source images",
        "adapted": "head trained on the method's encoding of the source (domain A), tested on its encoding of "
                   "the target (domain B)",
        "target_only": "head trained on raw labelled target images",
    }

    def report_sections(self, result: TaskResult, files: Path) -> list[ReportSection]:
        """Per protocol, drawn from ``metrics.json``'s details: the per-class accuracy bars and the confusion
        matrix as a heat map, both on the target test split (the figures of the table's rows)."""
        from .plots import confusion_matrix_png, head_spread, per_class_accuracy_png

        figures: list[ReportFigure] = []
        for protocol in [p for p in result.rows if p in result.details] + \
                [p for p in result.details if p not in result.rows]:
            d = result.details[protocol]
            if not isinstance(d, dict) or not isinstance(d.get("confusion_matrix"), list):
                continue
            cm = d["confusion_matrix"]
            names = [str(i) for i in range(len(cm))]
            name = result.row_titles.get(protocol) or PROTOCOL_TITLES.get(protocol, protocol)
            heads = [h for h in d.get("heads") or [] if isinstance(h, dict)]
            test = d.get("test_size", sum(map(sum, cm)) // max(len(heads), 1))
            how = self._TRAINED_ON.get(protocol)
            lead = f"{name} ({how})" if how else name
            if len(heads) > 1:
                seeds = ", ".join(str(h.get("seed", "?")) for h in heads)
                pooled = (f"mean over the {len(heads)} heads (seeds {seeds}), error bars their standard "
                          f"deviation")
                counted = (f"the numbers count the images summed over the {len(heads)} heads, each scoring the "
                           f"same {test}")
            else:
                pooled, counted = "one head", "the numbers count the images"
            bars = per_class_accuracy_png(
                d.get("per_class_accuracy") or [None] * len(cm), names, f"{name}: per-class accuracy",
                spread=head_spread(heads), overall=d.get("accuracy"), xlabel="true digit (class id)")
            figures.append(ReportFigure(
                f"{lead}: per-class accuracy on the target test split ({test} images). x: the digit; y: the share "
                f"of that digit's test images classified correctly (%), {pooled}; dashed line: overall accuracy "
                f"{_fmt(d.get('accuracy'))} %.", png=bars))
            matrix = confusion_matrix_png(cm, names, f"{name}: confusion matrix", true_label="true digit",
                                          predicted_label="predicted digit")
            figures.append(ReportFigure(
                f"{lead}: confusion matrix on the target test split. Rows: the true digit; columns: the predicted "
                f"digit; colour: the share of the true digit's test images (%); {counted}.", png=matrix))
        if not figures:
            return []
        return [ReportSection(result.title or result.task, figures)]
