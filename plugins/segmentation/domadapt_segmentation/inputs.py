"""What a segmentation head reads: a split loaded and named, its batches as the protocol's head sees them (raw, or
encoded by the method for ``adapted``), their masks and image names, the protocol's training images held in memory
(:class:`TrainingSet`), and the official MFNet training crop (:func:`crop_rescale`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch

from domadapt.plugin import DataError, RecipeError, TaskEnv, resize_target

if TYPE_CHECKING:
    from .task import SegmentationTask


def short_name(source: Any) -> str:
    """A source's name in messages and titles: its ``short_name``, else its class name without ``Dataset``."""
    return getattr(source, "short_name", None) or type(source).__name__.removesuffix("Dataset")


def describe_split(source: Any, split: str, domain: str) -> str:
    """How messages name a split: ``the target test split (SyntheticDriving)``."""
    return f"the {'source' if domain == 'A' else 'target'} {split} split ({short_name(source)})"


def load_split(source: Any, split: str, domain: str):
    """The split of ``source``; a one-line error where the source has no such split or it holds no image."""
    accepted = tuple(getattr(source, "splits", ("train", "test")))
    if split not in accepted:
        raise RecipeError(f"{short_name(source)} has no split {split!r} (it has {', '.join(accepted)}); change "
                          f"task.train_split / task.test_splits", "task.test_splits")
    dataset = source.load(split)
    if len(dataset) == 0:
        raise DataError(f"{describe_split(source, split, domain)} has no images")
    return dataset


def encode_size(cfg: SegmentationTask.Config, env: TaskEnv) -> Any:
    """The size inputs are prepared, encoded and scored at: ``encode_size``, null meaning the recipe's."""
    size = cfg.encode_size
    return env.image_size if size is None else size


def head_batches(cfg: SegmentationTask.Config, env: TaskEnv, protocol: str, dataset: Any, domain: str):
    """(inputs, targets) batches of one split as the protocol's head sees them."""
    size, bs = encode_size(cfg, env), cfg.encode_batch
    if protocol == "adapted":
        return env.encoded(dataset, domain, size, bs, towards="B", with_targets=True)
    return env.batches(dataset, size, bs, with_targets=True)


def target_masks(targets: Any, where: str) -> torch.Tensor:
    """The (N, H, W) class ids of a batch's targets; a one-line error naming ``where`` if it has none."""
    mask = targets.get("mask") if isinstance(targets, dict) else targets
    if not isinstance(mask, torch.Tensor) or mask.ndim != 3:
        kind = type(targets).__name__
        raise DataError(f"{where} gives no masks (its targets collate to a {kind}, not an (N, H, W) tensor); "
                        f"segmentation needs a source with pixel labels, e.g. mfnet or synthetic_driving")
    return mask


def image_names(dataset: Any, start: int, n: int) -> list[str]:
    """The names of the ``n`` images from index ``start`` (the indices where the dataset names none)."""
    name = getattr(dataset, "name", None)
    return [name(i) if callable(name) else str(i) for i in range(start, start + n)]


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
class TrainingSet:
    """A protocol's training inputs held in memory: (N, C, H, W) float16 and (N, H, W) uint8 class ids."""

    x: torch.Tensor
    y: torch.Tensor
    names: list[str]


def training_set(cfg: SegmentationTask.Config, env: TaskEnv, protocol: str) -> TrainingSet:
    """The protocol's training images (encoded for ``adapted``) and masks, read once and held in memory."""
    domain = "B" if protocol == "target_only" else "A"
    source = env.target if domain == "B" else env.source
    dataset = load_split(source, cfg.train_split, domain)
    where = describe_split(source, cfg.train_split, domain)
    xs, ys, names = [], [], []
    for x, t in head_batches(cfg, env, protocol, dataset, domain):
        masks = target_masks(t, where)
        xs.append(x.half())
        ys.append(masks.to(torch.uint8))
        names += image_names(dataset, len(names), x.shape[0])
    x, y = torch.cat(xs), torch.cat(ys)
    if x.ndim != 4:
        raise RecipeError(f"method {env.method_name!r} encodes to shape {tuple(x.shape[1:])}; segmentation "
                          f"needs (C, H, W) images", "task")
    return TrainingSet(x, y, names)
