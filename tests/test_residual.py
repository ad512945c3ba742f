"""The ``norms`` checkpoint level (domadapt.nets.residual): a residual block's outputs and gradients equal the
stock block's in every padding, layout, batch size, with dropout, with Winograd convolutions and under autocast;
it keeps two maps per block and runs each convolution once."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode

from domadapt.nets import InvariantModel, ResnetBlock, ResnetGenerator, set_checkpointing
from domadapt.nets.residual import lean_form
from domadapt.nets.winograd import set_convolution


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max())


def _run(net, x, seed=None):
    """Output and the gradients of ``x`` and of every parameter for a fixed upstream gradient."""
    x = x.detach().clone().requires_grad_()
    if seed is not None:
        torch.manual_seed(seed)
    y = net(x)
    y = y[0] if isinstance(y, tuple) else y
    gy = torch.randn(y.shape, dtype=y.dtype, generator=torch.Generator().manual_seed(3))
    grads = torch.autograd.grad(y, [x, *net.parameters()], gy.to(memory_format=torch.channels_last)
                                if y.dim() == 4 and y.shape[1] > 1 else gy)
    return y.detach(), grads


def _close(got, want, tol: float) -> bool:
    """Every gradient within ``tol`` of the largest of all (a conv bias before an instance norm has a gradient
    of zero but for rounding, so each one's own scale is no measure)."""
    scale = max(float(w.abs().max()) for w in want)
    return scale > 0 and all(g.shape == w.shape and float((g - w).abs().max()) <= tol * scale
                             for g, w in zip(got, want))


def _pair(block: nn.Module):
    lean = copy.deepcopy(block)
    set_checkpointing(lean, "norms")
    return block, lean


@pytest.mark.parametrize("padding", ["reflect", "replicate", "zero"])
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("batch", [1, 3])
def test_a_lean_block_equals_the_stock_block_in_float64(padding, channels_last, batch):
    torch.manual_seed(0)
    stock, lean = _pair(ResnetBlock(6, padding_type=padding).double())
    assert lean_form(lean.conv_block) is not None
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    x = torch.randn(batch, 6, 9, 7, dtype=torch.float64).contiguous(memory_format=fmt)
    stock.to(memory_format=fmt), lean.to(memory_format=fmt)
    y0, g0 = _run(stock, x)
    y1, g1 = _run(lean, x)
    assert y1.is_contiguous(memory_format=fmt)
    assert _rel(y1, y0) < 1e-12
    assert _close(g1, g0, 1e-12)


@pytest.mark.parametrize("training", [True, False])
def test_dropout_draws_the_stock_blocks_mask_and_passes_the_gradient_where_it_kept(training):
    torch.manual_seed(0)
    stock, lean = _pair(ResnetBlock(5, use_dropout=True).double().train(training))
    assert lean_form(lean.conv_block).dropout is not None
    x = torch.randn(2, 5, 8, 8, dtype=torch.float64)
    y0, g0 = _run(stock, x, seed=11)
    y1, g1 = _run(lean, x, seed=11)
    assert _rel(y1, y0) < 1e-12
    assert _close(g1, g0, 1e-12)
    if training:  # a different draw gives a different output: the mask is used
        y2, _ = _run(lean, x, seed=12)
        assert _rel(y2, y0) > 1e-3


@pytest.mark.parametrize("channels_last", [False, True])
def test_fp32_nets_with_winograd_convolutions(channels_last):
    torch.manual_seed(0)
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    for net, x in ((ResnetGenerator(1, 3, ngf=4, n_blocks=2), torch.randn(1, 1, 16, 16)),
                   (InvariantModel(3, 1, ngf=8, n_blocks=3), torch.randn(2, 3, 13, 11))):
        set_convolution(net, "winograd")
        stock, lean = _pair(net)
        stock.to(memory_format=fmt), lean.to(memory_format=fmt)
        x = x.contiguous(memory_format=fmt)
        y0, g0 = _run(stock, x)
        y1, g1 = _run(lean, x)
        assert _rel(y1, y0) < 1e-5
        assert _close(g1, g0, 1e-5)


def test_under_bf16_autocast_the_gradients_are_as_close_to_fp32s_as_the_stock_blocks():
    """The lean block keeps its first norm's output in bf16 where the stock one rebuilds it from the norm's input
    in fp32: the gradients differ from the stock block's by far less than bf16 differs from fp32, and lie as
    close to the fp32 ones."""
    torch.manual_seed(0)
    stock = ResnetGenerator(3, 3, ngf=8, n_blocks=2)
    lean, full = copy.deepcopy(stock), copy.deepcopy(stock)
    set_checkpointing(lean, "norms")
    x = torch.randn(2, 3, 16, 16)
    grads = {}
    for name, gen in (("stock", stock), ("lean", lean), ("fp32", full)):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=name != "fp32"):
            z = gen(gen(x))  # applied twice, as in the cycle
        assert z.dtype == (torch.float32 if name == "fp32" else torch.bfloat16)
        z.float().square().mean().backward()
        grads[name] = torch.cat([p.grad.flatten() for p in gen.parameters()])
    assert all(p.grad.dtype == torch.float32 for p in lean.parameters())

    def dist(a, b):
        return float((grads[a] - grads[b]).norm() / grads[b].norm())
    assert dist("lean", "stock") < 0.2 * dist("stock", "fp32")
    assert dist("lean", "fp32") < 1.1 * dist("stock", "fp32")


class _Count(TorchDispatchMode):
    def __init__(self):
        super().__init__()
        self.calls = {}

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.calls[func] = self.calls.get(func, 0) + 1
        return func(*args, **(kwargs or {}))


def _saved_maps(net, x) -> tuple[int, int]:
    """How many distinct maps of ``x``'s size the backward pass keeps (parameters aside), and how many
    convolutions forward and backward run."""
    saved = {}

    def pack(t):
        if t.numel() == x.numel() and not isinstance(t, nn.Parameter):
            saved[t.untyped_storage().data_ptr()] = t.numel()
        return t

    x = x.detach().clone().requires_grad_()
    with _Count() as count:
        with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
            y = net(x)
        y.sum().backward()
    return len(saved), count.calls.get(torch.ops.aten.convolution.default, 0)


def test_two_maps_per_block_and_no_convolution_twice():
    torch.manual_seed(0)
    blocks = nn.Sequential(*[ResnetBlock(4) for _ in range(3)])
    x = torch.randn(1, 4, 8, 8)
    counts = {}
    for level in ("none", "convs", "blocks", "norms"):
        net = copy.deepcopy(blocks)
        set_checkpointing(net, level)
        counts[level] = _saved_maps(net, x)
    # norms: each block's input and first norm's output, and the last block's output
    assert counts["norms"] == (2 * 3 + 1, 2 * 3)
    assert counts["convs"] == (3 * 3, 2 * 3)  # input and both convolutions' outputs
    assert counts["blocks"][1] == 4 * 3  # the blocks' convolutions run again
    assert counts["none"][0] > counts["convs"][0]


def test_blocks_of_another_form_keep_the_convs_level():
    torch.manual_seed(0)
    block = ResnetBlock(4, norm="batch")
    assert lean_form(block.conv_block) is None
    stock, lean = _pair(block)
    assert set_checkpointing(copy.deepcopy(block), "norms") == 1
    x = torch.randn(2, 4, 8, 8)
    y0, g0 = _run(stock, x)
    y1, g1 = _run(lean, x)
    assert torch.allclose(y1, y0) and all(torch.allclose(a, b, atol=1e-6) for a, b in zip(g1, g0))
    assert _saved_maps(lean, x)[1] == 2  # as convs: no convolution twice


def test_without_gradients_the_block_runs_as_the_stock_one():
    torch.manual_seed(0)
    stock, lean = _pair(InvariantModel(3, 1, ngf=4, n_blocks=2))
    x = torch.randn(1, 3, 12, 12)
    with torch.no_grad():
        assert torch.equal(lean(x)[0], stock(x)[0])
