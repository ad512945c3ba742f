"""The SegNets: the narrow one of the official MFNet code (:class:`SegNet`) and the original VGG16 one of
Badrinarayanan et al. (:class:`SegNetVGG16`), both unpooling with the encoder's max-pooling indices.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import ConvBNAct, _SegmentationNet

__all__ = ["SegNet", "SegNetVGG16"]


def _pool_index_forward(net: _SegmentationNet, x: torch.Tensor, encoders, decoders) -> torch.Tensor:
    """SegNet's forward: each encoder stage then a 2x2 max-pool keeping its indices; each decoder stage (deepest
    first) after ``max_unpool`` with the matching indices; the logits cropped back to the input's size."""
    h, w = x.shape[-2:]
    x = net._prepare(x)
    indices = []
    for encoder in encoders:
        x, idx = F.max_pool2d(encoder(x), 2, return_indices=True)
        indices.append(idx)
    for decoder, idx in zip(decoders, reversed(indices)):
        x = decoder(F.max_unpool2d(x, idx, 2))
    return x[:, :, :h, :w]


class SegNet(_SegmentationNet):
    """The narrow SegNet of the official MFNet code, the baseline the MFNet paper compares with.

    Five encoder stages of 3x3 convolutions (bias, batch norm, ReLU) of 32, 64, 64, 128, 128 channels (2, 2, 3, 3,
    3 convolutions), each followed by a 2x2 max-pool that keeps its indices; five decoder stages, each
    ``max_unpool`` with the matching stage's indices followed by 3, 3, 3, 2, 2 convolutions that end at the width
    of the stage above (128 -> 128, 128 -> 64, 64 -> 64, 64 -> 32, 32 -> ``num_classes``). As in the official code
    the last convolution has batch norm and ReLU like every other, so the logits are non-negative.

    Parameters: 1,982,523 with 9 classes and ``in_channels=4``, the official ``SegNet`` class's default (it feeds
    the 4-channel RGB-thermal images); 1,982,235 with 3 input channels (this class's default, for RGB images).
    Each input channel costs 9 * 32 = 288 weights of the first convolution. One 480x640 image costs 48.3 GFLOP
    with 4 input channels, 48.1 with 3 (2 FLOPs per multiply-add, convolutions only).

    Any H and W are accepted: sides that are not multiples of 32 (the five poolings) are replicate-padded at the
    bottom and right and the logits cropped back.

    Args:
        in_channels: channels of the input images.
        num_classes: number of classes (logit channels).
    """

    description = "SegNet as the MFNet code builds it: 32-128 channels, unpooling with max-pool indices"
    stride = 32
    channels = (32, 64, 64, 128, 128)

    def __init__(self, in_channels: int = 3, num_classes: int = 9):
        super().__init__(in_channels, num_classes)
        c = self.channels
        down = [[in_channels, c[0], c[0]], [c[0], c[1], c[1]], [c[1], c[2], c[2], c[2]],
                [c[2], c[3], c[3], c[3]], [c[3], c[4], c[4], c[4]]]
        up = [[c[4], c[4], c[4], c[3]], [c[3], c[3], c[3], c[2]], [c[2], c[2], c[2], c[1]],
              [c[1], c[1], c[0]], [c[0], c[0], num_classes]]
        for i, widths in enumerate(down, start=1):
            setattr(self, f"down{i}", nn.Sequential(*(ConvBNAct(a, b) for a, b in zip(widths, widths[1:]))))
        for i, widths in zip((5, 4, 3, 2, 1), up):
            setattr(self, f"up{i}", nn.Sequential(*(ConvBNAct(a, b) for a, b in zip(widths, widths[1:]))))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (N, num_classes, H, W) of images (N, in_channels, H, W).

        Raises:
            ValueError: when the input is not 4-D or its channels differ from ``in_channels``.
        """
        encoders = [getattr(self, f"down{i}") for i in range(1, 6)]
        decoders = [getattr(self, f"up{i}") for i in range(5, 0, -1)]
        return _pool_index_forward(self, x, encoders, decoders)


class SegNetVGG16(_SegmentationNet):
    """The original SegNet (Badrinarayanan et al., TPAMI 2017), as the authors' Caffe model builds it.

    Encoder: the 13 convolutions of VGG16 (3x3, bias) in five stages of 64, 128, 256, 512, 512 channels (2, 2, 3,
    3, 3 convolutions), each followed by batch norm and ReLU, each stage by a 2x2 max-pool that keeps its indices;
    VGG16's fully connected layers are dropped. Decoder: the mirror image, each stage ``max_unpool`` with the
    matching indices followed by 3, 3, 3, 2, 1 convolutions with batch norm and ReLU (512 -> 512 -> 512 -> 512,
    512 -> 512 -> 512 -> 256, 256 -> 256 -> 256 -> 128, 128 -> 128 -> 64, 64 -> 64), then a 3x3 classifier
    convolution 64 -> ``num_classes`` with bias and neither norm nor ReLU, whose output the soft-max reads
    (``conv1_1_D`` of ``segnet_train.prototxt``).

    Parameters, counted from that architecture: the encoder holds VGG16's 14,714,688 convolution weights and
    biases plus 8,448 batch-norm scales and shifts (2 per channel, 4,224 channels), 14,723,136 in all; the
    decoder's 12 convolutions with batch norm hold 14,712,448 + 7,424 = 14,719,872; the classifier 64 * 9 * K + K.
    With 3 input channels and K = 9 classes that is 29,448,201 (29,449,355 for the paper's 11 CamVid classes): the
    29.4-29.5M usually quoted for SegNet, about twice VGG16's 14.7M convolution parameters. Batch-norm running
    statistics are buffers, not parameters. One 480x640 RGB image costs 378 GFLOP (2 FLOPs per multiply-add,
    convolutions only).

    Any H and W are accepted: sides that are not multiples of 32 (the five poolings) are replicate-padded at the
    bottom and right and the logits cropped back.

    Args:
        in_channels: channels of the input images (3 for VGG16's RGB).
        num_classes: number of classes (logit channels).
    """

    description = "SegNet (Badrinarayanan et al. TPAMI 2017): VGG16 encoder with batch norm, mirrored decoder"
    stride = 32
    channels = (64, 128, 256, 512, 512)
    depths = (2, 2, 3, 3, 3)

    def __init__(self, in_channels: int = 3, num_classes: int = 9):
        super().__init__(in_channels, num_classes)
        encoders, cin = [], in_channels
        for width, depth in zip(self.channels, self.depths):
            encoders.append(nn.Sequential(*(ConvBNAct(cin if j == 0 else width, width) for j in range(depth))))
            cin = width
        self.encoders = nn.ModuleList(encoders)
        decoders = []
        for stage in range(4, -1, -1):  # deepest first
            width, depth = self.channels[stage], self.depths[stage]
            if stage == 0:  # conv1_2_D, then the classifier conv1_1_D
                layers = [ConvBNAct(width, width), ConvBNAct(width, num_classes, negative_slope=None, norm=False)]
            else:
                layers = [ConvBNAct(width, width) for _ in range(depth - 1)]
                layers.append(ConvBNAct(width, self.channels[stage - 1]))
            decoders.append(nn.Sequential(*layers))
        self.decoders = nn.ModuleList(decoders)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (N, num_classes, H, W) of images (N, in_channels, H, W).

        Raises:
            ValueError: when the input is not 4-D or its channels differ from ``in_channels``.
        """
        return _pool_index_forward(self, x, self.encoders, self.decoders)
