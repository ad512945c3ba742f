"""What the segmentation heads are built of: :class:`ConvBNAct` (3x3 convolution, batch norm, activation) with its
fused oneDNN path on CPU, and ``_SegmentationNet``, the heads' common base (the input check, the replicate padding
to the total stride, an inference copy's input conversion).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from domadapt.plugin import fused_conv, fused_conv_op

__all__ = ["ConvBNAct", "fused_conv_available"]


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

