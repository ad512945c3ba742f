"""The segmentation task: a segmentation head trained on labelled source images, scored on target images.

The scenario of the MDI paper's Table II: pixel labels exist for RGB images (domain A); a model must segment
thermal images (domain B, night driving) whose labels it never sees. Protocols:

* ``source_only``: the head learns from raw labelled source images; scored on raw target test images (the lower
  bound).
* ``adapted``: the head learns from the source train images in the representation the method gives for the target
  domain, ``method.encode_towards(x_A, "A", "B")``, and is scored on ``encode_towards(x_B, "B", "B")``: for MDI
  the invariant images of both domains; for CycleGAN RGB images translated into thermal, then raw thermal test
  images (the paper's CycleGAN row). Target labels are never used.
* ``target_only``: the head learns from raw target train images with their labels (the pairing of an RGB-thermal
  dataset gives them); scored on raw target test images (the upper bound).

Every figure comes from one confusion matrix accumulated over a whole test split (:mod:`.metrics`; the unlabeled
class handled by the MFNet code's convention by default, the RTFNet code's on request). The head trains with the
official MFNet code's schedule (SGD, learning rate 0.01 decayed by 0.95 an epoch, momentum 0.9, weight decay
5e-4, batch 8, random flips and crops of up to 10 % a side resized back) and the last epoch's head is scored: no
test split selects anything. Inputs are prepared at the images' native size (480 x 640 for MFNet) unless
``encode_size`` says otherwise, while the invariance learner trains on the recipe's crops.

Each protocol's head is seeded from ``env.seed`` alone (``repeats`` heads from ``env.seed``, ``env.seed + 1``,
...), so ``domadapt eval --task segmentation`` on a finished run reproduces the fit's table.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import torch
import torch.nn.functional as F

from domadapt.plugin import (NATIVE, PROTOCOL_TITLES, DataError, HeadTraining, RecipeError, ReportFigure,
                             ReportSection, Task, TaskEnv, TaskResult, bounded, fused_conv, registry, resize,
                             resize_target)

from . import metrics as M
from .data import CLASS_NAMES
from .nets import _SegmentationNet, fused_conv_available, prepare_for_inference

__all__ = ["SegmentationTask", "PROTOCOLS", "TABLE_TITLES", "crop_rescale"]

PROTOCOLS = ("source_only", "adapted", "target_only")
# Table II's columns: per-class accuracy of all nine classes (the paper shows unlabeled too), the class average
# (over the nine: the paper's figures are the mean of its nine columns), mean IoU. Short titles keep the printed
# table narrow.
TABLE_TITLES = {"unlabeled": "unlab", "car": "car", "person": "person", "bike": "bike", "curve": "curve", "car_stop": "stop",
                "guardrail": "guard", "color_cone": "cone", "bump": "bump"}
NET_TITLES = {"mfnet": "MFNet", "segnet": "SegNet", "segnet_vgg16": "SegNet-VGG16"}
SPLIT_TITLES = {"test": "", "test_day": "day", "test_night": "night", "val": "val", "train": "train"}


def _short(source: Any) -> str:
    return getattr(source, "short_name", None) or type(source).__name__.removesuffix("Source")


def crop_rescale(x: torch.Tensor, mask: torch.Tensor, rate: float, generator: torch.Generator
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """The official MFNet training crop: cut a random box that drops up to ``rate`` of the height and of the width
    at each side, then resize it back to the full size — the image bilinearly, the mask by nearest neighbour (the
    official code resizes labels with PIL's default filter, which is bicubic in current Pillow and invents class
    ids at borders; see docs/fidelity.md).

    Args:
        x: (C, H, W) input (raw or encoded; any range).
        mask: (H, W) class ids.
        rate: the fraction of each side that may be cut (0: no crop).
        generator: the draws.
    """
    if rate <= 0:
        return x, mask
    h, w = x.shape[-2:]

    def draw(lo: int, hi: int) -> int:
        return lo if hi <= lo else int(torch.randint(lo, hi, (), generator=generator))
    top, left = draw(0, int(h * rate)), draw(0, int(w * rate))
    bottom, right = draw(int(math.ceil(h - h * rate)), h + 1), draw(int(math.ceil(w - w * rate)), w + 1)
    bottom, right = max(bottom, top + 1), max(right, left + 1)
    x_c = x[:, top:bottom, left:right]
    m_c = mask[top:bottom, left:right]
    if tuple(x_c.shape[-2:]) != (h, w):
        x_c = torch.nn.functional.interpolate(x_c.unsqueeze(0).float(), size=(h, w), mode="bilinear",
                                              align_corners=False, antialias=True)[0].to(x.dtype)
        m_c = resize_target(m_c, (h, w))
    return x_c, m_c


@dataclass
class _Set:
    """A protocol's training inputs held in memory: (N, C, H, W) float16 and (N, H, W) uint8 class ids."""

    x: torch.Tensor
    y: torch.Tensor
    names: list[str]


class SegmentationTask(Task):
    """Semantic segmentation with the source-only / adapted / target-only protocols (see the module docstring)."""

    @dataclass
    class Config:
        """Options of the segmentation task.

        Attributes:
            net: the head, a name in the ``domadapt.heads`` group — ``mfnet`` (Ha et al. 2017), ``segnet`` (the
                narrow SegNet of the MFNet code), ``segnet_vgg16`` (Badrinarayanan et al. 2017) — or a list of
                them: every head then learns from the same inputs (encoded once) and the rows are keyed
                ``net:protocol``, as Table II shows MFNet and SegNet one above the other.
            protocols: which protocols to run, in the table's order.
            epochs: training epochs of each head (the MFNet code: 100); with ``patience`` the most it may run.
            val_fraction: the share of the train split held out as each head's validation set (the last images
                of the split; 0: none, every image trains the head). Heads then keep the weights of the epoch with
                the best held-out mIoU, and the run records the curve (``details``: per head ``curve``,
                ``best_epoch``, ``stopped``). The held-out images come from the domain the head learns from (for
                ``source_only`` and ``adapted`` the labelled source), never from a test split.
            patience: with ``val_fraction``, stop a head once its held-out mIoU has not improved for this many
                epochs (0: run every epoch).
            batch_size: head training batch size (the MFNet code: 8; the last partial batch is dropped, as there).
            optimizer: ``sgd`` (the MFNet code's, with ``momentum``) or ``adam``.
            lr, lr_decay: the learning rate of the first epoch and its factor per epoch (0.01 and 0.95).
            momentum, weight_decay: SGD's (0.9 and 5e-4).
            flip: random horizontal flips of the training inputs (probability 1/2).
            crop_rate: the official random crop: up to this fraction of each side cut, then resized back (0: off).
            train_split: the split heads learn from.
            test_splits: the target splits scored, each a table row group (the first is the headline; ``test_day``
                / ``test_night`` give the day and night rows where the data has them).
            encode_size: the size images are prepared, encoded and scored at: ``native`` (as read: 480 x 640 for
                MFNet), ``null`` the recipe's ``image_size``, an int or ``[height, width]``.
            encode_batch: images per batch when encoding and predicting.
            convention: how the unlabeled class enters the IoU, mIoU and pixel accuracy, ``mfnet`` (the MFNet
                code's; default, the MDI paper follows its procedure) or ``rtfnet`` (the RTFNet code's): see
                :mod:`domadapt_segmentation.metrics`.
            accuracy: what the per-class accuracy columns and their average are: ``recall`` (default: the share
                of a class's pixels labelled as that class, the papers' "class-wise pixel accuracy") or
                ``convention`` (the convention's own figure: under ``mfnet`` the MFNet code's column-normalised
                ratio, which is a precision; under ``rtfnet`` the recall).
            repeats: heads trained per protocol (seeds ``seed``, ``seed + 1``, ...); the table reports the mean and
                the sample standard deviation of class average and mIoU.
            mixed_precision: train and run the heads under the run's mixed precision (bf16 / fp16 autocast,
                channels_last); ``false``: fp32.
            overlays: test images drawn with every protocol's prediction in ``segmentation/overlays_<split>.png``.
            fast_inference: score this package's heads through :func:`.nets.prepare_for_inference` (batch norm
                folded, fused convolutions; bf16 weights and channels_last where the run's precision is bf16)
                rather than under autocast; predictions agree up to float rounding (``benchmarks/segmentation.py``
                measures both).
        """

        net: str | list[str] = "mfnet"
        protocols: list[str] = field(default_factory=lambda: list(PROTOCOLS))
        epochs: int = bounded(100, min=1)
        val_fraction: float = bounded(0.0, min=0.0, max=0.5)
        patience: int = bounded(0, min=0)
        batch_size: int = bounded(8, min=1)
        optimizer: Literal["sgd", "adam"] = "sgd"
        lr: float = bounded(0.01, min=0.0, min_exclusive=True)
        lr_decay: float = bounded(0.95, min=0.0, max=1.0, min_exclusive=True)
        momentum: float = bounded(0.9, min=0.0, max=1.0)
        weight_decay: float = bounded(5e-4, min=0.0)
        flip: bool = True
        crop_rate: float = bounded(0.1, min=0.0, max=0.45)
        train_split: str = "train"
        test_splits: list[str] = field(default_factory=lambda: ["test", "test_day", "test_night"])
        encode_size: int | list[int] | str | None = NATIVE
        encode_batch: int = bounded(8, min=1)
        convention: Literal["mfnet", "rtfnet"] = "mfnet"
        accuracy: Literal["recall", "convention"] = "recall"
        repeats: int = bounded(1, min=1)
        mixed_precision: bool = True
        overlays: int = bounded(4, min=0)
        fast_inference: bool = True

        def check(self) -> None:
            """Raise ValueError naming the first bad option."""
            if not self.protocols:
                raise ValueError(f"protocols is empty; expected some of {', '.join(PROTOCOLS)}")
            for p in self.protocols:
                if p not in PROTOCOLS:
                    raise ValueError(f"unknown protocol {p!r} in protocols; accepted: {', '.join(PROTOCOLS)}")
            if len(set(self.protocols)) != len(self.protocols):
                raise ValueError(f"protocols {self.protocols!r} name a protocol twice")
            if not self.test_splits or len(set(self.test_splits)) != len(self.test_splits):
                raise ValueError(f"test_splits {self.test_splits!r} must name at least one split, each once")
            if self.patience and not self.val_fraction:
                raise ValueError(f"patience {self.patience} needs a held-out share of the train split; set "
                                 f"val_fraction (now 0)")
            if self.train_split in self.test_splits:
                raise ValueError(f"train_split {self.train_split!r} is also in test_splits; a head is never "
                                 f"scored on the images it learned from")
            size = self.encode_size
            if isinstance(size, str) and size != NATIVE:
                raise ValueError(f"encode_size {size!r}: expected 'native', null, an int or [height, width]")
            if isinstance(size, list) and (len(size) != 2 or not all(isinstance(v, int) for v in size)
                                           or min(size) < 16):
                raise ValueError(f"encode_size {size!r}: expected [height, width], each an int of at least 16")
            if isinstance(size, int) and not isinstance(size, bool) and size < 16:
                raise ValueError(f"encode_size {size!r} must be at least 16")
            nets = self.nets
            if not nets or len(set(nets)) != len(nets) or not all(isinstance(n, str) for n in nets):
                raise ValueError(f"net {self.net!r}: expected a head name or a list of distinct names")
            for name in nets:
                try:
                    registry.load("heads", name)
                except Exception as exc:  # a PluginError naming the heads available
                    raise ValueError(f"net: {exc}") from None

        @property
        def nets(self) -> list[str]:
            return [self.net] if isinstance(self.net, str) else list(self.net)

    # ---- data ---------------------------------------------------------------------------------------------------

    def _splits_needed(self) -> list[tuple[str, str, str]]:
        """(domain, split, why) for every split the configured protocols read."""
        cfg = self.config
        need = []
        if "source_only" in cfg.protocols or "adapted" in cfg.protocols:
            need.append(("A", cfg.train_split, "the source train split"))
        if "target_only" in cfg.protocols:
            need.append(("B", cfg.train_split, "the target train split (target only)"))
        need += [("B", s, f"the target {s} split") for s in cfg.test_splits]
        return need

    @staticmethod
    def _where(source: Any, split: str, domain: str) -> str:
        return f"the {'source' if domain == 'A' else 'target'} {split} split ({_short(source)})"

    def _load(self, source: Any, split: str, domain: str):
        accepted = tuple(getattr(source, "splits", ("train", "test")))
        if split not in accepted:
            raise RecipeError(f"{_short(source)} has no split {split!r} (it has {', '.join(accepted)}); change "
                              f"task.train_split / task.test_splits", "task.test_splits")
        dataset = source.load(split)
        if len(dataset) == 0:
            raise DataError(f"{self._where(source, split, domain)} has no images")
        return dataset

    @classmethod
    def conformance_recipe(cls, workdir):
        """Eight generated 32 x 48 driving scenes per domain (RGB, thermal), one epoch of one MFNet head per
        protocol, scored on the test split."""
        scenes = {"name": "synthetic_driving", "size": [32, 48], "train": 8, "val": 2, "test": 4}
        return {"name": "segmentation_conformance", "seed": 0,
                "data": {"source": {**scenes, "modality": "rgb"}, "target": {**scenes, "modality": "thermal"},
                         "image_size": [32, 32], "load_size": [32, 48], "channels": 3},
                "method": {"name": "identity"}, "losses": {},
                "train": {"device": "cpu", "epochs": 1, "decay_epochs": 0},
                "task": {"epochs": 1, "batch_size": 4, "overlays": 2, "repeats": 1, "test_splits": ["test"]}}

    def check_data(self, source: Any, target: Any, domains: dict[str, Any] | None = None) -> None:
        """Every split the protocols read exists, has images with masks of the images' size and class ids in the
        class list (the sources' own ``check`` where they have one): one line naming the file otherwise, before
        any training."""
        try:
            self.config.check()
        except ValueError as exc:
            raise RecipeError(str(exc), "task") from None
        self._classes(source, target)
        for domain, split, _ in self._splits_needed():
            src = source if domain == "A" else target
            self._load(src, split, domain)
            check = getattr(src, "check", None)
            if callable(check):
                check(split)

    def _classes(self, source: Any, target: Any) -> tuple[str, ...]:
        names = {tuple(n) for n in (getattr(source, "class_names", None), getattr(target, "class_names", None))
                 if n is not None}
        if len(names) > 1:
            raise RecipeError(f"the source's classes {getattr(source, 'class_names')} differ from the target's "
                              f"{getattr(target, 'class_names')}; segmentation needs one class list", "data")
        return names.pop() if names else CLASS_NAMES

    def _size(self, env: TaskEnv) -> Any:
        size = self.config.encode_size
        return env.image_size if size is None else size

    def _stream(self, env: TaskEnv, protocol: str, dataset: Any, domain: str):
        """(inputs, targets) batches of one split as the protocol's head sees them."""
        size, bs = self._size(env), self.config.encode_batch
        if protocol == "adapted":
            return env.encoded(dataset, domain, size, bs, towards="B", with_targets=True)
        return env.batches(dataset, size, bs, with_targets=True)

    @staticmethod
    def _masks(targets: Any, where: str) -> torch.Tensor:
        mask = targets.get("mask") if isinstance(targets, dict) else targets
        if not isinstance(mask, torch.Tensor) or mask.ndim != 3:
            kind = type(targets).__name__
            raise DataError(f"{where} gives no masks (its targets collate to a {kind}, not an (N, H, W) tensor); "
                            f"segmentation needs a source with pixel labels, e.g. mfnet or synthetic_driving")
        return mask

    def _names(self, dataset: Any, start: int, n: int) -> list[str]:
        name = getattr(dataset, "name", None)
        return [name(i) if callable(name) else str(i) for i in range(start, start + n)]

    def _training_set(self, env: TaskEnv, protocol: str) -> _Set:
        domain = "B" if protocol == "target_only" else "A"
        source = env.target if domain == "B" else env.source
        dataset = self._load(source, self.config.train_split, domain)
        where = self._where(source, self.config.train_split, domain)
        xs, ys, names = [], [], []
        for x, t in self._stream(env, protocol, dataset, domain):
            masks = self._masks(t, where)
            xs.append(x.half())
            ys.append(masks.to(torch.uint8))
            names += self._names(dataset, len(names), x.shape[0])
        x, y = torch.cat(xs), torch.cat(ys)
        if x.ndim != 4:
            raise RecipeError(f"method {env.method_name!r} encodes to shape {tuple(x.shape[1:])}; segmentation "
                              f"needs (C, H, W) images", "task")
        return _Set(x, y, names)

    # ---- one head -----------------------------------------------------------------------------------------------

    def _precision(self, env: TaskEnv):
        if self.config.mixed_precision and getattr(env.precision, "dtype", None) is not None:
            return env.precision
        return None

    def _held_out(self, protocol: str, n: int) -> int:
        """How many of the ``n`` training images ``val_fraction`` holds out (the last ones)."""
        cfg = self.config
        if not cfg.val_fraction:
            return 0
        held = max(1, round(cfg.val_fraction * n))
        if n - held < cfg.batch_size:
            raise DataError(f"protocol {protocol!r}: {n} training images; holding out {held} (task.val_fraction "
                            f"{cfg.val_fraction}) leaves {n - held}, fewer than task.batch_size {cfg.batch_size}")
        return held

    @torch.no_grad()
    def _held_out_miou(self, env: TaskEnv, head: torch.nn.Module, x: torch.Tensor, y: torch.Tensor,
                       num_classes: int) -> float:
        """The head's mIoU (percent, the task's convention) on held-out training images ``x`` / ``y``."""
        device = torch.device(env.device)
        precision = self._precision(env)
        layout = torch.channels_last if precision is not None else torch.contiguous_format
        autocast = precision.autocast if precision is not None else contextlib.nullcontext
        head.eval()
        total = torch.zeros(num_classes, num_classes, dtype=torch.long)
        for xs, ys in zip(x.split(self.config.encode_batch), y.split(self.config.encode_batch)):
            with autocast():
                logits = head(xs.to(device).float().contiguous(memory_format=layout))
            pred = logits.argmax(1).cpu()
            for j in range(pred.shape[0]):
                total += M.confusion_matrix(pred[j], ys[j].long(), num_classes)
        miou = M.segmentation_scores(total, self.config.convention)["miou"]
        return 0.0 if miou is None else 100.0 * miou

    def _fit(self, env: TaskEnv, net: str, protocol: str, data: _Set, num_classes: int, seed: int
             ) -> tuple[torch.nn.Module, dict[str, Any]]:
        """Train one head; returns it and what its training recorded (``epochs`` run; with a held-out share the
        ``curve`` of (epoch, mean training loss, held-out mIoU), ``best_epoch`` and why it ``stopped``)."""
        cfg = self.config
        device = torch.device(env.device)
        precision = self._precision(env)
        total_n = data.x.shape[0]
        held = self._held_out(protocol, total_n)
        n = total_n - held
        if n < cfg.batch_size:
            raise DataError(f"protocol {protocol!r}: {n} training images, fewer than task.batch_size "
                            f"{cfg.batch_size} (the last partial batch is dropped)")
        per_epoch = n // cfg.batch_size
        title = f"{net} head ({protocol})" if cfg.repeats == 1 else f"{net} head ({protocol}, seed {seed})"
        info: dict[str, Any] = {"epochs": 0, "train_images": n, "held_out_images": held}
        curve: list[list[float]] = []
        best, best_epoch, best_state = -math.inf, 0, None
        # Seeded inside the block, the caller's random state restored after it.
        with HeadTraining(f"segmentation head ({protocol})", cfg.epochs * per_epoch, device, precision=precision,
                          progress=env.progress, seed=seed, title=title) as run:
            layout = run.layout
            shuffle = torch.Generator().manual_seed(seed)
            head_cls = registry.load("heads", net)
            head = head_cls(in_channels=int(data.x.shape[1]), num_classes=num_classes).to(device).float()
            head = head.to(memory_format=layout)
            run.optimizer(head.parameters(), cfg.optimizer, cfg.lr, momentum=cfg.momentum,
                          weight_decay=cfg.weight_decay)
            for epoch in range(cfg.epochs):
                run.set_lr(cfg.lr * cfg.lr_decay ** epoch)
                head.train()
                order = torch.randperm(n, generator=shuffle)[: per_epoch * cfg.batch_size]
                loss_sum = torch.zeros((), dtype=torch.float64)
                for idx in order.split(cfg.batch_size):
                    xs, ys = [], []
                    for i in idx.tolist():
                        x, y = data.x[i], data.y[i]
                        x, y = crop_rescale(x, y, cfg.crop_rate, shuffle)
                        if cfg.flip and torch.rand((), generator=shuffle).item() < 0.5:
                            x, y = x.flip(-1), y.flip(-1)
                        xs.append(x)
                        ys.append(y)
                    x = torch.stack(xs).to(device).float().contiguous(memory_format=layout)
                    y = torch.stack(ys).to(device).long()
                    with run.autocast():
                        logits = head(x)
                    # Cross entropy over all classes, unlabeled included, as the MFNet code trains.
                    loss = F.cross_entropy(logits.float(), y)
                    run.step(loss, epoch + 1)
                    loss_sum += loss.detach().double().cpu()
                info["epochs"] = epoch + 1
                if not held:
                    continue
                score = self._held_out_miou(env, head, data.x[n:], data.y[n:], num_classes)
                curve.append([epoch + 1, round(float(loss_sum) / per_epoch, 5), round(score, 3)])
                if score > best:
                    best, best_epoch = score, epoch + 1
                    best_state = {k: v.detach().clone() for k, v in head.state_dict().items()}
                elif cfg.patience and epoch + 1 - best_epoch >= cfg.patience:
                    break
        if held:
            stopped = "patience" if info["epochs"] < cfg.epochs else "budget"
            info.update(curve=curve, best_epoch=best_epoch, best_held_out_miou=best, stopped=stopped)
            head.load_state_dict(best_state)
            why = (f"no gain for {cfg.patience} epochs" if stopped == "patience"
                   else f"the budget of {cfg.epochs} epochs reached"
                   + (", still improving" if cfg.epochs - best_epoch < max(cfg.patience, 1) else ""))
            env.log(f"{title}: best held-out mIoU {best:.1f} at epoch {best_epoch} of {info['epochs']} "
                    f"({held} held-out images); stopped: {why}")
        head.eval()  # scored as the held-out criterion chose it (or the last epoch): no test split selects
        return head, info

    def _inference_path(self, env: TaskEnv) -> str:
        """The line ``run`` logs once: how this package's heads are scored here, and why."""
        precision = self._precision(env)
        bf16 = precision is not None and precision.dtype == torch.bfloat16
        dtype = torch.bfloat16 if bf16 else torch.float32
        layout = ", channels_last" if precision is not None else ""
        head = (f"segmentation heads scored as prepared copies (batch norm folded, {'bf16' if bf16 else 'fp32'}"
                f"{layout})")
        if torch.device(env.device).type != "cpu":
            return head
        if fused_conv_available(dtype):
            return f"{head} with fused oneDNN convolutions"
        return f"{head} with plain convolutions: {fused_conv(dtype).reason}"

    @torch.no_grad()
    def _score(self, env: TaskEnv, protocol: str, head: torch.nn.Module, dataset: Any, where: str,
               num_classes: int, keep: set[int]) -> tuple[torch.Tensor, list[dict], dict[int, torch.Tensor]]:
        """The split's confusion matrix, per-image figures, and the predictions of the images in ``keep``."""
        device = torch.device(env.device)
        precision = self._precision(env)
        layout = torch.channels_last if precision is not None else torch.contiguous_format
        autocast = precision.autocast if precision is not None else contextlib.nullcontext
        if self.config.fast_inference and isinstance(head, _SegmentationNet):
            bf16 = precision is not None and precision.dtype == torch.bfloat16
            head = prepare_for_inference(head, dtype=torch.bfloat16 if bf16 else None,
                                         channels_last=precision is not None)
            if bf16:
                autocast = contextlib.nullcontext  # the prepared copy computes in bf16 itself
        total = torch.zeros(num_classes, num_classes, dtype=torch.long)
        per_image: list[dict] = []
        kept: dict[int, torch.Tensor] = {}
        start = 0
        for x, t in self._stream(env, protocol, dataset, "B"):
            truth = self._masks(t, where)
            with autocast():
                logits = head(x.to(device).contiguous(memory_format=layout))
            pred = logits.argmax(1).cpu()
            names = self._names(dataset, start, x.shape[0])
            for j in range(x.shape[0]):
                i = start + j
                try:
                    cm = M.confusion_matrix(pred[j], truth[j], num_classes)
                except ValueError as exc:
                    raise DataError(f"{where}, image {names[j]!r}: {exc}") from None
                total += cm
                s = M.json_scores(M.segmentation_scores(cm, self.config.convention))  # percent
                per_image.append({"name": names[j], "pixel_accuracy": s["pixel_accuracy"],
                                  "mIoU": s["miou"], "iou": s["iou"]})
                if i in keep:
                    kept[i] = pred[j].to(torch.uint8)
            start += x.shape[0]
        return total, per_image, kept

    # ---- the table ----------------------------------------------------------------------------------------------

    def _accuracies(self, scores: dict) -> list[float | None]:
        return scores["recall"] if self.config.accuracy == "recall" else scores["accuracy"]

    def _class_average(self, scores: dict) -> float | None:
        """The mean of the per-class accuracies the table shows, over the classes where one is defined."""
        values = [v for v in self._accuracies(scores) if v is not None]
        return sum(values) / len(values) if values else None

    def _row(self, scores: dict, classes: tuple[str, ...]) -> dict[str, float]:
        row = {}
        accuracies = self._accuracies(scores)
        for k, name in enumerate(classes):
            if name in TABLE_TITLES and accuracies[k] is not None:
                # undefined (no pixel of the class in the split): left out, shown as "-"
                row[TABLE_TITLES[name]] = 100.0 * accuracies[k]
        for key, value in (("avg", self._class_average(scores)), ("mIoU", scores["miou"])):
            if value is not None:
                row[key] = 100.0 * value
        return row

    def _row_key(self, net: str, protocol: str, split: str) -> str:
        first = self.config.test_splits[0]
        key = protocol if split == first else f"{protocol}.{SPLIT_TITLES.get(split, split)}"
        return key if len(self.config.nets) == 1 else f"{net}:{key}"

    def _row_title(self, env: TaskEnv, net: str, protocol: str, split: str | None) -> str:
        title = {"source_only": "Source only", "target_only": "Target only"}.get(protocol)
        if title is None:
            title = {"cyclegan": "CycleGAN", "mdi": "MDI", "identity": "Identity"}.get(env.method_name,
                                                                                     env.method_name)
        if len(self.config.nets) > 1:
            title = f"{NET_TITLES.get(net, net)} {title}"
        suffix = SPLIT_TITLES.get(split, split) if split is not None else ""
        return title if split == self.config.test_splits[0] or not suffix else f"{title} ({suffix})"

    @staticmethod
    def _head_seed(env: TaskEnv):
        if torch.device(env.device).type == "cuda":
            index = torch.device(env.device).index
            return torch.random.fork_rng(devices=[index if index is not None else torch.cuda.current_device()])
        return torch.random.fork_rng(devices=[])

    def run(self, env: TaskEnv) -> TaskResult:
        """Train and score one head per configured net and protocol (``repeats`` heads each).

        Returns:
            ``rows``: ``protocol`` (the first test split) and ``protocol.day`` / ``protocol.night`` (the others;
            prefixed ``net:`` when several nets run) -> per-class accuracy of the nine classes, ``avg`` (class
            average) and ``mIoU`` in percent (with ``avg_std`` / ``mIoU_std`` over several heads); ``details``:
            per net, protocol and split the full scores (per-class IoU, accuracy and precision, pixel accuracy),
            the summed confusion matrix, sizes, timings. Files under ``run_dir/segmentation``: ``per_image.csv``
            and ``overlays_<split>.png``.
        """
        cfg = self.config
        try:
            cfg.check()
        except ValueError as exc:
            raise RecipeError(str(exc), "task") from None
        classes = self._classes(env.source, env.target)
        k = len(classes)
        if cfg.fast_inference:
            env.log(self._inference_path(env))
        tests = {s: self._load(env.target, s, "B") for s in cfg.test_splits}
        keep = {s: self._overlay_indices(len(d)) for s, d in tests.items()}
        rows: dict[str, dict[str, float]] = {}
        titles: dict[str, str] = {}
        details: dict[str, Any] = {"convention": cfg.convention, "accuracy": cfg.accuracy, "nets": cfg.nets,
                                   "classes": list(classes),
                                   "encode_size": cfg.encode_size, "results": {}}
        csv_rows: list[dict] = []
        predictions: dict[str, dict[str, dict[int, torch.Tensor]]] = {s: {} for s in tests}
        for protocol in cfg.protocols:
            t0 = time.perf_counter()
            data = self._training_set(env, protocol)
            encode_s = time.perf_counter() - t0
            for net in cfg.nets:
                totals = {s: torch.zeros(k, k, dtype=torch.long) for s in tests}
                heads = []
                for r in range(cfg.repeats):
                    seed = env.seed + r
                    # fork_rng: seeding a head must not change the random state of the caller (the core's run).
                    with self._head_seed(env):
                        t1 = time.perf_counter()
                        head, fitted = self._fit(env, net, protocol, data, k, seed)
                        per_head: dict[str, Any] = {"seed": seed, "train_seconds": time.perf_counter() - t1,
                                                    **fitted, "splits": {}}
                        for split, dataset in tests.items():
                            where = self._where(env.target, split, "B")
                            first = r == 0 and net == cfg.nets[0]
                            cm, per_image, kept = self._score(env, protocol, head, dataset, where, k,
                                                              keep[split] if first else set())
                            totals[split] += cm
                            sc = M.segmentation_scores(cm, cfg.convention)
                            avg = self._class_average(sc)
                            per_head["splits"][split] = {
                                "mIoU": None if sc["miou"] is None else 100.0 * sc["miou"],
                                "avg": None if avg is None else 100.0 * avg}
                            if first:
                                predictions[split][protocol] = kept
                            for item in per_image:
                                csv_rows.append({"net": net, "protocol": protocol, "seed": seed, "split": split,
                                                 **item})
                    heads.append(per_head)
                    del head
                out: dict[str, Any] = {"train_size": int(data.x.shape[0]), "input_channels": int(data.x.shape[1]),
                                       "input_size": list(data.x.shape[-2:]), "encode_seconds": encode_s,
                                       "heads": heads, "splits": {}}
                for split, cm in totals.items():
                    scores = M.segmentation_scores(cm, cfg.convention, class_names=classes)
                    row = self._row(scores, classes)
                    if cfg.repeats > 1:
                        for name in ("mIoU", "avg"):
                            values = torch.tensor([h["splits"][split][name] for h in heads
                                                   if h["splits"][split][name] is not None], dtype=torch.float64)
                            if values.numel() > 1:
                                row[name] = float(values.mean())
                                row[f"{name}_std"] = float(values.std())
                    key = self._row_key(net, protocol, split)
                    rows[key] = row
                    titles[key] = self._row_title(env, net, protocol, split)
                    out["splits"][split] = {"test_size": len(tests[split]), "scores": M.json_scores(scores),
                                            "confusion_matrix": cm.tolist()}
                details["results"].setdefault(net, {})[protocol] = out
            del data
        self._write_files(env, tests, keep, predictions, classes, csv_rows)
        # Grouped as Table II is: per net, the protocols of one split, then the next split.
        order = [self._row_key(n, p, s) for n in cfg.nets for s in tests for p in cfg.protocols]
        nets = "/".join(NET_TITLES.get(n, n) for n in cfg.nets)
        title = f"Segmentation {_short(env.source)} -> {_short(env.target)}: {nets}, per-class accuracy, mIoU (%)"
        return TaskResult(task="segmentation", rows={key: rows[key] for key in order}, details=details,
                          title=title, row_titles={key: titles[key] for key in order})

    # ---- the run report -----------------------------------------------------------------------------------------

    def report_sections(self, result: TaskResult, files: Path) -> list[ReportSection]:
        """The overlay grids the run wrote (``segmentation/overlays_<split>.png``, each with its class legend) and,
        per net and test split, the per-class IoU of every protocol as grouped bars drawn from the details."""
        from .plots import iou_bars_png

        d = result.details if isinstance(result.details, dict) else {}
        results = d.get("results") if isinstance(d.get("results"), dict) else {}
        nets = [n for n in (d.get("nets") or list(results)) if isinstance(results.get(n), dict)]
        splits: list[str] = []
        for net in nets:
            for out in results[net].values():
                splits += [s for s in (out.get("splits") or {}) if s not in splits]

        def title(net: str, protocol: str) -> str:
            """The protocol's row title without a split suffix (the first test split's row)."""
            key = self._row_key(net, protocol, self.config.test_splits[0])
            return result.row_titles.get(key) or PROTOCOL_TITLES.get(protocol, protocol)

        figures: list[ReportFigure] = []
        folder = Path(files) / "segmentation"
        shown = [s for s in splits if (folder / f"overlays_{s}.png").is_file()]
        shown += sorted(p.stem.removeprefix("overlays_") for p in folder.glob("overlays_*.png")
                        if p.stem.removeprefix("overlays_") not in shown)
        first_net = nets[0] if nets else None
        for split in shown:
            protocols = list(results.get(first_net, {})) if first_net else []
            heads = ", ".join(title(first_net, p) for p in protocols) if protocols else "each protocol"
            seed = next((out["heads"][0].get("seed") for out in results.get(first_net, {}).values()
                         if out.get("heads")), None)
            which = f"{NET_TITLES.get(first_net, first_net)} head" if first_net else "head"
            if seed is not None:
                which += f" of seed {seed}"
            size = next((out["splits"][split].get("test_size") for out in results.get(first_net, {}).values()
                         if split in (out.get("splits") or {})), None)
            of = f", {min(self.config.overlays, size)} of its {size} images" if isinstance(size, int) else ""
            figures.append(ReportFigure(
                f"Predictions on the target {split} split{of}: a row per image, named above it. Columns: the input "
                f"(RGB and thermal side by side where the images have both), its ground truth, then the prediction "
                f"of each protocol ({heads}; the {which}), every mask tinted over the grey (thermal) image. The "
                f"legend under the grid names the colour of every class; unlabeled is left untinted.",
                path=folder / f"overlays_{split}.png"))
        classes = [str(c) for c in d.get("classes") or []]
        convention = d.get("convention")
        for net in nets:
            for split in splits:
                series: dict[str, list[float | None]] = {}
                test_size, repeats = None, 0
                for protocol, out in results[net].items():
                    part = (out.get("splits") or {}).get(split)
                    scores = part.get("scores") if isinstance(part, dict) else None
                    iou = scores.get("iou") if isinstance(scores, dict) else None
                    if not isinstance(iou, list) or (classes and len(iou) != len(classes)):
                        continue
                    miou = scores.get("miou")
                    label = title(net, protocol)
                    series[f"{label} (mIoU {miou:.1f})" if isinstance(miou, (int, float)) else label] = iou
                    test_size = part.get("test_size", test_size)
                    repeats = max(repeats, len(out.get("heads") or []))
                if not series:
                    continue
                names = classes or [f"class {i}" for i in range(len(next(iter(series.values()))))]
                net_title = NET_TITLES.get(net, net)
                png = iou_bars_png(names, series, title=f"{net_title}, target {split} split: per-class IoU")
                pooled = f"the confusion matrix summed over the {repeats} heads" if repeats > 1 else \
                    "the confusion matrix of the split"
                unlabeled = " Unlabeled has no IoU under the MFNet code's convention (n/a)." \
                    if convention == "mfnet" else ""
                images = f" ({test_size} images)" if test_size else ""
                figures.append(ReportFigure(
                    f"{net_title} heads on the target {split} split{images}: per-class IoU. x: the class; y: its "
                    f"intersection over union (%), one bar per protocol (the legend gives each protocol's mIoU), "
                    f"from {pooled}; n/a: no figure (no pixel of the class in the split, or not scored)."
                    f"{unlabeled}", png=png))
        if not figures:
            return []
        return [ReportSection(result.title or result.task, figures)]

    # ---- files --------------------------------------------------------------------------------------------------

    def _overlay_indices(self, n: int) -> set[int]:
        m = min(self.config.overlays, n)
        return {round(i * (n - 1) / max(m - 1, 1)) for i in range(m)} if m else set()

    def _write_files(self, env: TaskEnv, tests: dict, keep: dict, predictions: dict, classes: tuple[str, ...],
                     csv_rows: list[dict]) -> None:
        if env.run_dir is None:
            return
        from .plots import save_overlays

        out = Path(env.run_dir) / "segmentation"
        out.mkdir(parents=True, exist_ok=True)
        fields = ["net", "protocol", "seed", "split", "name", "pixel_accuracy", "mIoU"] + \
            [f"iou_{c}" for c in classes]
        tmp = out / "per_image.csv.tmp"
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields)
            writer.writeheader()
            for row in csv_rows:
                iou = row.get("iou") or [None] * len(classes)
                writer.writerow({**{k: row[k] for k in fields[:7]},
                                 **{f"iou_{c}": ("" if v is None else f"{v:.4f}") for c, v in zip(classes, iou)}})
        os.replace(tmp, out / "per_image.csv")
        for split, dataset in tests.items():
            indices = sorted(keep[split])
            if not indices:
                continue
            images, truths = [], []
            for i in indices:
                image, target = dataset[i]
                size = self._size(env)
                hw = None if size == NATIVE else size
                images.append(resize(image, hw))  # RGB + thermal (4 channels) are shown side by side
                mask = target.get("mask") if isinstance(target, dict) else target
                truths.append(resize_target(mask, hw) if hw is not None else mask)
            preds = {self._row_title(env, self.config.nets[0], p, None): [predictions[split][p][i] for i in indices]
                     for p in self.config.protocols if p in predictions[split]}
            names = self._names(dataset, 0, len(dataset))
            save_overlays(out / f"overlays_{split}.png", images, truths, preds, list(classes),
                          titles=[names[i] for i in indices])

