"""Winograd F(4x4, 3x3) convolutions: the same outputs and gradients as the direct convolution, in every layout
and size; the fallbacks; the recipe switch (train.convolution)."""

from __future__ import annotations

import logging
import os
import shutil
import threading

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from domadapt.api import prepare_run_dir
from domadapt.errors import RecipeError
from domadapt.nets import InvariantModel, NLayerDiscriminator, ResnetGenerator
from domadapt.nets import winograd
from domadapt.nets.winograd import WinogradConv2d, compiled_transforms, set_convolution, winograd_conv2d
from domadapt.recipe import parse_recipe
from domadapt.testing import tiny_recipe_data
from domadapt.train.trainer import Trainer, build_method


@pytest.fixture
def eager():
    """The tile transforms eager, not compiled (the same arithmetic, slower)."""
    before = compiled_transforms()
    compiled_transforms(False)
    yield
    compiled_transforms(before)


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).detach().abs().max() / b.detach().abs().max())


def _both(x, w, b, padding, dtype=torch.float32, channels_last=False):
    """Output and gradients (x, w, b) of the direct and the Winograd convolution for one upstream gradient."""
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    x = x.to(dtype).contiguous(memory_format=fmt).requires_grad_()
    w = w.to(dtype).contiguous(memory_format=fmt).requires_grad_()
    b = None if b is None else b.to(dtype).requires_grad_()
    inputs = (x, w) if b is None else (x, w, b)
    y_direct = F.conv2d(x, w, b, padding=padding)
    gy = torch.randn(y_direct.shape, dtype=dtype, generator=torch.Generator().manual_seed(1))
    g_direct = torch.autograd.grad(y_direct, inputs, gy)
    y_wino = winograd_conv2d(x, w, b, padding)
    g_wino = torch.autograd.grad(y_wino, inputs, gy)
    return (y_direct, *g_direct), (y_wino, *g_wino)


CASES = [  # (N, C, K, H, W, padding, bias): whole 4x4 blocks, partial blocks, one channel, wide
    (2, 5, 7, 10, 10, 0, True), (1, 3, 4, 9, 13, 1, False), (3, 1, 2, 6, 6, 0, True), (1, 6, 6, 7, 5, 2, True),
    (2, 16, 8, 18, 18, 0, True),
]


@pytest.mark.parametrize("case", CASES)
def test_float64_winograd_equals_the_direct_convolution_to_rounding(case, eager):
    # In float64 the only difference is rounding: the transforms are exact for F(4x4, 3x3).
    n, c, k, h, w, padding, bias = case
    g = torch.Generator().manual_seed(0)
    x, wt = torch.randn(n, c, h, w, generator=g), torch.randn(k, c, 3, 3, generator=g)
    b = torch.randn(k, generator=g) if bias else None
    direct, wino = _both(x, wt, b, padding, torch.float64)
    for name, d, v in zip(("y", "dx", "dw", "db"), direct, wino):
        assert d.shape == v.shape, name
        assert _rel(v, d) < 1e-12, name


@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("case", CASES[:3])
def test_float32_winograd_is_within_1e5_of_the_direct_convolution_in_both_layouts(case, channels_last, eager):
    n, c, k, h, w, padding, bias = case
    g = torch.Generator().manual_seed(0)
    x, wt = torch.randn(n, c, h, w, generator=g), torch.randn(k, c, 3, 3, generator=g) * 0.2
    b = torch.randn(k, generator=g) if bias else None
    direct, wino = _both(x, wt, b, padding, channels_last=channels_last)
    for name, d, v in zip(("y", "dx", "dw", "db"), direct, wino):
        assert _rel(v, d) < 2e-5, name
    # the output and the input gradient come in the input's layout, the filter gradient in the filter's (with one
    # input channel the two layouts are the same memory, and the output is contiguous)
    fmt = torch.channels_last if channels_last and c > 1 else torch.contiguous_format
    for t in wino[:3]:
        assert t.is_contiguous(memory_format=fmt)


def test_only_the_gradients_asked_for_are_computed(eager):
    x = torch.randn(1, 2, 8, 8, requires_grad=True)
    w = torch.randn(3, 2, 3, 3)  # a frozen filter: no filter gradient
    (dx,) = torch.autograd.grad(winograd_conv2d(x, w, padding=1).sum(), (x,))
    (ref,) = torch.autograd.grad(F.conv2d(x, w, padding=1).sum(), (x,))
    assert _rel(dx, ref) < 2e-5


def test_second_derivatives_are_refused_not_wrong(eager):
    x = torch.randn(1, 2, 8, 8, requires_grad=True)
    w = torch.randn(3, 2, 3, 3, requires_grad=True)
    (dx,) = torch.autograd.grad(winograd_conv2d(x, w).pow(2).sum(), (x,), create_graph=True)
    with pytest.raises(RuntimeError, match="once_differentiable|twice"):
        dx.sum().backward()


def test_bad_shapes_are_refused_with_their_sizes():
    with pytest.raises(ValueError, match=r"3 x 3 filters, got weight of shape \(2, 2, 5, 5\)"):
        winograd_conv2d(torch.randn(1, 2, 8, 8), torch.randn(2, 2, 5, 5))
    with pytest.raises(ValueError, match=r"\(1, 3, 8, 8\) does not match"):
        winograd_conv2d(torch.randn(1, 3, 8, 8), torch.randn(2, 2, 3, 3))
    with pytest.raises(ValueError, match="smaller than the 3 x 3 filter"):
        winograd_conv2d(torch.randn(1, 2, 2, 2), torch.randn(2, 2, 3, 3))


def test_set_convolution_switches_only_the_eligible_convolutions_and_keeps_the_state_dict():
    net = ResnetGenerator(1, 3, ngf=4, n_blocks=2)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    classes = [type(m) for m in net.modules()]
    assert set_convolution(net, "winograd") == 4  # two 3x3 convolutions per block; the 7x7 and strided ones stay
    assert sum(type(m) is WinogradConv2d for m in net.modules()) == 4
    assert all(m.stride == (1, 1) and m.kernel_size == (3, 3) for m in net.modules() if type(m) is WinogradConv2d)
    after = net.state_dict()
    assert list(after) == list(before) and all(torch.equal(after[k], before[k]) for k in before)
    assert set_convolution(net, "direct") == 4
    assert [type(m) for m in net.modules()] == classes
    assert set_convolution(NLayerDiscriminator(3, 4, 2), "winograd") == 0  # 4x4 strided: none eligible
    with pytest.raises(ValueError, match="unknown convolution algorithm 'fft'"):
        set_convolution(net, "fft")


def test_a_generator_and_the_invariant_model_compute_the_same_with_winograd(eager):
    torch.manual_seed(0)
    nets = [ResnetGenerator(1, 3, ngf=4, n_blocks=2), InvariantModel(3, 1, ngf=4, n_blocks=2)]
    for net, inp in zip(nets, (torch.rand(2, 1, 16, 16), torch.rand(2, 3, 12, 20))):
        y = net(inp)
        y = y[0] if isinstance(y, tuple) else y
        grads = torch.autograd.grad(y.square().sum(), list(net.parameters()))
        set_convolution(net, "winograd")
        y2 = net(inp)
        y2 = y2[0] if isinstance(y2, tuple) else y2
        grads2 = torch.autograd.grad(y2.square().sum(), list(net.parameters()))
        assert _rel(y2, y) < 1e-4
        # per parameter, against the largest gradient (a bias before instance norm has a gradient of ~0)
        scale = max(float(g.abs().max()) for g in grads)
        assert max(float((a - b).abs().max()) for a, b in zip(grads2, grads)) < 1e-4 * scale


def test_winograd_convolutions_compute_directly_where_they_would_not_pay(monkeypatch):
    conv = nn.Conv2d(2, 3, 3, padding=1)
    set_convolution(conv, "winograd")
    assert type(conv) is WinogradConv2d
    calls = []
    monkeypatch.setattr(winograd, "winograd_conv2d", lambda *a, **k: calls.append(1))
    x = torch.randn(1, 2, 8, 8)
    with torch.autocast("cpu", torch.bfloat16):  # autocast: bf16 convolutions, directly
        y = conv(x)
    assert y.dtype == torch.bfloat16 and not calls
    assert torch.equal(conv.to(torch.float64)(x.double()), F.conv2d(x.double(), conv.weight, conv.bias, padding=1))
    assert not calls
    conv.float()(x)
    assert calls == [1]  # fp32 on the CPU: Winograd


_NO_CC = not (os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang"))


@pytest.mark.skipif(_NO_CC, reason="no C compiler for the compiled transforms here (the eager ones are tested above)")
@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("channels_last", [False, True])
def test_compiled_transforms_compute_what_the_eager_ones_do(case, channels_last):
    n, c, k, h, w_, padding, bias = case
    g = torch.Generator().manual_seed(3)
    x, w, b = torch.randn(n, c, h, w_, generator=g), torch.randn(k, c, 3, 3, generator=g), torch.randn(k, generator=g)
    before = compiled_transforms()
    try:
        compiled_transforms(True)
        _, compiled = _both(x, w, b if bias else None, padding, channels_last=channels_last)
        assert compiled_transforms(), winograd._TRANSFORMS.failure  # compiled (a C compiler is at hand here)
        compiled_transforms(False)
        direct, eager = _both(x, w, b if bias else None, padding, channels_last=channels_last)
    finally:
        compiled_transforms(before)
    for got, want, ref in zip(compiled, eager, direct):
        assert _rel(got, want) < 2e-5 and _rel(got, ref) < 2e-5
    fmt = torch.channels_last if channels_last and c > 1 and k > 1 else torch.contiguous_format
    assert compiled[0].is_contiguous(memory_format=fmt) and compiled[1].is_contiguous(memory_format=fmt)


@pytest.mark.skipif(_NO_CC, reason="no C compiler for the compiled transforms here")
def test_compiled_transforms_read_any_strides_and_reuse_their_workspaces(monkeypatch):
    transforms = winograd._Transforms()
    monkeypatch.setattr(winograd, "_TRANSFORMS", transforms)
    g = torch.Generator().manual_seed(4)
    big, w = torch.randn(2, 9, 12, 14, generator=g), torch.randn(4, 5, 3, 3, generator=g)
    x = big[:, 2:7, 1:11]  # a view: the larger tensor's strides, an offset
    gy = torch.randn(2, 4, 8, 12, generator=g)
    xd, wd = x.detach().requires_grad_(), w.detach().requires_grad_()
    want = (F.conv2d(xd, wd), *torch.autograd.grad(F.conv2d(xd, wd), (xd, wd), gy))
    for _ in range(2):  # the second time through the same workspaces
        xw, ww = x.detach().requires_grad_(), w.detach().requires_grad_()
        y = winograd_conv2d(xw, ww)
        got = (y, *torch.autograd.grad(y, (xw, ww), gy))
        assert all(_rel(a, b) < 2e-5 for a, b in zip(got, want))
    assert transforms.compile and len(transforms._workspaces) == 6  # tiles, filters, products, their gradients


@pytest.mark.skipif(_NO_CC, reason="no C compiler for the compiled transforms here")
@pytest.mark.parametrize("channels_last", [False, True])
def test_a_large_image_goes_through_in_parts_with_the_same_result(monkeypatch, channels_last):
    transforms = winograd._Transforms()
    transforms.chunk_bytes = 3 * 36 * 6 * 6 * 4  # three tile rows: 6 tiles of 36 points at 6 channels, fp32
    monkeypatch.setattr(winograd, "_TRANSFORMS", transforms)
    assert transforms.rows_per_chunk(2 * 6, 6, 6) == 3 and transforms.rows_per_chunk(2, 6, 6) == 2
    assert transforms.rows_per_chunk(9, 600, 600) == 1  # at least one row
    assert transforms.rows_per_chunk(8, 6, 6) == 3 and transforms.rows_per_chunk(7, 6, 6) == 3  # 3 + 3 + 2, 3 + 2 + 2
    g = torch.Generator().manual_seed(5)
    x, w, b = torch.randn(2, 5, 22, 23, generator=g), torch.randn(6, 5, 3, 3, generator=g), torch.randn(6, generator=g)
    direct, parts = _both(x, w, b, 1, channels_last=channels_last)  # 2 images x 6 tile rows: 4 parts, the last short
    for got, want in zip(parts, direct):
        assert _rel(got, want) < 2e-5
    sizes = {buf.numel() for buf in transforms._workspaces.values()}
    assert max(sizes) <= transforms.chunk_bytes // 4  # no workspace larger than a part


def test_parts_hold_about_part_tiles_tiles_and_come_out_even():
    transforms = winograd._Transforms()
    assert (transforms.part_tiles, transforms.chunk_bytes) == (256, 32 << 20)
    # the invariant model's blocks at 128 x 128, batch 2: 64 tile rows of 32 tiles, 2.4 MB of tiles per part
    assert transforms.rows_per_chunk(64, 32, 64) == 8
    assert transforms.rows_per_chunk(8, 8, 256) == 8  # a generator's blocks at 32 x 32: 64 tiles, one part
    assert transforms.rows_per_chunk(120, 160, 64) == 2  # a 480 x 640 image: 320 tiles per part
    assert transforms.rows_per_chunk(9, 30, 64) == 9  # 270 tiles: one part
    assert transforms.rows_per_chunk(11, 30, 64) == 6  # 330 tiles: 6 + 5 rows, not 9 + 2
    # a part's tiles stay within chunk_bytes where part_tiles would pass it: 1,024 channels, 147 KB a tile
    assert transforms.rows_per_chunk(64, 32, 1024) == 7 and 36 * 32 * 7 * 1024 * 4 <= transforms.chunk_bytes


@pytest.mark.skipif(_NO_CC, reason="no C compiler for the compiled transforms here")
def test_the_kernels_are_compiled_once_into_the_cache_and_then_loaded(tmp_path, monkeypatch):
    monkeypatch.setenv("DOMADAPT_KERNEL_CACHE", str(tmp_path / "kernels"))
    winograd.build_kernels()
    built = list((tmp_path / "kernels").iterdir())
    assert len(built) == 1 and built[0].suffix == ".so"  # the library alone: no temporary file left

    def no_compiler(*args, **kwargs):
        raise AssertionError("compiled again")

    monkeypatch.setattr(winograd.subprocess, "run", no_compiler)
    assert winograd.build_kernels().wg_input_transform  # loaded from the cache


def test_a_compiler_that_fails_is_reported_and_leaves_nothing_behind(tmp_path, monkeypatch):
    failing = tmp_path / "cc"
    failing.write_text("#!/bin/sh\necho 'cc: error: unrecognized option' >&2\necho 'second line' >&2\nexit 1\n")
    failing.chmod(0o755)
    monkeypatch.setenv("CC", str(failing))
    monkeypatch.setenv("DOMADAPT_KERNEL_CACHE", str(tmp_path / "kernels"))
    with pytest.raises(RuntimeError, match=r"could not compile winograd_kernels.c: cc: error: unrecognized option$"):
        winograd.build_kernels()
    assert list((tmp_path / "kernels").iterdir()) == []


def test_a_failed_compile_falls_back_to_the_eager_transforms_with_a_warning(monkeypatch, caplog):
    def broken():
        raise RuntimeError("no C compiler found\nmore detail")

    transforms = winograd._Transforms()
    monkeypatch.setattr(winograd, "_TRANSFORMS", transforms)
    monkeypatch.setattr(winograd, "build_kernels", broken)
    x, w = torch.randn(1, 2, 8, 8), torch.randn(3, 2, 3, 3)
    with caplog.at_level(logging.WARNING, logger="domadapt.nets.winograd"):
        y = winograd_conv2d(x, w, padding=1)
    assert _rel(y, F.conv2d(x, w, padding=1)) < 2e-5
    assert not transforms.compile and transforms.failure == "RuntimeError: no C compiler found"
    assert "run eagerly" in caplog.text


def test_the_recipe_switch_builds_winograd_nets_and_refuses_convs_checkpointing(tmp_path, eager):
    data = tiny_recipe_data()
    data["train"]["convolution"] = "winograd"
    recipe = parse_recipe(data)
    method = build_method(recipe)
    assert sum(type(m) is WinogradConv2d for m in method.modules()) == 2 * (1 + 1 + 2)  # G_IA, G_IB, M's blocks
    assert not any(type(m) is WinogradConv2d for m in build_method(parse_recipe(tiny_recipe_data())).modules())
    prepare_run_dir(tmp_path / "run", recipe)
    trainer = Trainer(recipe, tmp_path / "run", show_progress=False)
    assert "3x3 convolutions by winograd (train.convolution)" in trainer.fast_paths()
    trainer.fit()  # a whole fit in fp32 on the CPU, through the Winograd convolutions
    assert (tmp_path / "run" / "checkpoints" / "last.pt").exists()
    data["method"]["checkpoint"] = "convs"
    with pytest.raises(RecipeError, match="train.convolution: .*checkpoint: convs"):
        parse_recipe(data)
    data["train"]["convolution"] = "fft"
    with pytest.raises(RecipeError, match="train.convolution"):
        parse_recipe(data)


def test_the_environment_can_keep_the_transforms_eager(monkeypatch):
    monkeypatch.setenv("DOMADAPT_WINOGRAD_COMPILE", "0")
    assert not winograd._Transforms().compile
    monkeypatch.setenv("DOMADAPT_WINOGRAD_COMPILE", "1")
    assert winograd._Transforms().compile


def test_fit_says_when_winograd_was_asked_for_but_computes_directly(tmp_path):
    data = tiny_recipe_data()
    data["train"].update(convolution="winograd", precision="bf16")
    recipe = parse_recipe(data)
    prepare_run_dir(tmp_path / "run", recipe)
    line = Trainer(recipe, tmp_path / "run", show_progress=False).fast_paths()
    assert "train.convolution: winograd asked for, but it computes only in fp32 on the CPU" in line


def test_workspaces_are_kept_per_shape_and_only_the_most_recent_ones():
    transforms = winograd._Transforms()
    like = torch.zeros(1)
    first = transforms.workspace(0, (36, 4, 2), like).data_ptr()
    assert transforms.workspace(0, (36, 4, 2), like).data_ptr() == first  # reused, not reallocated
    assert transforms.workspace(1, (36, 4, 2), like).data_ptr() != first  # another slot
    part = transforms.workspace(0, (36, 3, 2), like, capacity=36 * 4 * 2)  # a shorter last part: the same buffer
    assert part.data_ptr() == first and part.shape == (36, 3, 2) and part.is_contiguous()
    for i in range(transforms.kept):
        transforms.workspace(0, (36, 5 + i, 2), like)
    assert len(transforms._workspaces) == transforms.kept
    assert (0, 36 * 4 * 2, like.dtype, like.device) not in transforms._workspaces  # the least recently used went


def test_each_thread_has_workspaces_of_its_own():
    transforms = winograd._Transforms()
    like = torch.zeros(1)
    mine = transforms.workspace(0, (36, 4, 2), like).data_ptr()
    theirs = []
    thread = threading.Thread(target=lambda: theirs.append(transforms.workspace(0, (36, 4, 2), like).data_ptr()))
    thread.start()
    thread.join()
    assert theirs and theirs[0] != mine and transforms.workspace(0, (36, 4, 2), like).data_ptr() == mine


@pytest.mark.parametrize("channels_last", [False, True])
def test_the_backward_pass_without_a_graph_equals_autograds(channels_last):
    """``winograd_conv2d_backward`` (what a backward pass that keeps its own inputs calls): the gradients of the
    autograd path, only those asked for; without the compiled transforms, the direct convolution's."""
    from domadapt.nets.winograd import winograd_conv2d_backward

    fmt = torch.channels_last if channels_last else torch.contiguous_format
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 6, 11, 9, generator=g).contiguous(memory_format=fmt).requires_grad_()
    w = torch.randn(5, 6, 3, 3, generator=g).requires_grad_()
    b = torch.randn(5, generator=g).requires_grad_()
    y = winograd_conv2d(x, w, b, 1)
    dy = torch.randn(y.shape, generator=g)
    want = torch.autograd.grad(y, (x, w, b), dy)
    got = winograd_conv2d_backward(dy, x.detach(), w.detach(), 1, (True, True, True))
    for a, e in zip(got, want):
        assert _rel(a, e) < 1e-6
    assert got[0].is_contiguous(memory_format=fmt)
    only_w = winograd_conv2d_backward(dy, x.detach(), w.detach(), (1, 1), [False, True, False])
    assert only_w[0] is None and only_w[2] is None and _rel(only_w[1], want[1]) < 1e-6
    direct = torch.autograd.grad(F.conv2d(x, w, b, padding=1), (x, w, b), dy)
    before = compiled_transforms()
    try:
        compiled_transforms(False)
        eager = winograd_conv2d_backward(dy, x.detach(), w.detach(), 1, (True, True, True))
    finally:
        compiled_transforms(before)
    for a, e in zip(eager, direct):
        assert _rel(a, e) < 1e-6
