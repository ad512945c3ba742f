"""Segmentation networks: sizes against the official code and the papers, FLOPs, shapes, errors, inference copies.

The FLOP counts run on the meta device (shapes only, no arithmetic), so the 480x640 figures cost nothing; every
real forward pass here is on tiny images. Set ``DOMADAPT_MFNET_OFFICIAL`` to a checkout of haqishen/MFNet-pytorch
to also compare outputs with the official model on the same weights.
"""

import importlib.util
import os
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from domadapt.plugin import Capability, fused_conv
from domadapt_segmentation import blocks, inference
from domadapt_segmentation.nets import SEGMENTATION_NETS, ConvBNAct, MFNet, SegNet, SegNetVGG16, prepare_for_inference


def _params(net):
    return sum(p.numel() for p in net.parameters())


def _conv(cin, cout):  # a 3x3 convolution with bias
    return 9 * cin * cout + cout


def _conv_bn(cin, cout):
    return _conv(cin, cout) + 2 * cout


def _flops(cls, in_channels, h, w, **kw):
    with torch.device("meta"):
        net = cls(in_channels, **kw).eval()
        x = torch.empty(1, in_channels, h, w)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        net(x)
    return counter.get_total_flops()


def _randomise_batch_norms(net, seed=0):
    g = torch.Generator().manual_seed(seed)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            c = m.num_features
            m.running_mean.copy_(torch.rand(c, generator=g) - 0.5)
            m.running_var.copy_(torch.rand(c, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(c, generator=g) + 0.5)
            m.bias.data.copy_(torch.rand(c, generator=g) - 0.5)
    return net


# ---- parameter counts ----------------------------------------------------------------------------------------------

def test_mfnet_parameter_count_is_the_official_models():
    assert _params(MFNet(4, 9)) == 736_275  # haqishen/MFNet-pytorch model/MFNet.py, MFNet(n_class=9)


def test_mfnet_other_channel_counts_change_only_the_first_convolutions():
    # Both first convolutions read every channel: RGB 3 -> C inputs, thermal 1 -> C inputs.
    for c in (1, 3, 2, 5):
        assert _params(MFNet(c, 9)) == 736_275 + 9 * 16 * ((c - 3) + (c - 1))
    assert _params(MFNet(4, 2)) == 736_275 - 7 * (9 * 32 + 1 + 2)


def test_segnet_parameter_count_is_the_official_models():
    # The official SegNet(n_class=9) defaults to in_channels=4 (RGB + thermal): 1,982,523.
    assert _params(SegNet(4, 9)) == 1_982_523
    assert _params(SegNet(3, 9)) == 1_982_523 - 9 * 32
    assert SegNet().in_channels == 3


def test_segnet_vgg16_parameter_count_follows_the_paper():
    widths, depths = (64, 128, 256, 512, 512), (2, 2, 3, 3, 3)
    encoder, cin = 0, 3
    for w, d in zip(widths, depths):
        for _ in range(d):
            encoder += _conv_bn(cin, w)
            cin = w
    vgg16_convs = encoder - 2 * sum(w * d for w, d in zip(widths, depths))
    assert vgg16_convs == 14_714_688  # VGG16's 13 convolutions, weights and biases
    decoder = (3 * _conv_bn(512, 512)  # stage 5
               + 2 * _conv_bn(512, 512) + _conv_bn(512, 256)
               + 2 * _conv_bn(256, 256) + _conv_bn(256, 128)
               + _conv_bn(128, 128) + _conv_bn(128, 64)
               + _conv_bn(64, 64) + _conv(64, 9))  # conv1_2_D, then the classifier conv1_1_D without norm
    assert _params(SegNetVGG16(3, 9)) == encoder + decoder == 29_448_201
    assert _params(SegNetVGG16(3, 11)) == 29_449_355  # CamVid's 11 classes


# ---- FLOPs --------------------------------------------------------------------------------------------------------

def test_mfnet_flops_at_480x640():
    # FlopCounterMode counts 2 FLOPs per multiply-accumulate, in convolutions only; 2 x 8.296 GMAC = 16.6 GFLOP,
    # the figure.
    flops = _flops(MFNet, 4, 480, 640)
    assert flops == 16_592_601_600
    assert flops == pytest.approx(16.6e9, rel=0.005)
    with torch.device("meta"):
        net = MFNet(4, 9).eval()
        x = torch.empty(1, 4, 480, 640)
    macs = []
    for m in net.modules():
        if isinstance(m, torch.nn.Conv2d):
            m.register_forward_hook(lambda m, i, o: macs.append(o.numel() * m.in_channels * 9))
    with torch.no_grad():
        net(x)
    assert len(macs) == 2 * (5 + 2 * 6) + 4 and flops == 2 * sum(macs)
    assert _flops(MFNet, 4, 96, 128) * 25 == flops  # 96x128 is 1/25 of the pixels


def test_segnet_flops_at_480x640():
    assert _flops(SegNet, 4, 480, 640) == pytest.approx(48.31e9, rel=1e-3)
    assert _flops(SegNetVGG16, 3, 480, 640) == pytest.approx(377.96e9, rel=1e-3)


# ---- shapes, sizes, errors ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("channels", [4, 3, 1])
def test_mfnet_output_shapes(channels):
    net = MFNet(channels, 9).eval()
    with torch.no_grad():
        assert net(torch.randn(2, channels, 32, 48)).shape == (2, 9, 32, 48)
        assert net(torch.randn(1, channels, 50, 70)).shape == (1, 9, 50, 70)


def test_mfnet_split_channels_feed_their_encoders():
    net = _randomise_batch_norms(MFNet(4, 9)).eval()
    x = torch.randn(1, 4, 32, 32)
    with torch.no_grad():
        ref = net(x)
        net.conv1_inf.conv.weight.zero_()  # the thermal stream's first weights see channel 3 only
        y = x.clone()
        y[:, 3] = 0
        assert torch.allclose(net(x), net(y))
        assert not torch.allclose(ref, net(x))


def test_odd_sizes_are_replicate_padded_and_cropped():
    net = _randomise_batch_norms(MFNet(1, 5)).eval()
    x = torch.randn(1, 1, 50, 70)
    with torch.no_grad():
        padded = net(F.pad(x, (0, 10, 0, 14), mode="replicate"))  # 64 x 80
        assert torch.allclose(net(x), padded[:, :, :50, :70], atol=1e-5)


@pytest.mark.parametrize("cls,channels", [(SegNet, 3), (SegNet, 1), (SegNet, 4), (SegNetVGG16, 3)])
def test_segnet_output_shapes(cls, channels):
    net = cls(channels, 9).eval()
    with torch.no_grad():
        assert net(torch.randn(1, channels, 50, 70)).shape == (1, 9, 50, 70)
        if cls is SegNet:
            assert net(torch.randn(2, channels, 32, 64)).shape == (2, 9, 32, 64)


@pytest.mark.parametrize("name", sorted(SEGMENTATION_NETS))
def test_wrong_channel_count_names_it(name):
    cls = SEGMENTATION_NETS[name]
    with torch.device("meta"):
        net = cls(4, 9)
        with pytest.raises(ValueError, match=r"in_channels=4.*3 channels"):
            net(torch.empty(1, 3, 32, 32))
        with pytest.raises(ValueError, match=r"\(N, C, H, W\).*\(3, 32, 32\)"):
            net(torch.empty(3, 32, 32))


@pytest.mark.parametrize("name", sorted(SEGMENTATION_NETS))
def test_every_net_describes_itself_in_one_line(name):
    description = SEGMENTATION_NETS[name].description
    assert isinstance(description, str) and description and "\n" not in description


def test_invalid_sizes_are_refused():
    with pytest.raises(ValueError, match="in_channels >= 1"):
        MFNet(0, 9)
    with pytest.raises(ValueError, match="num_classes >= 1"):
        SegNet(3, 0)


# ---- gradients ----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("cls,channels", [(MFNet, 4), (MFNet, 1), (SegNet, 3)])
def test_gradients_reach_every_parameter(cls, channels):
    torch.manual_seed(0)
    net = cls(channels, 9).train()
    out = net(torch.randn(2, channels, 32, 48))
    (out * torch.randn_like(out)).sum().backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


# ---- inference copies ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("cls,channels", [(MFNet, 4), (MFNet, 1), (SegNet, 3)])
def test_prepare_for_inference_matches_eval_mode(cls, channels):
    torch.manual_seed(0)
    net = _randomise_batch_norms(cls(channels, 9)).train()
    fast = prepare_for_inference(net)
    assert net.training and any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())  # original untouched
    assert not fast.training and not any(isinstance(m, torch.nn.BatchNorm2d) for m in fast.modules())
    assert all(m.inplace for m in fast.modules() if isinstance(m, ConvBNAct))
    assert not any(p.requires_grad for p in fast.parameters())
    x = torch.randn(2, channels, 32, 48)
    with torch.no_grad():
        ref = net.eval()(x)
        got = fast(x)
    assert torch.allclose(got, ref, rtol=1e-4, atol=1e-4 * ref.abs().max().item())


def test_prepare_for_inference_folds_the_vgg16_classifier_safely():
    net = _randomise_batch_norms(SegNetVGG16(3, 4)).eval()
    fast = prepare_for_inference(net)
    x = torch.randn(1, 3, 32, 32)
    with torch.no_grad():
        ref = net(x)
        assert torch.allclose(fast(x), ref, rtol=1e-4, atol=1e-4 * ref.abs().max().item())


_FUSED_BF16 = fused_conv(torch.bfloat16)
_FUSED_FP32 = fused_conv(torch.float32)
needs_fused_bf16 = pytest.mark.skipif(not _FUSED_BF16, reason=f"needs the fused bf16 primitive: {_FUSED_BF16.reason}")
needs_fused_fp32 = pytest.mark.skipif(not _FUSED_FP32, reason=f"needs the fused fp32 primitive: {_FUSED_FP32.reason}")


def _bf16_close_to_fp32(got, ref):
    assert got.dtype == torch.bfloat16 and got.shape == ref.shape
    err = (got.float() - ref).abs()
    # bf16 rounding, as under bf16 autocast: ~0.5% mean; a max-pool index flipped by rounding moves a few pixels more
    assert err.mean() <= 0.02 * ref.abs().mean() and err.max() <= 0.15 * ref.abs().max()


@pytest.mark.parametrize("fused", [pytest.param(True, marks=needs_fused_bf16, id="fused"),
                                   pytest.param(False, id="unfused")])
@pytest.mark.parametrize("cls,channels", [(MFNet, 4), (SegNet, 3)])
def test_prepared_bf16_channels_last_is_close_to_fp32(cls, channels, fused):
    # fused=True requires oneDNN's bf16 primitive (AVX-512 BW/VL/DQ or AVX-NE-CONVERT); fused=False runs the plain
    # bf16 convolutions, which every CPU runs.
    torch.manual_seed(0)
    net = _randomise_batch_norms(cls(channels, 9)).eval()
    fast = prepare_for_inference(net, dtype=torch.bfloat16, channels_last=True, fused=fused)
    assert all(m.fused is fused for m in fast.modules() if isinstance(m, ConvBNAct))
    x = torch.randn(1, channels, 64, 96)
    with torch.no_grad():
        ref = net(x)
        got = fast(x)  # fp32 NCHW in: the copy converts
    _bf16_close_to_fp32(got, ref)
    assert all(p.dtype == torch.float32 for p in net.parameters())  # the original is untouched


@pytest.mark.parametrize("cls,channels", [(MFNet, 4), (SegNet, 3)])
def test_prepared_bf16_falls_back_where_the_cpu_refuses_the_fused_primitive(cls, channels, monkeypatch):
    # What an AVX2-only CPU does, on every machine: the capability says no for bf16, so the default prepared copy
    # never calls the fused op in bf16 (here it would raise, as oneDNN does there) and still computes the net.
    real = blocks._FUSED_CONV

    def refuses_bf16(x, *args):
        if x.dtype == torch.bfloat16:
            raise RuntimeError("mkldnn_convolution: bf16 path needs the cpu support avx_ne_convert or avx512bw")
        return real(x, *args)

    monkeypatch.setattr(blocks, "_FUSED_CONV", refuses_bf16)
    monkeypatch.setattr(blocks, "fused_conv", lambda dtype: Capability("fused", dtype != torch.bfloat16, "test"))
    torch.manual_seed(0)
    net = _randomise_batch_norms(cls(channels, 9)).eval()
    fast = prepare_for_inference(net, dtype=torch.bfloat16, channels_last=True)
    x = torch.randn(1, channels, 64, 96)
    with torch.no_grad():
        _bf16_close_to_fp32(fast(x), net(x))
    with pytest.raises(ValueError, match="fused=True"):
        prepare_for_inference(net, dtype=torch.bfloat16, fused=True)


@pytest.mark.parametrize("dtype", [pytest.param(torch.float32, marks=needs_fused_fp32, id="fp32"),
                                   pytest.param(torch.bfloat16, marks=needs_fused_bf16, id="bf16")])
@pytest.mark.parametrize("cls,channels", [(MFNet, 4), (SegNet, 3)])
def test_prepared_fused_equals_unfused(cls, channels, dtype):
    # Where both run: the same prepared net with the fused op forced off gives the same outputs. In fp32 to float
    # rounding; in bf16 the fused activation acts before the rounding to bf16, so values move by a rounding step.
    torch.manual_seed(0)
    net = _randomise_batch_norms(cls(channels, 9)).eval()
    fused = prepare_for_inference(net, dtype=dtype, channels_last=True, fused=True)
    plain = prepare_for_inference(net, dtype=dtype, channels_last=True, fused=False)
    calls = []
    real = blocks._FUSED_CONV
    x = torch.randn(1, channels, 64, 96)
    with torch.no_grad():
        try:
            blocks._FUSED_CONV = lambda *a: calls.append(1) or real(*a)
            a = fused(x).float()
            n_fused = len(calls)
            b = plain(x).float()
        finally:
            blocks._FUSED_CONV = real
    assert n_fused > 0 and len(calls) == n_fused  # the fused copy used it, the plain one never did
    if dtype == torch.float32:
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-4 * b.abs().max().item())
    else:  # each layer's rounding placed differently compounds through the net as bf16 rounding does
        err = (a - b).abs()
        assert err.mean() <= 0.02 * b.abs().mean() and err.max() <= 0.15 * b.abs().max()


def test_prepared_fused_true_is_refused_where_the_cpu_cannot(monkeypatch):
    refused = Capability("fused oneDNN conv+activation (bfloat16)", False,
                         "oneDNN refuses it on this CPU (test CPU): needs avx512bw")
    for module in (blocks, inference):  # where ConvBNAct reads the capability, where prepare_for_inference words it
        monkeypatch.setattr(module, "fused_conv", lambda dtype: refused)
    with pytest.raises(ValueError, match=r"fused=True.*test CPU.*avx512bw"):
        prepare_for_inference(MFNet(4, 9).eval(), dtype=torch.bfloat16, fused=True)


def test_prepared_mfnet_reads_decode1_sub_pixel_exactly():
    # In float64 the sub-pixel decode1 (a 3x3 conv at half resolution, then pixel_shuffle) equals
    # upsample-then-conv to rounding: the kernel taps are only regrouped.
    torch.manual_seed(0)
    net = _randomise_batch_norms(MFNet(4, 9)).double().eval()
    fast = prepare_for_inference(net)
    assert fast.decode1_subpixel and fast.decode1.conv.out_channels == 36 and fast.decode1.conv.in_channels == 32
    x = torch.randn(2, 4, 48, 80, dtype=torch.float64)
    with torch.no_grad():
        assert torch.allclose(fast(x), net(x), rtol=0, atol=1e-12)


@pytest.mark.parametrize("cls,channels", [(MFNet, 4), (SegNet, 3)])
def test_prepared_copy_without_the_onednn_kernels(cls, channels, monkeypatch):
    # The path of GPUs and of torch builds without oneDNN: plain convolutions and activations, same results.
    monkeypatch.setattr(blocks, "_FUSED_CONV", None)
    net = _randomise_batch_norms(cls(channels, 5)).eval()
    fast = prepare_for_inference(net, channels_last=True)
    x = torch.randn(1, channels, 32, 64)
    with torch.no_grad():
        ref = net(x)
        assert torch.allclose(fast(x), ref, rtol=1e-4, atol=1e-4 * ref.abs().max().item())


def test_prepared_copy_still_differentiates_its_input():
    # With a gradient asked for, the fused CPU kernels (which have no backward) are bypassed.
    fast = prepare_for_inference(MFNet(1, 3))
    x = torch.randn(1, 1, 32, 32, requires_grad=True)
    fast(x).sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


def test_prepare_for_inference_works_on_any_module_and_refuses_statless_norms():
    block = torch.nn.Sequential(ConvBNAct(3, 8), ConvBNAct(8, 4, negative_slope=0.1))
    _randomise_batch_norms(block).eval()
    x = torch.randn(1, 3, 10, 12)
    with torch.no_grad():
        assert torch.allclose(prepare_for_inference(block)(x), block(x), rtol=1e-4, atol=1e-5)
    bad = ConvBNAct(3, 8)
    bad.bn = torch.nn.BatchNorm2d(8, track_running_stats=False)
    with pytest.raises(ValueError, match="running statistics"):
        prepare_for_inference(bad)
    with pytest.raises(ValueError, match="floating dtype"):
        prepare_for_inference(block, dtype=torch.int8)


# ---- the official code, when a checkout is at hand -----------------------------------------------------------------

def _official(module):
    root = os.environ.get("DOMADAPT_MFNET_OFFICIAL")
    path = Path(root or "/nonexistent") / "model" / f"{module}.py"
    if not path.is_file():
        pytest.skip("set DOMADAPT_MFNET_OFFICIAL to a haqishen/MFNet-pytorch checkout")
    spec = importlib.util.spec_from_file_location(f"_official_{module}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("module", ["MFNet", "SegNet"])
def test_same_outputs_as_the_official_code(module):
    official = getattr(_official(module), module)(9)
    _randomise_batch_norms(official)
    ours = (MFNet if module == "MFNet" else SegNet)(4, 9)
    ours.load_state_dict(official.state_dict())  # same parameter names
    x = torch.randn(2, 4, 32, 64)
    with torch.no_grad():
        assert torch.equal(ours.eval()(x), official.eval()(x))
    assert torch.equal(ours.train()(x), official.train()(x))
