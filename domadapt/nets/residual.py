"""The ``norms`` checkpoint level: a residual block whose backward pass keeps two maps and runs no convolution twice.

A CycleGAN residual block computes ``out = x + IN(conv2(pad(relu(IN(conv1(pad(x)))))))``, with affine-free
instance norms ``IN``. For its backward pass autograd keeps, besides the block's input, five maps of its size:
the padded input, the first convolution's output (the norm's input), the ReLU's output, its padded copy and the
second convolution's output. Three of those follow cheaply from the others:

- the backward pass of an affine-free instance norm needs only its output ``y`` and ``s = 1 / sqrt(var + eps)``
  per sample and channel: ``dc = s (g - mean(g) - y mean(g y))``, the means over the image. So the norms keep
  their outputs, not their inputs;
- the second norm's output is ``out - x``, and ``out`` is the next layer's input, which that layer keeps anyway;
- the convolutions' inputs are ``pad(x)`` and ``pad(relu(y1))``: a pad and a ReLU away from maps that are kept.

:func:`lean_residual` therefore keeps ``x``, ``y1`` and ``out`` (and two vectors of ``s``), and its backward pass
rebuilds the two padded inputs, one at a time, and calls the convolutions' own backward kernels (oneDNN's, or the
Winograd ones of :mod:`domadapt.nets.winograd`). Against ``checkpoint: blocks`` it keeps one more map per block
and computes no convolution again; against ``convs`` (the input and both convolutions' outputs) it keeps one map
fewer and recomputes no norm. The numbers are those of the stock block but for rounding: ``y2 = out - x`` and
the norm's gradient from its output differ from autograd's by a few units in the last place, as
``tests/test_residual.py`` measures against the stock block in float64 and float32.

Dropout between the convolutions (the released MDII code's invariant model) keeps a one-byte mask per element,
the positions where the dropped-out ReLU output is positive, which is also where the gradient passes. Under
autocast the block runs as autocast would run it (inputs and parameters cast to the autocast dtype, the ops in
that dtype) and returns the gradients in the parameters' dtype. Blocks of another form (batch norm, affine or
no norm, other layers) keep the ``convs`` level instead, or ``blocks`` where their convolutions are Winograd's:
:func:`lean_form` says which form a block has.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from domadapt.nets.winograd import WinogradConv2d, winograd_conv2d, winograd_conv2d_backward
from domadapt.nets.winograd import _is_channels_last, _memory_format as _layout

__all__ = ["LeanForm", "lean_form", "lean_residual"]

_PADS = {nn.ReflectionPad2d: "reflect", nn.ReplicationPad2d: "replicate"}


@dataclass(frozen=True)
class LeanForm:
    """The layers of a residual block that :func:`lean_residual` computes: its two convolutions and norms, the
    padding mode (``"reflect"``, ``"replicate"``, or ``"zeros"`` for the convolutions' own padding) and the
    dropout between them (``None`` without one)."""

    conv1: nn.Conv2d
    norm1: nn.InstanceNorm2d
    conv2: nn.Conv2d
    norm2: nn.InstanceNorm2d
    pad: str
    dropout: nn.Dropout | None


def _pad_mode(layer: nn.Module) -> str | None:
    for cls, mode in _PADS.items():
        if isinstance(layer, cls) and tuple(layer.padding) == (1, 1, 1, 1):
            return mode
    return None


def _plain_conv(layer: nn.Module, padding: int) -> bool:
    return (type(layer) in (nn.Conv2d, WinogradConv2d) and layer.kernel_size == (3, 3) and layer.stride == (1, 1)
            and layer.dilation == (1, 1) and layer.groups == 1 and layer.padding == (padding, padding)
            and layer.padding_mode == "zeros" and layer.in_channels == layer.out_channels)


def _plain_norm(layer: nn.Module) -> bool:
    return isinstance(layer, nn.InstanceNorm2d) and not layer.affine and not layer.track_running_stats


def lean_form(conv_block: nn.Sequential) -> LeanForm | None:
    """The :class:`LeanForm` of a residual block's ``conv_block`` (pad-conv-norm-ReLU-[dropout]-pad-conv-norm with
    3 x 3 stride-1 convolutions and affine-free instance norms), or ``None`` where it has another form."""
    layers = list(conv_block)
    pad = "zeros"
    if layers and _pad_mode(layers[0]) is not None:
        pad = _pad_mode(layers[0])
        if len(layers) not in (7, 8) or _pad_mode(layers[-3]) != pad:
            return None
        first, second = layers[1:4], layers[-2:]
        middle = layers[4:-3]
    else:
        if len(layers) not in (5, 6):
            return None
        first, second, middle = layers[0:3], layers[-2:], layers[3:-2]
    dropout = None
    if middle:  # the optional dropout between the ReLU and the second pad
        if len(middle) != 1 or type(middle[0]) is not nn.Dropout or middle[0].inplace:
            return None
        dropout = middle[0]
    conv_padding = 1 if pad == "zeros" else 0
    conv1, norm1, relu = first
    conv2, norm2 = second
    if not (_plain_conv(conv1, conv_padding) and _plain_conv(conv2, conv_padding) and _plain_norm(norm1)
            and _plain_norm(norm2) and type(relu) is nn.ReLU and norm1.eps == norm2.eps):
        return None
    return LeanForm(conv1, norm1, conv2, norm2, pad, dropout)


def _memory_format(x: torch.Tensor) -> torch.memory_format:
    return _layout(_is_channels_last(x))


def _norm(c: torch.Tensor, eps: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Affine-free instance norm of ``c (N, C, H, W)``: the output in ``c``'s layout and ``s`` of shape (N, C)
    (float32 for a bf16 or fp16 ``c``), as batch norm over each sample computes them."""
    n, ch, h, w = c.shape
    if n == 1:
        y, _, s = torch.native_batch_norm(c, None, None, None, None, True, 0.0, eps)
        return y, s.view(1, ch)
    if _memory_format(c) == torch.contiguous_format:
        y, _, s = torch.native_batch_norm(c.view(1, n * ch, h, w), None, None, None, None, True, 0.0, eps)
        return y.view(n, ch, h, w), s.view(n, ch)
    parts = [torch.native_batch_norm(one, None, None, None, None, True, 0.0, eps) for one in c.split(1)]
    return torch.cat([p[0] for p in parts]), torch.cat([p[2] for p in parts]).view(n, ch)


def _norm_backward(g: torch.Tensor, y: torch.Tensor, s: torch.Tensor, eps: float) -> torch.Tensor:
    """The gradient of the norm's input from its output ``y`` and ``s``: batch norm's backward kernel given
    ``y`` as its input with mean 0 and ``s = 1`` computes ``g - mean(g) - y mean(g y)``; then times ``s``."""
    n, ch, h, w = y.shape
    layout = _memory_format(y)
    g = g.contiguous(memory_format=layout)  # the kernel is slow, and at batch 1 wrong, on mixed layouts
    whole = n > 1 and layout == torch.contiguous_format  # all samples at once, as (1, N C, H, W)
    count = n * ch if whole else ch
    zeros = torch.zeros(count, dtype=s.dtype, device=s.device)
    ones = torch.ones(count, dtype=s.dtype, device=s.device)

    def one(g1, y1):
        return torch.ops.aten.native_batch_norm_backward(g1, y1, None, None, None, zeros, ones, True, eps,
                                                         [True, False, False])[0]
    if n == 1:
        d = one(g, y)
    elif whole:
        d = one(g.view(1, n * ch, h, w), y.view(1, n * ch, h, w)).view(n, ch, h, w)
    else:
        d = torch.cat([one(g1, y1) for g1, y1 in zip(g.split(1), y.split(1))])
    return d.mul_(s.view(n, ch, 1, 1).to(d.dtype))


def _pad(x: torch.Tensor, mode: str) -> torch.Tensor:
    return x if mode == "zeros" else F.pad(x, (1, 1, 1, 1), mode=mode)


def _relu_padded(y: torch.Tensor, mode: str) -> torch.Tensor:
    """``pad(relu(y))`` as one new tensor: the ReLU in place on the padded copy (padding moves values only)."""
    return torch.relu(y) if mode == "zeros" else F.pad(y, (1, 1, 1, 1), mode=mode).relu_()


def _pad_backward(g: torch.Tensor, x: torch.Tensor, mode: str) -> torch.Tensor:
    if mode == "reflect":
        return torch.ops.aten.reflection_pad2d_backward(g, x, [1, 1, 1, 1])
    if mode == "replicate":
        return torch.ops.aten.replication_pad2d_backward(g, x, [1, 1, 1, 1])
    return g


def _winograd(conv: nn.Conv2d, x: torch.Tensor, w: torch.Tensor) -> bool:
    """Whether ``conv`` computes ``x`` by Winograd (as :class:`WinogradConv2d` decides; autocast is off here)."""
    return (isinstance(conv, WinogradConv2d) and x.device.type == "cpu" and x.dtype == torch.float32
            and w.dtype == torch.float32)


def _conv(conv, x, w, b):
    if _winograd(conv, x, w):
        return winograd_conv2d(x, w, b, conv.padding)
    return F.conv2d(x, w, b, padding=conv.padding)


def _conv_backward(conv, g, x, w, has_bias: bool, mask: list[bool]):
    """``(dx, dw, db)`` of the convolution ``conv`` of ``x`` by ``w`` for the output gradient ``g``, the entries
    ``mask`` leaves out ``None``."""
    mask = [mask[0], mask[1], mask[2] and has_bias]
    if not any(mask):
        return None, None, None
    g = g.contiguous(memory_format=_memory_format(x))
    if _winograd(conv, x, w):
        return winograd_conv2d_backward(g, x, w, conv.padding, mask)
    dx, dw, db = torch.ops.aten.convolution_backward(g, x, w, [w.shape[0]] if has_bias else None, [1, 1],
                                                     list(conv.padding), [1, 1], False, [0, 0], 1, mask)
    return (dx if mask[0] else None), (dw if mask[1] else None), (db if mask[2] else None)


class _LeanResidual(torch.autograd.Function):
    """``x + conv_block(x)`` for a block of :class:`LeanForm` ``form``, its convolutions and norms in ``dtype``
    (the residual sum in ``x``'s dtype, as autocast computes it); keeps ``x``, ``y1``, the output, the two norms'
    ``s`` and, with dropout, the mask of the positive dropped-out ReLU outputs."""

    @staticmethod
    def forward(ctx, x, w1, b1, w2, b2, form: LeanForm, dropout_p: float, dtype: torch.dtype):
        eps = form.norm1.eps
        y1, s1 = _norm(_conv(form.conv1, _pad(x.to(dtype), form.pad), w1, b1), eps)
        kept = None
        if dropout_p > 0:
            r = F.dropout(torch.relu(y1), dropout_p, training=True)  # the stock block's call: the same numbers
            kept = r > 0  # where the gradient passes the dropout and the ReLU alike
            r = _pad(r, form.pad)
        else:
            r = _relu_padded(y1, form.pad)
        y2, s2 = _norm(_conv(form.conv2, r, w2, b2), eps)
        del r
        out = y2.add_(x) if y2.dtype == x.dtype else x + y2
        ctx.save_for_backward(x, y1, out, s1, s2, w1, w2, kept)
        ctx.form, ctx.dropout_p, ctx.dtype = form, dropout_p, dtype
        ctx.has_bias = (b1 is not None, b2 is not None)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g):
        x, y1, out, s1, s2, w1, w2, kept = ctx.saved_tensors
        form, p, dtype = ctx.form, ctx.dropout_p, ctx.dtype
        eps = form.norm1.eps
        need_x, need_w1, need_b1, need_w2, need_b2 = ctx.needs_input_grad[:5]
        g = g.contiguous(memory_format=_memory_format(x))
        dc2 = _norm_backward(g.to(dtype), (out - x).to(dtype), s2, eps)
        scale = 0.0 if p >= 1 else 1.0 / (1.0 - p)  # dropout's scale of what it keeps
        r = _relu_padded(y1, form.pad) if kept is None else _pad(y1.mul(kept).mul_(scale), form.pad)
        first = need_x or need_w1 or need_b1
        dp2, dw2, db2 = _conv_backward(form.conv2, dc2, r, w2, ctx.has_bias[1], [first, need_w2, need_b2])
        del dc2, r
        dx = dw1 = db1 = None
        if first:
            dr = _pad_backward(dp2, y1, form.pad)
            del dp2
            if kept is None:  # the ReLU's backward kernel: dr where y1 > 0, else 0
                dy1 = torch.ops.aten.threshold_backward(dr, y1, 0)
            else:
                dy1 = dr.mul_(kept).mul_(scale)
            del dr
            dc1 = _norm_backward(dy1, y1, s1, eps)
            del dy1
            xc = x.to(dtype)
            dp1, dw1, db1 = _conv_backward(form.conv1, dc1, _pad(xc, form.pad), w1, ctx.has_bias[0],
                                           [need_x, need_w1, need_b1])
            if need_x:
                dx = _pad_backward(dp1, xc, form.pad).to(x.dtype).add_(g)
        return dx, dw1, db1, dw2, db2, None, None, None


def lean_residual(form: LeanForm, x: torch.Tensor) -> torch.Tensor:
    """``x + conv_block(x)`` of a residual block of :class:`LeanForm` ``form`` (from :func:`lean_form`), with the
    backward pass described in the module's docstring. Under autocast the convolutions and norms run in the
    autocast dtype, their inputs and parameters cast to it as autocast casts a convolution's, and the residual
    sum in the wider of the two dtypes, as in the stock block."""
    params = [form.conv1.weight, form.conv1.bias, form.conv2.weight, form.conv2.bias]
    p = form.dropout.p if form.dropout is not None and form.dropout.training else 0.0
    kind = x.device.type
    if torch.amp.is_autocast_available(kind) and torch.is_autocast_enabled(kind):
        dtype = torch.get_autocast_dtype(kind)
        params = [None if t is None else t.to(dtype) for t in params]
        with torch.autocast(kind, enabled=False):
            return _LeanResidual.apply(x, *params, form, p, dtype)
    return _LeanResidual.apply(x, *params, form, p, x.dtype)
