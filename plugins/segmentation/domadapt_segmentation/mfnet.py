"""MFNet (Ha et al., IROS 2017) as the official PyTorch code builds it: two encoders (RGB, thermal) with
mini-inception blocks and a fused decoder; with the forms its decoder takes without a gradient (the upsampled map
added in place into each shortcut) and in an inference copy (its last convolution in sub-pixel form).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import ConvBNAct, _max_pool2, _SegmentationNet

__all__ = ["MFNet", "MiniInception"]


def _add_upsampled(skip: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``skip + F.interpolate(y, scale_factor=2, mode="nearest")``, computed in place in ``skip`` in one pass:
    each pixel of ``y`` is added to its 2x2 block of ``skip`` through a broadcasting view (splitting a dimension
    is a view in any memory layout), so the upsampled map is never materialised. The same values; used where no
    gradient is needed (the backward of an in-place add into a view measured slower than upsampling's)."""
    _, _, h, w = y.shape
    skip.unflatten(3, (w, 2)).unflatten(2, (h, 2)).add_(y[:, :, :, None, :, None])
    return skip


# For nearest x2 upsampling followed by a 3x3 convolution (padding 1): which of the kernel's rows (columns) land
# on the low-resolution rows (columns) at offsets -1, 0, +1 of output pixels of phase 0 (even) and 1 (odd).
_SUBPIXEL_TAPS = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]],
                               [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])


def _subpixel_conv(block: "ConvBNAct") -> "ConvBNAct":
    """The sub-pixel form of ``block(F.interpolate(x, scale_factor=2, mode="nearest"))`` for a norm-free 3x3
    block of dilation 1: one 3x3 convolution on the low-resolution ``x`` with four outputs per channel (one per
    output phase, each its kernel's taps summed where they read the same upsampled pixel), to be followed by
    ``F.pixel_shuffle(..., 2)``. The same function, without ever materialising the upsampled input."""
    conv = block.conv
    taps = _SUBPIXEL_TAPS.to(conv.weight.device, torch.float64)
    w = torch.einsum("ayk,bxl,oikl->oabiyx", taps, taps, conv.weight.double())
    out = ConvBNAct(conv.in_channels, 4 * conv.out_channels, 1, block.negative_slope, norm=False)
    out.conv.weight = nn.Parameter(w.reshape(4 * conv.out_channels, conv.in_channels, 3, 3).to(conv.weight.dtype))
    bias = conv.bias if conv.bias is not None else torch.zeros(conv.out_channels, device=conv.weight.device)
    out.conv.bias = nn.Parameter(bias.detach().repeat_interleave(4).to(conv.weight.dtype))
    out.inplace, out.fast, out.fused = block.inplace, block.fast, block.fused
    return out.to(conv.weight.device)


class MiniInception(nn.Module):
    """MFNet's mini-inception block: three stages, each the concatenation of a 3x3 convolution and a 3x3
    convolution of dilation 2 (each with half of ``out_channels``), both with batch norm and leaky ReLU (0.2).

    The first stage reads ``in_channels``; the second and third read the ``out_channels`` of the stage before.
    """

    def __init__(self, in_channels: int, out_channels: int, negative_slope: float = 0.2):
        super().__init__()
        if out_channels % 2:
            raise ValueError(f"MiniInception needs an even out_channels (two equal branches); got {out_channels}")
        half = out_channels // 2
        for i, cin in enumerate((in_channels, out_channels, out_channels), start=1):
            setattr(self, f"conv{i}_left", ConvBNAct(cin, half, 1, negative_slope))
            setattr(self, f"conv{i}_right", ConvBNAct(cin, half, 2, negative_slope))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i in (1, 2, 3):
            x = torch.cat((getattr(self, f"conv{i}_left")(x), getattr(self, f"conv{i}_right")(x)), dim=1)
        return x


class MFNet(_SegmentationNet):
    """MFNet (Ha et al., IROS 2017) as the official PyTorch code builds it.

    Two encoders, one for RGB and one for thermal, of the same shape and different widths:

    * conv1 (16 | 16 channels) at full resolution; max-pool 2;
    * conv2_1, conv2_2 (48 | 16) at 1/2; max-pool 2;
    * conv3_1, conv3_2 (48 | 16) at 1/4; max-pool 2;
    * conv4: a :class:`MiniInception` block (96 | 36) at 1/8; max-pool 2;
    * conv5: a :class:`MiniInception` block (96 | 36) at 1/16.

    Every convolution is 3x3 with bias, batch norm and leaky ReLU of slope 0.2. The decoder concatenates the two
    encoders' conv5 outputs (132 channels), then four times upsamples by 2 (nearest neighbour) and applies a 3x3
    convolution with batch norm and leaky ReLU; before each of the first three it adds, as a shortcut, the
    concatenated outputs of the two encoders at that resolution (conv4: 132 channels, conv3_2: 64, conv2_2: 64):
    decode4 132 -> 64, decode3 64 -> 64, decode2 64 -> 32, decode1 32 -> ``num_classes``. As in the official code
    the last convolution's batch norm and leaky ReLU apply to the class scores too. 736,275 parameters for 4
    input channels and 9 classes. One 480x640 image costs 8.30 G multiply-accumulates in the convolutions, i.e.
    16.6 GFLOP counting a multiply-add as 2 FLOPs (``torch.utils.flop_counter.FlopCounterMode``'s convention,
    which counts convolutions only: batch norm, activations, pooling and additions are not counted).

    Inputs: with ``in_channels=4`` (the paper's RGB-thermal images) channels 0-2 go to the RGB encoder and
    channel 3 to the thermal encoder. With any other ``in_channels`` (1: an invariant or a thermal image alone;
    3: RGB alone) **both encoders receive all the input channels**, their first convolutions being built for
    ``in_channels`` inputs, so the fused two-stream architecture is kept whole and only those two convolutions'
    parameter counts change (735,987 parameters for 1 channel, 736,563 for 3 channels at 9 classes).

    Any H and W are accepted: sides that are not multiples of 16 (the four poolings) are replicate-padded at the
    bottom and right and the logits cropped back.

    Args:
        in_channels: channels of the input images.
        num_classes: number of classes (logit channels); 9 for the MFNet dataset.
    """

    description = "MFNet (Ha et al. IROS 2017): RGB and thermal encoders with mini-inception blocks, fused decoder"
    stride = 16
    rgb_channels = (16, 48, 48, 96, 96)
    thermal_channels = (16, 16, 16, 36, 36)

    def __init__(self, in_channels: int = 4, num_classes: int = 9):
        super().__init__(in_channels, num_classes)
        split = in_channels == 4
        slope = 0.2
        for name, chs, cin in (("rgb", self.rgb_channels, 3 if split else in_channels),
                               ("inf", self.thermal_channels, 1 if split else in_channels)):
            setattr(self, f"conv1_{name}", ConvBNAct(cin, chs[0], 1, slope))
            setattr(self, f"conv2_1_{name}", ConvBNAct(chs[0], chs[1], 1, slope))
            setattr(self, f"conv2_2_{name}", ConvBNAct(chs[1], chs[1], 1, slope))
            setattr(self, f"conv3_1_{name}", ConvBNAct(chs[1], chs[2], 1, slope))
            setattr(self, f"conv3_2_{name}", ConvBNAct(chs[2], chs[2], 1, slope))
            setattr(self, f"conv4_{name}", MiniInception(chs[2], chs[3], slope))
            setattr(self, f"conv5_{name}", MiniInception(chs[3], chs[4], slope))
        fused = [r + t for r, t in zip(self.rgb_channels, self.thermal_channels)]  # 32, 64, 64, 132, 132
        self.decode4 = ConvBNAct(fused[3], fused[2], 1, slope)
        self.decode3 = ConvBNAct(fused[2], fused[1], 1, slope)
        self.decode2 = ConvBNAct(fused[1], fused[0], 1, slope)
        self.decode1 = ConvBNAct(fused[0], num_classes, 1, slope)
        self.decode1_subpixel = False  # set by prepare_for_inference: decode1 reads the half-resolution map
        self.conv1_both: ConvBNAct | None = None  # set by prepare_for_inference: conv1_rgb and conv1_inf in one

    def _prepare_inference(self) -> None:
        """Rewrite the folded network for inference, computing the same function:

        * ``conv1_rgb`` and ``conv1_inf`` become one convolution ``conv1_both`` (32 outputs) that reads the whole
          input (for 4 channels its weights are zero where a stream does not read a channel), pooled and
          activated once: oneDNN runs the 1- and 3-channel convolutions on channel slices of the input slowly.
        * ``decode1`` becomes its sub-pixel form: a 3x3 convolution at half resolution with four outputs per
          class, shuffled into place, so the full-resolution 32-channel upsampled map is never built.
        """
        rgb, inf = self.conv1_rgb, self.conv1_inf
        both = ConvBNAct(self.in_channels, rgb.conv.out_channels + inf.conv.out_channels, 1, rgb.negative_slope,
                         norm=False).to(rgb.conv.weight.device, rgb.conv.weight.dtype)
        with torch.no_grad():
            weight = torch.zeros_like(both.conv.weight)
            if self.in_channels == 4:
                weight[: rgb.conv.out_channels, :3] = rgb.conv.weight
                weight[rgb.conv.out_channels:, 3:] = inf.conv.weight
            else:
                weight.copy_(torch.cat((rgb.conv.weight, inf.conv.weight)))
            both.conv.weight.copy_(weight)
            both.conv.bias.copy_(torch.cat((rgb.conv.bias, inf.conv.bias)))
        both.inplace, both.fast, both.fused = rgb.inplace, rgb.fast, rgb.fused
        self.conv1_both = both
        del self.conv1_rgb, self.conv1_inf
        self.decode1 = _subpixel_conv(self.decode1)
        self.decode1_subpixel = True

    def _encode(self, x: torch.Tensor, stream: str) -> tuple[torch.Tensor, ...]:
        """The shortcut maps (conv2_2, conv3_2, conv4) and conv5's output of one stream from its pooled conv1."""
        layer = lambda name: getattr(self, f"{name}_{stream}")  # noqa: E731
        pool = _max_pool2 if layer("conv2_1").fast else lambda t: F.max_pool2d(t, 2)
        s2 = layer("conv2_2")(layer("conv2_1")(x))
        s3 = layer("conv3_2")(layer("conv3_1")(pool(s2)))
        s4 = layer("conv4")(pool(s3))
        s5 = layer("conv5")(pool(s4))
        return s2, s3, s4, s5

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (N, num_classes, H, W) of images (N, in_channels, H, W).

        Raises:
            ValueError: when the input is not 4-D or its channels differ from ``in_channels``.
        """
        h, w = x.shape[-2:]
        x = self._prepare(x)
        if self.conv1_both is not None:
            both = self.conv1_both.forward_pooled(x)
            split = self.rgb_channels[0]
            r1, t1 = both[:, :split], both[:, split:]
        elif self.in_channels == 4:
            r1, t1 = self.conv1_rgb.forward_pooled(x[:, :3]), self.conv1_inf.forward_pooled(x[:, 3:])
        else:
            r1, t1 = self.conv1_rgb.forward_pooled(x), self.conv1_inf.forward_pooled(x)
        rgb, thermal = self._encode(r1, "rgb"), self._encode(t1, "inf")
        y = torch.cat((rgb[3], thermal[3]), dim=1)
        for level, decode in ((2, self.decode4), (1, self.decode3), (0, self.decode2)):
            skip = torch.cat((rgb[level], thermal[level]), dim=1)
            if torch.is_grad_enabled() and (skip.requires_grad or y.requires_grad):
                # autograd through the in-place broadcast costs more than it saves: the official order
                y = decode(F.interpolate(y, scale_factor=2.0, mode="nearest") + skip)
            else:
                y = decode(_add_upsampled(skip, y))
        if self.decode1_subpixel:
            y = F.pixel_shuffle(self.decode1(y), 2)
        else:
            y = self.decode1(F.interpolate(y, scale_factor=2.0, mode="nearest"))
        return y[:, :, :h, :w]


