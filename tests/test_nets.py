"""Tests of domadapt.nets: parameter counts against the official releases, shapes, norms, init, and dtypes."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from domadapt.nets import (
    InstanceNorm2d, InvariantModel, NLayerDiscriminator, keep_grad_channels_last, ResnetBlock, ResnetGenerator, get_norm_layer, init_weights,
    self_abstraction, whiten,
)


def n_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def conv_params(c_in: int, c_out: int, k: int, bias: bool = True) -> int:
    return c_in * c_out * k * k + (c_out if bias else 0)


def resblock_params(d: int) -> int:
    # Two 3x3 convs d->d with bias; instance norm without affine adds nothing.
    return 2 * (9 * d * d + d)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


# --- parameter counts -------------------------------------------------------------------------------------------


def test_generator_9_blocks_matches_official_count():
    assert n_params(ResnetGenerator(3, 3, 64, n_blocks=9, norm="instance")) == 11_378_179


def test_generator_6_blocks_matches_formula():
    ngf = 64
    expected = (
        conv_params(3, ngf, 7)
        + conv_params(ngf, 2 * ngf, 3)
        + conv_params(2 * ngf, 4 * ngf, 3)
        + 6 * resblock_params(4 * ngf)
        + conv_params(4 * ngf, 2 * ngf, 3)  # ConvTranspose2d weights have the same count
        + conv_params(2 * ngf, ngf, 3)
        + conv_params(ngf, 3, 7)
    )
    assert n_params(ResnetGenerator(3, 3, ngf, n_blocks=6)) == expected
    # Cross-check the formula against the official 9-block figure.
    assert expected + 3 * resblock_params(4 * ngf) == 11_378_179


def test_discriminator_matches_official_count():
    assert n_params(NLayerDiscriminator(3, 64, 3, norm="instance")) == 2_764_737


def test_invariant_model_count():
    assert n_params(InvariantModel(3, 1, 64, 9)) == 677_313


def test_invariant_model_one_channel_input_count():
    expected = 677_313 - conv_params(3, 64, 7) + conv_params(1, 64, 7)
    assert n_params(InvariantModel(input_nc=1)) == expected


def test_state_dict_keys_follow_official_layout():
    # Same Sequential indices as the official code, so its checkpoints load without renaming keys.
    gen_keys = ResnetGenerator(3, 3, ngf=8, n_blocks=9).state_dict().keys()
    assert {"model.1.weight", "model.10.conv_block.1.weight", "model.19.weight", "model.26.bias"} <= set(gen_keys)
    disc_keys = NLayerDiscriminator(3, ndf=8, n_layers=3).state_dict().keys()
    assert {"model.0.weight", "model.8.weight", "model.11.bias"} <= set(disc_keys)


def test_batch_norm_drops_conv_bias():
    block = ResnetBlock(8, norm="batch")
    convs = [m for m in block.modules() if isinstance(m, nn.Conv2d)]
    assert all(c.bias is None for c in convs)
    assert all(c.bias is not None for c in ResnetBlock(8, norm="none").modules() if isinstance(c, nn.Conv2d))


# --- shapes and ranges ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("padding_type", ["reflect", "replicate", "zero"])
@pytest.mark.parametrize("norm", ["instance", "batch", "none"])
def test_generator_shape_and_range(norm, padding_type):
    net = ResnetGenerator(3, 2, ngf=8, n_blocks=2, norm=norm, padding_type=padding_type, use_dropout=True)
    y = net(torch.randn(2, 3, 32, 32) * 3)
    assert y.shape == (2, 2, 32, 32)
    assert y.min() >= -1 and y.max() <= 1


def test_generator_exposes_sequential_model():
    net = ResnetGenerator(3, 3, ngf=8, n_blocks=2)
    assert isinstance(net.model, nn.Sequential)
    assert isinstance(net.model[-1], nn.Tanh)


@pytest.mark.parametrize(("size", "patch"), [(32, 2), (128, 14)])
def test_discriminator_patch_map(size, patch):
    net = NLayerDiscriminator(3, ndf=8, n_layers=3)
    assert net(torch.randn(2, 3, size, size)).shape == (2, 1, patch, patch)


@pytest.mark.parametrize(("h", "w"), [(28, 28), (32, 40)])
@pytest.mark.parametrize("input_nc", [1, 3])
def test_invariant_model_shapes(input_nc, h, w):
    net = InvariantModel(input_nc=input_nc, ngf=8, n_blocks=3)
    y, f = net(torch.randn(2, input_nc, h, w))
    assert y.shape == (2, 1, h, w)
    assert f.shape == (2, 8, h, w)
    assert (y >= 0).all()


def test_invariant_model_split_and_methods_agree():
    net = InvariantModel(ngf=8, n_blocks=9).eval()
    blocks_in_lower = sum(isinstance(m, ResnetBlock) for m in net.lower)
    blocks_in_upper = sum(isinstance(m, ResnetBlock) for m in net.upper)
    assert (blocks_in_lower, blocks_in_upper) == (5, 4)
    x = torch.randn(1, 3, 16, 16)
    y, f = net(x)
    torch.testing.assert_close(f, net.features(x))
    torch.testing.assert_close(y, net.head(f))


# --- self-abstraction -------------------------------------------------------------------------------------------


def test_whiten_zero_mean_unit_variance():
    y = torch.randn(3, 4, 20, 24) * 7.5 + 12.0
    z = whiten(y)
    torch.testing.assert_close(z.mean(dim=(2, 3)), torch.zeros(3, 4), atol=1e-4, rtol=0)
    torch.testing.assert_close(z.var(dim=(2, 3), unbiased=False), torch.ones(3, 4), atol=1e-4, rtol=0)


def test_self_abstraction_is_relu_of_whiten():
    y = torch.randn(2, 1, 16, 16) * 0.3 - 4.0
    out = self_abstraction(y)
    assert (out >= 0).all()
    torch.testing.assert_close(out, torch.relu(whiten(y)))
    assert (out > 0).any()


def test_whiten_rejects_bad_eps():
    with pytest.raises(ValueError, match="-1"):
        whiten(torch.randn(1, 1, 4, 4), eps=-1)


# --- init -------------------------------------------------------------------------------------------------------


def test_init_weights_normal():
    net = nn.Sequential(nn.Conv2d(256, 256, 3), nn.BatchNorm2d(256), nn.Linear(32, 32))
    assert init_weights(net, "normal", 0.02) is net
    conv, bn, lin = net
    assert conv.weight.std().item() == pytest.approx(0.02, rel=0.02)
    assert conv.weight.mean().abs().item() < 1e-3
    assert torch.count_nonzero(conv.bias) == 0 and torch.count_nonzero(lin.bias) == 0
    assert bn.weight.mean().item() == pytest.approx(1.0, abs=0.01)
    assert torch.count_nonzero(bn.bias) == 0


@pytest.mark.parametrize("init_type", ["xavier", "kaiming", "orthogonal"])
def test_init_weights_other_types_zero_biases(init_type):
    net = init_weights(ResnetGenerator(3, 3, ngf=8, n_blocks=1, norm="none"), init_type)
    biases = [m.bias for m in net.modules() if isinstance(m, nn.modules.conv._ConvNd)]
    assert biases and all(torch.count_nonzero(b) == 0 for b in biases)


def test_init_weights_rejects_unknown_type():
    with pytest.raises(ValueError, match="uniformish"):
        init_weights(nn.Linear(2, 2), "uniformish")


# --- memory format and autocast ---------------------------------------------------------------------------------


def _tiny_nets():
    return [ResnetGenerator(3, 3, ngf=8, n_blocks=2), NLayerDiscriminator(3, ndf=8), InvariantModel(3, 1, 8, 3)]


def _first(out):
    return out[0] if isinstance(out, tuple) else out


@pytest.mark.parametrize("index", range(3))
def test_channels_last_matches_contiguous(index):
    net = init_weights(_tiny_nets()[index]).eval()
    x = torch.randn(2, 3, 32, 32)
    with torch.no_grad():
        ref = _first(net(x))
        net_cl = copy.deepcopy(net).to(memory_format=torch.channels_last)
        out = _first(net_cl(x.contiguous(memory_format=torch.channels_last)))
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=0)


@pytest.mark.parametrize("batch", [1, 3])
@pytest.mark.parametrize("grad_format", [torch.contiguous_format, torch.channels_last])
def test_channels_last_instance_norm_matches_stock_forward_and_backward(batch, grad_format):
    x = torch.randn(batch, 5, 6, 7) * 3 + 1
    g = torch.randn(batch, 5, 6, 7).contiguous(memory_format=grad_format)
    ref_x = x.clone().requires_grad_()
    ref = nn.functional.instance_norm(ref_x, eps=1e-5)
    ref.backward(g.contiguous())  # stock instance norm is wrong at batch 1 for a channels-last gradient
    cl_x = x.contiguous(memory_format=torch.channels_last).requires_grad_()
    out = InstanceNorm2d(5)(cl_x)
    assert out.is_contiguous(memory_format=torch.channels_last)
    out.backward(g)
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=0)
    torch.testing.assert_close(cl_x.grad, ref_x.grad, atol=1e-5, rtol=0)
    # whatever layout the gradient arrives in, the input's gradient leaves channels-last
    assert cl_x.grad.is_contiguous(memory_format=torch.channels_last)


def test_channels_last_instance_norm_edge_shapes_behave_as_the_stock_op():
    one_pixel = torch.randn(2, 4, 1, 1).contiguous(memory_format=torch.channels_last)
    for norm in (nn.InstanceNorm2d(4), InstanceNorm2d(4)):  # the module refuses one pixel (no running stats)
        with pytest.raises(ValueError, match="more than 1 spatial element"):
            norm(one_pixel)
    empty = torch.randn(0, 4, 3, 3).contiguous(memory_format=torch.channels_last)
    assert InstanceNorm2d(4)(empty).shape == (0, 4, 3, 3)


def test_keep_grad_channels_last_turns_a_sliced_gradient_channels_last_and_leaves_other_tensors_alone():
    seen = {}
    x = torch.randn(4, 3, 5, 5).contiguous(memory_format=torch.channels_last).requires_grad_()
    for name, fmt in (("channels_last", torch.channels_last), ("contiguous", torch.contiguous_format)):
        t = x.contiguous(memory_format=fmt) * 2  # a non-leaf in that layout
        assert keep_grad_channels_last(t) is t
        t.register_hook(lambda g, name=name: seen.setdefault(name, g))  # runs after the one registered above
        t[:2].sum().backward()  # slicing sends the gradient back channels-first
    assert seen["channels_last"].is_contiguous(memory_format=torch.channels_last)
    assert seen["contiguous"].is_contiguous() and not seen["contiguous"].is_contiguous(
        memory_format=torch.channels_last)
    torch.testing.assert_close(seen["channels_last"], seen["contiguous"])


@pytest.mark.parametrize("input_format", [torch.contiguous_format, torch.channels_last])
def test_instance_norm_gradient_is_right_at_batch_one_whatever_the_layouts(input_format):
    # PyTorch's own instance norm fails this for a channels-last incoming gradient at batch 1 (see InstanceNorm2d)
    x = torch.randn(1, 3, 4, 5, dtype=torch.double).contiguous(memory_format=input_format).requires_grad_()
    w = torch.randn(1, 3, 4, 5, dtype=torch.double).contiguous(memory_format=torch.channels_last)
    norm = InstanceNorm2d(3)
    assert torch.autograd.gradcheck(lambda t: (norm(t) * w).sum(), (x,))


@pytest.mark.parametrize("index", range(3))
@pytest.mark.parametrize("batch", [1, 2])
def test_channels_last_gradients_match_contiguous(index, batch):
    net = init_weights(_tiny_nets()[index])
    net_cl = copy.deepcopy(net).to(memory_format=torch.channels_last)
    x = torch.randn(batch, 3, 32, 32)
    for model, inp in ((net, x), (net_cl, x.contiguous(memory_format=torch.channels_last))):
        out = model(inp)
        loss = sum(o.pow(2).mean() for o in (out if isinstance(out, tuple) else (out,)))
        loss.backward()
    grads = torch.cat([p.grad.flatten() for p in net.parameters()])
    grads_cl = torch.cat([p.grad.flatten() for p in net_cl.parameters()])
    # relative to the whole gradient: a conv bias before instance norm has an (analytically) zero gradient
    assert (grads_cl - grads).norm() <= 1e-5 * grads.norm()


# bf16 keeps 8 mantissa bits (~0.4% relative error per op); after a dozen layers the outputs, which are of unit
# scale, drift by a few hundredths, so 0.2 absolute catches breakage without flaking on rounding.
BF16_ATOL = 0.2


@pytest.mark.parametrize("index", range(3))
def test_bf16_autocast_close_to_fp32(index):
    net = _tiny_nets()[index].eval()
    x = torch.randn(2, 3, 32, 32)
    with torch.no_grad():
        ref = _first(net(x))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = _first(net(x))
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out.float(), ref, atol=BF16_ATOL, rtol=0)


# --- argument checking ------------------------------------------------------------------------------------------


def test_get_norm_layer_kinds():
    assert isinstance(get_norm_layer("instance")(4), nn.InstanceNorm2d)
    assert not get_norm_layer("instance")(4).affine
    bn = get_norm_layer("batch")(4)
    assert isinstance(bn, nn.BatchNorm2d) and bn.affine and bn.track_running_stats
    assert isinstance(get_norm_layer("none")(4), nn.Identity)


@pytest.mark.parametrize(
    "build",
    [
        lambda: get_norm_layer("layer"),
        lambda: ResnetBlock(8, norm="layer"),
        lambda: ResnetGenerator(3, 3, norm="layer"),
        lambda: NLayerDiscriminator(3, norm="layer"),
        lambda: InvariantModel(norm="layer"),
    ],
)
def test_bad_norm_raises(build):
    with pytest.raises(ValueError, match="'layer'.*instance"):
        build()


@pytest.mark.parametrize(
    "build",
    [
        lambda: ResnetBlock(8, padding_type="circular"),
        lambda: ResnetGenerator(3, 3, padding_type="circular"),
        lambda: ResnetGenerator(3, 3, n_blocks=0, padding_type="circular"),
        lambda: InvariantModel(padding_type="circular"),
    ],
)
def test_bad_padding_raises(build):
    with pytest.raises(ValueError, match="'circular'.*reflect"):
        build()


def test_bad_counts_raise():
    with pytest.raises(ValueError, match="n_blocks"):
        InvariantModel(n_blocks=0)
    with pytest.raises(ValueError, match="ngf"):
        ResnetGenerator(3, 3, ngf=0)


def test_set_checkpointing_levels_and_bad_level():
    from domadapt.nets import set_checkpointing

    gen = ResnetGenerator(1, 3, ngf=4, n_blocks=2)
    m = InvariantModel(3, 1, ngf=4, n_blocks=3)
    assert set_checkpointing(gen, "nets") == 2 and gen.checkpoint_net
    assert set_checkpointing(m, True) == 3 and not m.checkpoint_net
    assert all(b.checkpoint for b in m.modules() if isinstance(b, ResnetBlock))
    assert set_checkpointing(m, "none") == 0
    assert not any(b.checkpoint for b in m.modules() if isinstance(b, ResnetBlock))
    assert set_checkpointing(m, "convs") == 3
    assert all(b.checkpoint == "convs" for b in m.modules() if isinstance(b, ResnetBlock))
    assert set_checkpointing(m, "norms") == 3
    assert all(b.checkpoint == "norms" for b in m.modules() if isinstance(b, ResnetBlock))
    with pytest.raises(ValueError, match="'layers'.*none, norms, convs, blocks, nets"):
        set_checkpointing(m, "layers")


def test_whole_net_checkpointing_gives_the_same_outputs_and_gradients():
    from domadapt.nets import set_checkpointing

    torch.manual_seed(0)
    m = InvariantModel(3, 1, ngf=4, n_blocks=3)
    x = torch.randn(2, 3, 12, 12)

    def run():
        m.zero_grad(set_to_none=True)
        y, f = m(x)
        (y.square().sum() + f.mean()).backward()
        return y.detach(), {n: p.grad.clone() for n, p in m.named_parameters()}

    y_ref, g_ref = run()
    set_checkpointing(m, "nets")
    y_ck, g_ck = run()
    assert torch.equal(y_ck, y_ref)
    for n in g_ref:
        assert torch.allclose(g_ck[n], g_ref[n], rtol=1e-5, atol=1e-7), n
    with torch.no_grad():  # no recomputation bookkeeping without autograd
        assert torch.equal(m(x)[0], y_ref)


def test_the_released_codes_invariant_dropout_is_an_option_of_mdi():
    from domadapt.methods.mdi import MDIMethod
    from domadapt.nets.invariant import InvariantModel

    def dropouts(net):
        return [m for m in net.modules() if isinstance(m, torch.nn.Dropout)]

    plain = MDIMethod(MDIMethod.Config(nef=8, ngf=8, ndf=8, n_blocks=1, invariant_blocks=3), channels=1)
    released = MDIMethod(MDIMethod.Config(nef=8, ngf=8, ndf=8, n_blocks=1, invariant_blocks=3,
                                          invariant_dropout=True), channels=1)
    assert not dropouts(plain.M) and len(dropouts(released.M)) == 3  # one per residual block of M
    assert all(d.p == 0.5 for d in dropouts(released.M)) and not dropouts(released.G_IA)
    count = lambda net: sum(p.numel() for p in net.parameters())  # noqa: E731
    assert count(plain.M) == count(released.M)
    m = InvariantModel(1, 1, 8, 3, use_dropout=True).eval()  # off in eval mode: encoding is deterministic
    x = torch.rand(2, 1, 16, 16)
    assert torch.equal(m(x)[0], m(x)[0])


def test_convs_checkpointing_under_bf16_autocast_runs_a_generator_applied_twice():
    """Autocast casts a weight once per region and caches it: a generator applied to its own output (the cycle)
    casts nothing the second time, while the backward pass's recompute casts again. Selective ("convs")
    checkpointing replays only what its forward pass saw, so it ran the cycle's backward into an error under
    bf16 autocast; the gradients now equal those without checkpointing to bf16's rounding (the cached cast
    sums both uses' gradients in bf16, the uncached one in fp32)."""
    import copy

    from domadapt.nets import set_checkpointing

    torch.manual_seed(0)
    base = ResnetGenerator(3, 3, ngf=4, n_blocks=2)
    x = torch.randn(2, 3, 16, 16)
    grads = {}
    for level in ("none", "blocks", "convs"):
        gen = copy.deepcopy(base)
        set_checkpointing(gen, level)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            y = gen(x)
            z = gen(y)
        assert z.dtype == torch.bfloat16
        z.float().square().mean().backward()
        grads[level] = [p.grad.clone() for p in gen.parameters()]
    scale = max(g.abs().max().item() for g in grads["none"])
    for level in ("blocks", "convs"):
        assert all(torch.allclose(a, b, rtol=0, atol=4e-3 * scale) for a, b in zip(grads["none"], grads[level]))
    # and not by accident: the gradients are not all zero
    assert scale > 0


def test_convs_checkpointing_runs_where_checkpoint_has_no_respect_saved_tensors_hooks(monkeypatch):
    """PyTorch before 2.14 has no ``respect_saved_tensors_hooks`` argument, and its ``checkpoint`` hands any
    argument it does not name to the checkpointed function: ``convs`` failed there with a TypeError. Here a
    ``checkpoint`` of that older signature stands in for the real one, and the gradients equal those of ``none``."""
    import copy

    import torch.utils.checkpoint as ckpt

    from domadapt.nets import set_checkpointing

    real = ckpt.checkpoint

    def older(function, *args, use_reentrant=None, context_fn=ckpt.noop_context_fn, determinism_check="default",
              debug=False, early_stop=True, **kwargs):
        return real(lambda *a: function(*a, **kwargs), *args, use_reentrant=use_reentrant, context_fn=context_fn,
                    determinism_check=determinism_check, debug=debug, early_stop=early_stop)

    torch.manual_seed(0)
    base = ResnetGenerator(3, 3, ngf=4, n_blocks=2)
    x = torch.randn(2, 3, 16, 16)
    grads = {}
    for level in ("none", "convs"):
        gen = copy.deepcopy(base)
        set_checkpointing(gen, level)
        with monkeypatch.context() as m:
            m.setattr(ckpt, "checkpoint", older)
            gen(x).square().mean().backward()
        grads[level] = [p.grad.clone() for p in gen.parameters()]
    assert all(torch.allclose(a, b, rtol=1e-5, atol=1e-7) for a, b in zip(grads["none"], grads["convs"]))
    assert max(g.abs().max().item() for g in grads["none"]) > 0
