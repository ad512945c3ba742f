"""Registered data-augmentation transforms (plugins in ``domadapt.transforms``), named in a recipe.

A recipe names a list of transforms with their options; the pipeline builds that list once and applies the
same list to every domain, so no domain is augmented differently from another. Each transform is a
:class:`Transform`: an object with an optional ``Config`` dataclass of options, called as
``transform(x, g, image_size)`` where

* ``x`` is one image, a (C, H, W) float32 tensor in [0, 1] with C = 1 or 3;
* ``g`` is a ``torch.Generator`` from which every random draw is taken;
* ``image_size`` is the recipe's training size ``(height, width)`` (only ``crop`` uses it);

and which returns a (C, H', W') float32 tensor in [0, 1]. :func:`apply_all` applies a list in order.

Every draw comes from ``g``: no transform touches the global random state (``torch.random.get_rng_state()`` is
the same before and after), so what an item becomes is a pure function of its generator's seed. The pipeline
seeds one generator per item from ``(seed, epoch, position)``. The draws each transform makes, in order:

* ``flip`` (:class:`Flip`): one ``torch.rand(())``; flips when it is below ``p``.
* ``crop`` (:class:`RandomCrop`): ``torch.randint(0, H - h + 1, ())`` for the top, then
  ``torch.randint(0, W - w + 1, ())`` for the left.
* ``color_jitter`` (:class:`ColorJitter`): four ``torch.rand(())`` — brightness, contrast, saturation, hue —
  always all four, whatever the options and the number of channels.
* ``perspective`` (:class:`FourCornerPerspective`): when ``p < 1``, one ``torch.rand(())`` first (applied when it
  is below ``p``; when not applied nothing more is drawn); then eight ``torch.rand(())``: x then y of the
  top-left, bottom-left, top-right and bottom-right points.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import torch

from ..config import bounded
from ..hardware import skip_unusable_triton

# torchvision imports torch._dynamo, and torch._dynamo imports triton wherever the package is installed: about 75 MB
# resident in every process that builds a data pipeline, for a compiler that only runs on a GPU. Where none is
# visible it is kept out first (the trainer's own call, before the first optimiser step, would come too late).
skip_unusable_triton()
from torchvision.transforms.v2 import InterpolationMode  # noqa: E402
from torchvision.transforms.v2 import functional as TF  # noqa: E402

__all__ = ["Transform", "Flip", "RandomCrop", "ColorJitter", "FourCornerPerspective", "apply_all"]


def _check_image(x: torch.Tensor, name: str) -> None:
    if not isinstance(x, torch.Tensor) or x.ndim != 3 or x.shape[0] not in (1, 3):
        shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"{name} expects one (C, H, W) image with C = 1 or 3; got {shape}")


def _uniform(g: torch.Generator, lo: float, hi: float) -> float:
    """One draw from ``g``, uniform in [lo, hi] (exactly ``lo`` when ``lo == hi``)."""
    return lo + (hi - lo) * float(torch.rand((), generator=g))


class Transform:
    """Base class of the augmentation transforms.

    Subclasses set ``Config`` (a dataclass of options, every field with a default) when they have options and
    implement :meth:`__call__`, drawing all their randomness from the generator they are given.

    Class attributes:
        Config: the dataclass of the transform's options (``None``: it takes none).
        former_names: names the plugin had before a rename; a recipe that uses one still resolves to it, with a
            one-line deprecation message.
    """

    Config: ClassVar[type | None] = None
    former_names: ClassVar[tuple[str, ...]] = ()  # names before a rename (registry.current_name)

    def __init__(self, config: Any = None):
        self.config = config if config is not None or self.Config is None else self.Config()

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """Plain options (as a recipe would give them, minus ``name``) for a tiny instance the conformance kit
        (:mod:`domadapt.testing`) checks; files it needs go under ``workdir``, an empty folder. Default: ``{}``,
        the defaults."""
        return {}

    def __call__(self, x: torch.Tensor, g: torch.Generator, image_size: tuple[int, int]) -> torch.Tensor:
        """Transform one (C, H, W) image in [0, 1]; return a (C, H', W') image in [0, 1]."""
        raise NotImplementedError  # pragma: no cover - interface

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config!r})" if self.config is not None else f"{type(self).__name__}()"


class Flip(Transform):
    """Horizontal flip with probability ``p``; one draw per call, whether it flips or not."""

    @dataclass
    class Config:
        p: float = bounded(0.5, min=0.0, max=1.0, doc="probability of flipping")

    def __call__(self, x, g, image_size):
        _check_image(x, "flip")
        if float(torch.rand((), generator=g)) < self.config.p:
            return x.flip(-1)
        return x


class RandomCrop(Transform):
    """A random ``image_size`` crop; draws the top offset, then the left one.

    Raises:
        ValueError: naming both sizes when the image is smaller than ``image_size`` on a side.
    """

    def __call__(self, x, g, image_size):
        _check_image(x, "crop")
        h, w = int(image_size[0]), int(image_size[1])
        height, width = x.shape[-2:]
        if height < h or width < w:
            raise ValueError(f"cannot crop {h}x{w} (height x width) out of an image of {height}x{width}; "
                             "resize the images to at least the training size first")
        top = int(torch.randint(0, height - h + 1, (), generator=g))
        left = int(torch.randint(0, width - w + 1, (), generator=g))
        return x[:, top:top + h, left:left + w]


class ColorJitter(Transform):
    """Random brightness, contrast, saturation and hue, applied in that order.

    Each of brightness, contrast and saturation ``v`` multiplies by a factor uniform in ``[max(0, 1 - v), 1 + v]``
    (0: unchanged); hue shifts by an amount uniform in ``[-hue, hue]`` (a fraction of the hue circle, at most
    0.5). The defaults are a light jitter (0.2, 0.2, 0.2, no hue change). A grey (1-channel) image gets brightness
    and contrast only, but the saturation and hue draws still happen, so the draws do not depend on the number of
    channels. The result is clamped to [0, 1].
    """

    @dataclass
    class Config:
        brightness: float = bounded(0.2, min=0.0, doc="brightness factor drawn in [max(0, 1 - v), 1 + v]")
        contrast: float = bounded(0.2, min=0.0, doc="contrast factor drawn in [max(0, 1 - v), 1 + v]")
        saturation: float = bounded(0.2, min=0.0, doc="saturation factor drawn in [max(0, 1 - v), 1 + v]")
        hue: float = bounded(0.0, min=0.0, max=0.5, doc="hue shift drawn in [-hue, hue]")

    def __call__(self, x, g, image_size):
        _check_image(x, "color_jitter")
        c = self.config
        brightness = _uniform(g, max(0.0, 1.0 - c.brightness), 1.0 + c.brightness)
        contrast = _uniform(g, max(0.0, 1.0 - c.contrast), 1.0 + c.contrast)
        saturation = _uniform(g, max(0.0, 1.0 - c.saturation), 1.0 + c.saturation)
        hue = _uniform(g, -c.hue, c.hue)
        colour = x.shape[0] == 3
        if brightness != 1.0:
            x = TF.adjust_brightness(x, brightness)
        if contrast != 1.0:
            x = TF.adjust_contrast(x, contrast)
        if colour and saturation != 1.0:
            x = TF.adjust_saturation(x, saturation)
        if colour and hue != 0.0:
            x = TF.adjust_hue(x, hue)
        return x.clamp(0.0, 1.0)


class FourCornerPerspective(Transform):
    """A random crop in perspective (FDN's "random four-point crop"): a change of viewpoint.

    For each corner of the image a point is drawn uniformly in that corner's box of ``scale`` of the width and
    height (top-left: x in [0, scale*w], y in [0, scale*h]; bottom-left: x in [0, scale*w], y in
    [(1-scale)*h, h]; top-right: x in [(1-scale)*w, w], y in [0, scale*h]; bottom-right: x in [(1-scale)*w, w],
    y in [(1-scale)*h, h]), in continuous coordinates where the image spans [0, w] x [0, h]. The quadrilateral of
    the four points is warped (bilinear) to fill the whole output, which keeps the input's size: each output
    corner shows the input at its drawn point. ``scale = 0`` is the identity. Applied with probability ``p``.

    The input is padded by one replicated pixel before the warp, so samples near the image border blend with
    the border pixels rather than with black.
    """

    @dataclass
    class Config:
        scale: float = bounded(0.25, min=0.0, max=0.5, doc="size of each corner's box, as a fraction of w and h")
        p: float = bounded(1.0, min=0.0, max=1.0, doc="probability of applying the warp")

    def draw_points(self, g: torch.Generator, height: int, width: int) -> list[list[float]]:
        """The four input points ``[x, y]``, in draw order: top-left, bottom-left, top-right, bottom-right."""
        s = self.config.scale
        boxes = (((0.0, s * width), (0.0, s * height)),
                 ((0.0, s * width), ((1 - s) * height, height)),
                 (((1 - s) * width, width), (0.0, s * height)),
                 (((1 - s) * width, width), ((1 - s) * height, height)))
        return [[_uniform(g, *xs), _uniform(g, *ys)] for xs, ys in boxes]

    def __call__(self, x, g, image_size):
        _check_image(x, "perspective")
        p = self.config.p
        if p < 1.0 and not float(torch.rand((), generator=g)) < p:
            return x
        height, width = x.shape[-2:]
        tl, bl, tr, br = self.draw_points(g, height, width)
        # torchvision moves the content at ``startpoints`` (the input) to ``endpoints`` (the output); both lists
        # run top-left, top-right, bottom-right, bottom-left, in coordinates where pixel i's centre is i + 0.5.
        # The drawn points go to the output's corners; the +1 accounts for the one-pixel padding.
        start = [[px + 1.0, py + 1.0] for px, py in (tl, tr, br, bl)]
        end = [[1.0, 1.0], [width + 1.0, 1.0], [width + 1.0, height + 1.0], [1.0, height + 1.0]]
        padded = torch.nn.functional.pad(x.unsqueeze(0), (1, 1, 1, 1), mode="replicate").squeeze(0)
        out = TF.perspective(padded, start, end, interpolation=InterpolationMode.BILINEAR)
        return out[:, 1:height + 1, 1:width + 1].clamp(0.0, 1.0).contiguous()


def apply_all(transforms: list[Transform], x: torch.Tensor, g: torch.Generator,
              image_size: tuple[int, int]) -> torch.Tensor:
    """Apply ``transforms`` to the (C, H, W) image ``x`` in order, every draw from ``g``."""
    for transform in transforms:
        x = transform(x, g, image_size)
    return x
