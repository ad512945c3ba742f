"""Image preparation shared by training and evaluation, identical for every domain.

Training follows CycleGAN's ``resize_and_crop``: resize to ``load_size``, take a random ``image_size`` crop, flip
horizontally with probability 1/2. Evaluation only resizes to ``image_size``. Both then map [0, 1] to [-1, 1]
(the generators end in tanh). The same function serves both domains, so no domain gets its own statistics — a
known cause of broken MNIST <-> USPS results elsewhere.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..errors import DataError

__all__ = ["to_model_range", "from_model_range", "resize", "augment", "match_channels", "prepare"]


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


def resize(x: torch.Tensor, size: int, interpolation: str = "bilinear") -> torch.Tensor:
    """Antialiased resize of a (C, H, W) or (N, C, H, W) batch in [0, 1] to ``size x size``.

    ``interpolation`` is ``"bilinear"`` or ``"bicubic"`` (the official CycleGAN code's PIL bicubic); bicubic
    overshoots at edges, so its result is clamped back to [0, 1] as an 8-bit PIL image would be.
    """
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"unknown interpolation {interpolation!r}; expected one of {', '.join(INTERPOLATIONS)}")
    squeeze = x.ndim == 3
    if squeeze:
        x = x.unsqueeze(0)
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode=interpolation, align_corners=False, antialias=True)
        if interpolation == "bicubic":
            x = x.clamp(0.0, 1.0)
    return x.squeeze(0) if squeeze else x


def prepare(x: torch.Tensor, channels: int, image_size: int, interpolation: str = "bilinear") -> torch.Tensor:
    """Evaluation preparation of a (C, H, W) image or (N, C, H, W) batch in [0, 1]: ``channels`` channels,
    resized to ``image_size``, mapped to [-1, 1]."""
    return to_model_range(resize(match_channels(x, channels), image_size, interpolation))


def augment(x: torch.Tensor, load_size: int, image_size: int, flip: bool, generator: torch.Generator,
            interpolation: str = "bilinear") -> torch.Tensor:
    """Resize a (C, H, W) image to ``load_size``, random-crop ``image_size``, maybe flip; draws from ``generator``."""
    x = resize(x, load_size, interpolation)
    if load_size > image_size:
        top = int(torch.randint(0, load_size - image_size + 1, (), generator=generator))
        left = int(torch.randint(0, load_size - image_size + 1, (), generator=generator))
        x = x[:, top:top + image_size, left:left + image_size]
    if flip and torch.rand((), generator=generator).item() < 0.5:
        x = x.flip(-1)
    return x
