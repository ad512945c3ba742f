"""The inference copy of a head (:func:`prepare_for_inference`): batch norms folded, activations in place, the
convolutions fused with their activations on CPU, each network's own rewriting, optional bf16 and channels_last.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_weights

from domadapt.plugin import fused_conv

from .blocks import ConvBNAct, _SegmentationNet, fused_conv_available

__all__ = ["prepare_for_inference"]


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
