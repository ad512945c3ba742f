"""Segmentation networks used as task heads: MFNet and two SegNets.

* :class:`MFNet` — the multi-spectral fusion network of Ha et al., "MFNet: Towards real-time semantic
  segmentation for autonomous vehicles with multi-spectral scenes", IROS 2017, as the authors' PyTorch code
  (``haqishen/MFNet-pytorch``, ``model/MFNet.py``) builds it: 736,275 parameters for 9 classes.
* :class:`SegNet` — the narrow SegNet that the same code trains as the paper's baseline
  (``model/SegNet.py``): 1,982,523 parameters for 9 classes and that code's default 4 input channels.
* :class:`SegNetVGG16` — the original SegNet of Badrinarayanan, Kendall, Cipolla, "SegNet: A deep convolutional
  encoder-decoder architecture for image segmentation", TPAMI 2017: the 13 convolutions of VGG16 with batch norm,
  a mirrored decoder that upsamples with the encoder's max-pooling indices, and a 3x3 classifier convolution, as
  in the authors' Caffe model (``alexgkendall/SegNet-Tutorial``, ``Models/segnet_train.prototxt``).

Every network maps images (N, in_channels, H, W) to logits (N, num_classes, H, W) for any H and W: an input whose
sides are not multiples of the net's total stride (16 for MFNet, 32 for the SegNets) is padded at the bottom and
right by **replicating** its last row and column up to the next multiple, and the logits are cropped back, so an
image never meets a black frame the net did not see in training. Sizes that are already multiples (480x640,
96x128) run unpadded, exactly as the official code runs them.

The names of the parameters of :class:`MFNet` and :class:`SegNet` are those of the official PyTorch code, so a
state dict saved by it (such as its released ``weights/MFNet/final.pth``) loads into these classes unchanged, and
both then compute exactly what the official modules compute, in training and in eval mode.

:func:`prepare_for_inference` returns a copy for eval-mode inference: batch norms folded, activations in place,
on CPU each convolution fused with its activation in one oneDNN primitive, and MFNet rewritten into an equivalent
form that moves less memory. With ``dtype=torch.bfloat16, channels_last=True`` (on CPUs with AMX) that is the fast
path ``benchmarks/segmentation.py`` measures against the official code.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_weights

from domadapt.plugin import PluginGroup, fused_conv, fused_conv_op

__all__ = ["MFNet", "SegNet", "SegNetVGG16", "ConvBNAct", "MiniInception", "prepare_for_inference",
           "SEGMENTATION_NETS"]


# oneDNN's convolution with a fused activation (what ``torch.compile`` lowers a CPU convolution and its activation
# to), or None where this build of torch lacks it.
_FUSED_CONV = fused_conv_op()


def fused_conv_available(dtype: torch.dtype) -> bool:
    """Whether :class:`ConvBNAct` can run its fused oneDNN primitive on CPU tensors of ``dtype`` here: fp32 on
    any x86 CPU with oneDNN; bf16 only where oneDNN accepts it (AVX-512 BW / VL / DQ or AVX-NE-CONVERT)."""
    return _FUSED_CONV is not None and fused_conv(dtype).available


def _cpu_autocast_enabled() -> bool:
    try:
        return torch.is_autocast_enabled("cpu")
    except TypeError:  # torch < 2.4
        return torch.is_autocast_cpu_enabled()


def _pad_to_multiple(x: torch.Tensor, stride: int) -> torch.Tensor:
    """Replicate-pad the bottom and right of ``x`` up to the next multiples of ``stride``; a no-op when they are."""
    h, w = x.shape[-2:]
    ph, pw = -h % stride, -w % stride
    if ph == 0 and pw == 0:
        return x
    return F.pad(x, (0, pw, 0, ph), mode="replicate")


def _max_pool2(x: torch.Tensor) -> torch.Tensor:
    """2x2 max-pool of stride 2 as the maximum of four strided views: the values of ``F.max_pool2d(x, 2)``, about
    3x faster on channels_last bf16 maps on CPU. Sides must be even. For inference copies only: its gradient would
    split ties between the maxima, where ``max_pool2d`` gives it to one."""
    return torch.maximum(torch.maximum(x[:, :, 0::2, 0::2], x[:, :, 0::2, 1::2]),
                         torch.maximum(x[:, :, 1::2, 0::2], x[:, :, 1::2, 1::2]))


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


class ConvBNAct(nn.Module):
    """3x3 convolution (with bias), batch norm, then ReLU, leaky ReLU or nothing.

    The building block of all three networks. The convolution keeps its bias although batch norm follows, because
    the official code does and its parameter counts include them. :func:`prepare_for_inference` folds the norm
    into the convolution (``bn`` becomes ``nn.Identity``), makes the activation in-place and sets ``fast``: on
    CPU, when the input has the weights' dtype (fp32 or bf16), autocast is off and no gradient is asked for, the
    convolution and its activation then run as one oneDNN primitive (the activation applied to the fp32
    accumulator before rounding to the output dtype), and :meth:`forward_pooled` pools before activating. The
    primitive is used only where this CPU runs it in that dtype (:func:`fused_conv_available`) and ``fused`` is
    set; otherwise the plain convolution and activation run, with the same values up to rounding.

    Args:
        in_channels, out_channels: channels of the convolution.
        dilation: dilation of the 3x3 kernel; the padding equals it, so the size is kept.
        negative_slope: 0 for ReLU, a positive slope for leaky ReLU, None for no activation.
        norm: whether a batch norm follows the convolution.
    """

    def __init__(self, in_channels: int, out_channels: int, dilation: int = 1, negative_slope: float | None = 0.0,
                 norm: bool = True):
        super().__init__()
        if negative_slope is not None and negative_slope < 0:
            raise ValueError(f"negative_slope must be >= 0 (a non-decreasing activation) or None; got "
                             f"{negative_slope}")
        self.conv = nn.Conv2d(in_channels, out_channels, 3, padding=dilation, dilation=dilation)
        self.bn = nn.BatchNorm2d(out_channels) if norm else nn.Identity()
        self.negative_slope = negative_slope
        self.inplace = False
        self.fast = False
        self.fused = True  # may use the fused primitive where the CPU runs it (prepare_for_inference(fused=...))

    def _activate(self, x: torch.Tensor) -> torch.Tensor:
        if self.negative_slope is None:
            return x
        if self.negative_slope == 0:
            return F.relu(x, inplace=self.inplace)
        return F.leaky_relu(x, self.negative_slope, inplace=self.inplace)

    def _fusable(self, x: torch.Tensor) -> bool:
        w = self.conv.weight
        return (self.fast and self.fused and isinstance(self.bn, nn.Identity)
                and x.device.type == "cpu" and x.dtype == w.dtype and x.dtype in (torch.float32, torch.bfloat16)
                and not _cpu_autocast_enabled()
                and not (torch.is_grad_enabled() and (x.requires_grad or w.requires_grad))
                and fused_conv_available(x.dtype))

    def _fused(self, x: torch.Tensor, activate: bool) -> torch.Tensor:
        c = self.conv
        if not activate or self.negative_slope is None:
            attr, scalars = "none", []
        elif self.negative_slope == 0:
            attr, scalars = "relu", []
        else:
            attr, scalars = "leaky_relu", [self.negative_slope]
        return _FUSED_CONV(x, c.weight, c.bias, list(c.padding), list(c.stride), list(c.dilation), c.groups,
                           attr, scalars, "")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self._fusable(x):
            return self._fused(x, activate=True)
        return self._activate(self.bn(self.conv(x)))

    def forward_pooled(self, x: torch.Tensor) -> torch.Tensor:
        """``F.max_pool2d(self(x), 2)``.

        With ``fast`` set (and even sides) the map is pooled before the activation, which then runs on a quarter
        of the pixels: the same values, the activations being non-decreasing. (Not so where the pooling's indices
        are kept for unpooling: in a window whose values are all <= 0, ReLU ties them at 0 and the index becomes
        the first of the window's, which decides where the decoder's features land.) Without ``fast`` the order is
        the official code's.
        """
        if not self.fast or x.shape[-1] % 2 or x.shape[-2] % 2:
            return F.max_pool2d(self(x), 2)
        y = self._fused(x, activate=False) if self._fusable(x) else self.bn(self.conv(x))
        return self._activate(_max_pool2(y))

    def extra_repr(self) -> str:
        act = ("none" if self.negative_slope is None else "relu" if self.negative_slope == 0
               else f"leaky_relu({self.negative_slope})")
        return f"activation={act}, inplace={self.inplace}, fast={self.fast}, fused={self.fused}"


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


class _SegmentationNet(nn.Module):
    """What the three networks share: the input check, the padding to the total stride, and an inference copy's
    input conversion (``input_dtype``, ``input_channels_last``, set by :func:`prepare_for_inference`)."""

    stride = 1
    description = ""

    def __init__(self, in_channels: int, num_classes: int):
        super().__init__()
        if in_channels < 1 or num_classes < 1:
            raise ValueError(f"{type(self).__name__} needs in_channels >= 1 and num_classes >= 1; got "
                             f"in_channels={in_channels}, num_classes={num_classes}")
        self.in_channels = in_channels
        self.num_classes = num_classes
        self.input_dtype: torch.dtype | None = None
        self.input_channels_last = False

    def _prepare_inference(self) -> None:
        """Network-specific rewriting for :func:`prepare_for_inference`, after the norms are folded."""

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 4:
            raise ValueError(f"{type(self).__name__} expects images (N, C, H, W); got a tensor of shape "
                             f"{tuple(x.shape)}")
        if x.shape[1] != self.in_channels:
            raise ValueError(f"{type(self).__name__} was built for in_channels={self.in_channels}; got an input "
                             f"with {x.shape[1]} channels (shape {tuple(x.shape)})")
        if self.input_dtype is not None and x.dtype != self.input_dtype:
            x = x.to(self.input_dtype)
        x = _pad_to_multiple(x, self.stride)
        if self.input_channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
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


# The entry-point group of the heads, which this distribution declares (an entry point of ``domadapt.groups``).
HEADS = PluginGroup("Head plugins", "named in a task's options (`segmentation`'s `net`)")

SEGMENTATION_NETS = {"mfnet": MFNet, "segnet": SegNet, "segnet_vgg16": SegNetVGG16}


def prepare_for_inference(model: nn.Module, dtype: torch.dtype | None = None,
                          channels_last: bool = False, fused: bool | None = None) -> nn.Module:
    """A copy of ``model`` optimised for eval-mode inference; ``model`` itself is not changed.

    Every :class:`ConvBNAct` inside ``model`` (any module, not only the three networks here) gets its batch norm's
    running statistics and affine parameters folded into its convolution's weight and bias (the norm becomes
    ``nn.Identity``), an in-place activation, and ``fast`` set: on CPU the convolution and its activation then run
    as one oneDNN primitive. :class:`MFNet` is also rewritten (see ``MFNet._prepare_inference``): its two first
    convolutions become one, pooled before its activation; its 2x2 poolings become maxima of strided views; its
    last convolution reads the half-resolution map in sub-pixel form. So the copy's state dict is not the
    original's. In eval mode the copy computes what ``model`` computes up to float rounding (the folded weights
    round differently; in bf16 each fused activation acts before the rounding to bf16, not after). The copy is in
    eval mode and its parameters do not require gradients; with a gradient asked for (an input that requires
    one) it falls back to the plain operations, which have one.

    Each of these was kept because it measured faster; ``benchmarks/segmentation.py`` lists what was tried and
    dropped. MFNet 480x640 inference on 2 shared AMX cores, batch 1 (two runs): the official model 4.5-5.4
    images/s in fp32 and 17-20 under bf16 autocast with channels_last; this copy 11 in fp32 with
    ``channels_last=True`` and 33 (550 GFLOP/s) with ``dtype=torch.bfloat16`` as well.

    Args:
        model: the network to copy.
        dtype: floating dtype for the copy's parameters and buffers, e.g. ``torch.bfloat16`` for CPUs with AMX
            (None: keep them). The networks of this module then convert their input to it, and return logits
            of that dtype.
        channels_last: store the copy's 4-D weights channels_last; the networks of this module then also make
            their input channels_last, so every feature map stays in that layout.
        fused: whether the CPU convolutions may run as fused oneDNN primitives. ``None`` (default): where this
            CPU runs them in the copy's dtype (on AVX2-only CPUs, fp32 yes, bf16 no: there the plain bf16
            convolutions run); ``False``: never (the plain operations everywhere, same values up to rounding);
            ``True``: required, refused where the CPU cannot run them.

    Returns:
        the prepared copy, on ``model``'s device.

    Raises:
        ValueError: for a non-floating ``dtype``, a batch norm to fold that keeps no running statistics, or
            ``fused=True`` where this CPU cannot run the fused primitive in the copy's dtype (the message says
            what it lacks).
    """
    if dtype is not None and not dtype.is_floating_point:
        raise ValueError(f"dtype must be a floating dtype such as torch.bfloat16; got {dtype}")
    if fused:
        want = dtype or next((p.dtype for p in model.parameters() if p.is_floating_point()), torch.float32)
        if not fused_conv_available(want):
            raise ValueError(f"prepare_for_inference(fused=True): {fused_conv(want).reason}; pass fused=None to "
                             f"fall back to plain convolutions where the CPU cannot")
    prepared = copy.deepcopy(model).eval()
    for module in prepared.modules():
        if isinstance(module, ConvBNAct):
            if isinstance(module.bn, nn.BatchNorm2d):
                conv, bn = module.conv, module.bn
                if bn.running_mean is None or bn.running_var is None:
                    raise ValueError("prepare_for_inference folds batch norms by their running statistics; this "
                                     "one has none (track_running_stats=False)")
                conv.weight, conv.bias = fuse_conv_bn_weights(conv.weight, conv.bias, bn.running_mean,
                                                              bn.running_var, bn.eps, bn.weight, bn.bias)
                module.bn = nn.Identity()
            module.inplace = True
            module.fast = True
            module.fused = fused is not False
    for module in list(prepared.modules()):
        if isinstance(module, _SegmentationNet):
            module._prepare_inference()
    if dtype is not None:
        prepared = prepared.to(dtype=dtype)
    if channels_last:
        prepared = prepared.to(memory_format=torch.channels_last)
    for module in prepared.modules():
        if isinstance(module, _SegmentationNet):
            module.input_dtype = dtype
            module.input_channels_last = channels_last
    for p in prepared.parameters():
        p.requires_grad_(False)
    return prepared
