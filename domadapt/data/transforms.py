"""Image preparation shared by training and evaluation, identical for every domain.

Training follows CycleGAN's ``resize_and_crop``: resize to ``load_size``, take a random ``image_size`` crop, flip
horizontally with probability 1/2. Evaluation only resizes to ``image_size``. Both then map [0, 1] to [-1, 1]
(the generators end in tanh). The same function serves both domains, so no domain gets its own statistics — a
known cause of broken MNIST <-> USPS results elsewhere.
"""

from __future__ import annotations

import functools
import math

import torch
import torch.nn.functional as F

from ..errors import DataError

__all__ = ["to_model_range", "from_model_range", "resize", "resize_target", "carry_target", "augment",
           "match_channels", "prepare", "size_hw", "Size"]

# An image size: one int for a square, or (height, width).
Size = int | tuple[int, int] | list[int]


def size_hw(size: Size) -> tuple[int, int]:
    """``(height, width)`` of a size given as one int (a square) or as a (height, width) pair.

    Raises:
        ValueError: when ``size`` is neither.
    """
    if isinstance(size, int) and not isinstance(size, bool):
        return size, size
    if isinstance(size, (tuple, list)) and len(size) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                                   for v in size):
        return int(size[0]), int(size[1])
    raise ValueError(f"image size {size!r} is neither an int nor a [height, width] pair of ints")


def to_model_range(x: torch.Tensor) -> torch.Tensor:
    """[0, 1] -> [-1, 1]."""
    return x * 2.0 - 1.0


def from_model_range(x: torch.Tensor) -> torch.Tensor:
    """[-1, 1] -> [0, 1]."""
    return (x + 1.0) / 2.0


def match_channels(x: torch.Tensor, channels: int) -> torch.Tensor:
    """Repeat a grey image to ``channels`` or average colour to one channel; (..., C, H, W)."""
    c = x.shape[-3]
    if c == channels:
        return x
    if c == 1:
        return x.expand(*x.shape[:-3], channels, *x.shape[-2:]).contiguous()
    if channels == 1:
        return x.mean(dim=-3, keepdim=True)
    raise DataError(f"cannot convert {c}-channel images to {channels} channels; set data.channels to {c} or 1")


INTERPOLATIONS = ("bilinear", "bicubic")


def resize(x: torch.Tensor, size: Size | None, interpolation: str = "bilinear") -> torch.Tensor:
    """Antialiased resize of a (C, H, W) or (N, C, H, W) batch in [0, 1] to ``size`` (an int: a square;
    ``(height, width)``; ``None``: left at its own size).

    ``interpolation`` is ``"bilinear"`` or ``"bicubic"`` (the official CycleGAN code's PIL bicubic); bicubic
    overshoots at edges, so its result is clamped back to [0, 1] as an 8-bit PIL image would be.
    """
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"unknown interpolation {interpolation!r}; expected one of {', '.join(INTERPOLATIONS)}")
    if size is None:
        return x
    hw = size_hw(size)
    squeeze = x.ndim == 3
    if squeeze:
        x = x.unsqueeze(0)
    if tuple(x.shape[-2:]) != hw:
        x = F.interpolate(x, size=hw, mode=interpolation, align_corners=False, antialias=True)
        if interpolation == "bicubic":
            x = x.clamp(0.0, 1.0)
    return x.squeeze(0) if squeeze else x


@functools.lru_cache(maxsize=256)
def _nearest_index(n_in: int, n_out: int) -> torch.Tensor:
    # Output pixel i samples the input pixel under its centre, (i + 0.5) * n_in / n_out. The centres are summed
    # step by step in double precision, as PIL's NEAREST does (OpenCV's INTER_NEAREST_EXACT agrees with it), so
    # a centre that lands on a pixel border falls the same way and masks resized here equal masks resized by
    # either library, pixel for pixel.
    step = n_in / n_out
    index, centre = [], 0.5 * step
    for _ in range(n_out):
        index.append(min(int(math.floor(centre)), n_in - 1))
        centre += step
    return torch.tensor(index, dtype=torch.long)


def resize_target(mask: torch.Tensor, size: Size | None) -> torch.Tensor:
    """Nearest-neighbour resize of a spatial target (..., H, W) — a class-id mask, any dtype — to ``size``.

    Values are only ever copied, never interpolated or cast: a mask of class ids stays a mask of the same ids
    and dtype. ``None`` leaves it as it is.
    """
    if size is None:
        return mask
    h, w = size_hw(size)
    if mask.ndim < 2:
        raise ValueError(f"a spatial target needs (..., H, W); got shape {tuple(mask.shape)}")
    if tuple(mask.shape[-2:]) == (h, w):
        return mask
    rows = _nearest_index(mask.shape[-2], h)
    cols = _nearest_index(mask.shape[-1], w)
    return mask.index_select(-2, rows).index_select(-1, cols)


def _is_spatial(target: object) -> bool:
    return isinstance(target, torch.Tensor) and target.ndim >= 2


def carry_target(target: object, image_hw: tuple[int, int], fn) -> object:
    """Apply ``fn`` (a geometric change of the image: crop, flip, resize) to every spatial part of ``target``.

    A tensor of two or more dimensions is spatial: its last two must be the image's ``image_hw`` (else
    ValueError naming both), and ``fn`` gets it. A dict is carried key by key, a list or tuple item by item.
    Anything else (a class id, a position, a file name, ``None``, a 0-d or 1-d tensor) is returned unchanged.
    """
    if _is_spatial(target):
        if tuple(target.shape[-2:]) != tuple(image_hw):
            raise ValueError(f"a target of shape {tuple(target.shape)} does not match its image of size "
                             f"{image_hw[0]}x{image_hw[1]}; masks must have the image's height and width")
        return fn(target)
    if isinstance(target, dict):
        return {k: carry_target(v, image_hw, fn) for k, v in target.items()}
    if isinstance(target, (list, tuple)) and any(_is_spatial(v) or isinstance(v, dict) for v in target):
        return type(target)(carry_target(v, image_hw, fn) for v in target)
    return target


def prepare(x: torch.Tensor, channels: int, image_size: Size | None, interpolation: str = "bilinear"
            ) -> torch.Tensor:
    """Evaluation preparation of a (C, H, W) image or (N, C, H, W) batch in [0, 1]: ``channels`` channels,
    resized to ``image_size`` (``None``: kept at its native size), mapped to [-1, 1]."""
    return to_model_range(resize(match_channels(x, channels), image_size, interpolation))


_NO_TARGET = object()


def augment(x: torch.Tensor, load_size: Size, image_size: Size, flip: bool, generator: torch.Generator,
            interpolation: str = "bilinear", target: object = _NO_TARGET):
    """Resize a (C, H, W) image to ``load_size``, random-crop ``image_size``, maybe flip; draws from ``generator``.

    Sizes are an int (a square) or (height, width). A square crop draws its top then its left offset, as before
    non-square sizes existed, so square recipes see the same crops.

    With ``target`` (an item's target: a mask, a dict holding masks, a class id, ...), returns ``(image,
    target)``: every spatial part of the target (:func:`carry_target`) gets the same resize (nearest neighbour,
    :func:`resize_target`), crop and flip as the image; the rest is unchanged. The random draws are the same
    with or without a target, so carrying masks does not change the images a seed gives.
    """
    (lh, lw), (h, w) = size_hw(load_size), size_hw(image_size)
    carry = target is not _NO_TARGET
    if carry:
        target = carry_target(target, tuple(x.shape[-2:]), lambda m: resize_target(m, (lh, lw)))
    x = resize(x, (lh, lw), interpolation)
    if lh > h or lw > w:
        top = int(torch.randint(0, lh - h + 1, (), generator=generator))
        left = int(torch.randint(0, lw - w + 1, (), generator=generator))
        x = x[:, top:top + h, left:left + w]
        if carry:
            target = carry_target(target, (lh, lw), lambda m: m[..., top:top + h, left:left + w])
    if flip and torch.rand((), generator=generator).item() < 0.5:
        x = x.flip(-1)
        if carry:
            target = carry_target(target, tuple(x.shape[-2:]), lambda m: m.flip(-1))
    return (x, target) if carry else x
