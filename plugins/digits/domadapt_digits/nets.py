"""Digit classifiers used as task heads.

* :class:`SEClassifier` — the MNIST <-> USPS network of the self-ensembling paper (French, Mackiewicz, Fisher,
  "Self-ensembling for visual domain adaptation", ICLR 2018).
* :class:`LeNet` — a LeNet-5 style network (LeCun, Bottou, Bengio, Haffner, "Gradient-based learning applied to
  document recognition", Proc. IEEE 1998), with ReLU and max pooling in place of the original squashing units
  and subsampling.

Both take the spatial size of their input so that the fully connected part fits images (or encoded feature
maps) of any size that the convolutions allow; a size may be an int (square) or ``(height, width)``.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["SEClassifier", "LeNet", "create_classifier", "CLASSIFIERS"]


def _hw(image_size: int | tuple[int, int]) -> tuple[int, int]:
    if isinstance(image_size, int) and not isinstance(image_size, bool):
        return image_size, image_size
    if isinstance(image_size, (tuple, list)) and len(image_size) == 2 and all(isinstance(s, int) for s in image_size):
        return int(image_size[0]), int(image_size[1])
    raise ValueError(f"image_size is {image_size!r}; expected an int or a (height, width) pair of ints")


class SEClassifier(nn.Module):
    """The digits network of French et al. (ICLR 2018) for MNIST <-> USPS.

    conv 32 5x5 (pad 2) - BN - ReLU - max-pool 2; conv 64 3x3 (pad 1) - BN - ReLU; conv 64 3x3 (pad 1) - BN -
    ReLU - max-pool 2; dropout 0.5; FC 256 - ReLU; FC ``num_classes``. A 32x32 input gives 64x8x8 before the FC.

    Args:
        in_channels: channels of the input.
        num_classes: number of outputs (logits).
        image_size: spatial size of the input, at least 4 so both poolings keep a pixel.
    """

    def __init__(self, in_channels: int = 1, num_classes: int = 10, image_size: int | tuple[int, int] = 32):
        super().__init__()
        h, w = _hw(image_size)
        if min(h, w) < 4:
            raise ValueError(f"SEClassifier needs inputs of at least 4x4 (two 2x poolings); got {h}x{w}")
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, 32, 5, padding=2), nn.BatchNorm2d(32), nn.ReLU(inplace=True), nn.MaxPool2d(2),
            nn.Conv2d(32, 64, 3, padding=1), nn.BatchNorm2d(64), nn.ReLU(inplace=True),
            nn.Conv2d(64, 64, 3, padding=1), nn.BatchNorm2d(64), nn.ReLU(inplace=True), nn.MaxPool2d(2),
        )
        # Padded convolutions keep the size; each pooling floors it by half.
        flat = 64 * (h // 2 // 2) * (w // 2 // 2)
        self.classifier = nn.Sequential(
            nn.Flatten(), nn.Dropout(0.5), nn.Linear(flat, 256), nn.ReLU(inplace=True), nn.Linear(256, num_classes),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (N, num_classes) of images (N, in_channels, H, W)."""
        return self.classifier(self.features(x))


class LeNet(nn.Module):
    """A LeNet-5 style classifier (LeCun et al. 1998).

    conv 6 5x5 - ReLU - max-pool 2; conv 16 5x5 - ReLU - max-pool 2; FC 120 - ReLU; FC 84 - ReLU; FC
    ``num_classes``. The convolutions are unpadded, as in LeNet-5, so a 32x32 input gives 16x5x5 before the FC.

    Args:
        in_channels: channels of the input.
        num_classes: number of outputs (logits).
        image_size: spatial size of the input, at least 16 so the second pooling keeps a pixel.
    """

    def __init__(self, in_channels: int = 1, num_classes: int = 10, image_size: int | tuple[int, int] = 32):
        super().__init__()
        h, w = _hw(image_size)
        if min(h, w) < 16:
            raise ValueError(f"LeNet needs inputs of at least 16x16 (two unpadded 5x5 convolutions and two "
                             f"poolings); got {h}x{w}; the 'se' classifier accepts down to 4x4")
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, 6, 5), nn.ReLU(inplace=True), nn.MaxPool2d(2),
            nn.Conv2d(6, 16, 5), nn.ReLU(inplace=True), nn.MaxPool2d(2),
        )
        fh, fw = ((h - 4) // 2 - 4) // 2, ((w - 4) // 2 - 4) // 2
        self.classifier = nn.Sequential(
            nn.Flatten(), nn.Linear(16 * fh * fw, 120), nn.ReLU(inplace=True),
            nn.Linear(120, 84), nn.ReLU(inplace=True), nn.Linear(84, num_classes),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (N, num_classes) of images (N, in_channels, H, W)."""
        return self.classifier(self.features(x))


CLASSIFIERS = {"se": SEClassifier, "lenet": LeNet}


def create_classifier(name: str, in_channels: int = 1, num_classes: int = 10,
                      image_size: int | tuple[int, int] = 32) -> nn.Module:
    """Build a classifier by name.

    Args:
        name: ``"se"`` (:class:`SEClassifier`) or ``"lenet"`` (:class:`LeNet`).
        in_channels, num_classes, image_size: passed to the network.

    Raises:
        ValueError: for an unknown ``name`` or an input too small for the network.
    """
    if name not in CLASSIFIERS:
        raise ValueError(f"unknown classifier {name!r}; expected one of {', '.join(repr(k) for k in CLASSIFIERS)}")
    return CLASSIFIERS[name](in_channels=in_channels, num_classes=num_classes, image_size=image_size)
