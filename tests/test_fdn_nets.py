"""FDN's networks: parameter counts against the reference code's architecture (dawnos/fdn-pr, fdn/networks/pr.py,
at its 128 x 128 input), code shapes, the layer norm, gradients."""

from __future__ import annotations

import pytest
import torch

from domadapt.nets.fdn import (AppearanceCompatibilityDiscriminator, AppearanceEncoder, FDNDecoder, FDNLayerNorm,
                               PlaceDomainDiscriminator, PlaceEncoder)


def params(net: torch.nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


def conv(cin: int, cout: int, k: int) -> int:
    return cin * cout * k * k + cout


# The reference code's modules built and counted (its layer norm has one scale per norm, see the module docstring).
REFERENCE = {"place": 804_608, "appearance": 2_832_584, "decoder": 1_043_398, "compat": 2_803_588,
             "domain": 11_144_964}


def test_parameter_counts_equal_the_reference_codes_with_its_scalar_layer_norm_scale():
    assert params(PlaceEncoder()) == REFERENCE["place"]
    assert params(AppearanceEncoder()) == REFERENCE["appearance"]
    assert params(FDNDecoder(ln_affine="scalar")) == REFERENCE["decoder"]
    assert params(AppearanceCompatibilityDiscriminator(ln_affine="scalar")) == REFERENCE["compat"]
    assert params(PlaceDomainDiscriminator(ln_affine="scalar")) == REFERENCE["domain"]


def test_the_counts_follow_from_the_architecture():
    # Place encoder: 7x7 3->64, 4x4 s2 64->64->128->128->128, 3x3 128->64; instance norm without affine.
    assert REFERENCE["place"] == (conv(3, 64, 7) + conv(64, 64, 4) + conv(64, 128, 4) + 2 * conv(128, 128, 4)
                                  + conv(128, 64, 3))
    # Appearance encoder: 7x7 3->64, 4x4 s2 64->64->128->256->512, pooling, 1x1 512->8; no norm.
    assert REFERENCE["appearance"] == (conv(3, 64, 7) + conv(64, 64, 4) + conv(64, 128, 4) + conv(128, 256, 4)
                                       + conv(256, 512, 4) + conv(512, 8, 1))
    # Decoder: 1x1 72->128, three 5x5 convs with layer norm (128, 128, 64), 7x7 64->3.
    ln_scalar = lambda c: 1 + c  # noqa: E731 - one shared scale, a shift per channel
    assert REFERENCE["decoder"] == (conv(72, 128, 1) + conv(128, 128, 5) + ln_scalar(128) + conv(128, 128, 5)
                                    + ln_scalar(128) + conv(128, 64, 5) + ln_scalar(64) + conv(64, 3, 7))
    assert REFERENCE["compat"] == (conv(72, 128, 4) + ln_scalar(128) + conv(128, 256, 4) + ln_scalar(256)
                                   + conv(256, 512, 4) + ln_scalar(512) + conv(512, 64, 1) + conv(64, 1, 1))
    assert REFERENCE["domain"] == (conv(128, 256, 4) + ln_scalar(256) + conv(256, 512, 4) + ln_scalar(512)
                                   + conv(512, 1024, 4) + ln_scalar(1024) + conv(1024, 128, 1) + conv(128, 1, 1))
    # With a scale per channel (the default), each layer norm holds C - 1 parameters more.
    assert params(FDNDecoder()) == REFERENCE["decoder"] + (128 - 1) + (128 - 1) + (64 - 1)
    assert params(PlaceDomainDiscriminator()) == REFERENCE["domain"] + 255 + 511 + 1023


def test_codes_images_and_logits_have_the_papers_shapes():
    x = torch.randn(2, 3, 128, 128)
    place, appearance = PlaceEncoder()(x), AppearanceEncoder()(x)
    assert place.shape == (2, 64, 8, 8) and place[0].numel() == 4096
    assert appearance.shape == (2, 8, 1, 1)
    image = FDNDecoder()(place, appearance)
    assert image.shape == (2, 3, 128, 128) and image.abs().max() <= 1.0
    assert AppearanceCompatibilityDiscriminator()(place, appearance).shape == (2, 1, 1, 1)
    assert PlaceDomainDiscriminator()(place, place.flip(0)).shape == (2, 1, 1, 1)
    # Other sizes: a 64 x 96 image gives a 4 x 6 place code.
    assert PlaceEncoder(in_channels=1, base=8, place_channels=16)(torch.randn(1, 1, 64, 96)).shape == (1, 16, 4, 6)


def test_sizes_that_do_not_divide_are_named():
    with pytest.raises(ValueError, match="divisible by 16; got 60x64"):
        PlaceEncoder(base=8)(torch.randn(1, 3, 60, 64))


def test_layer_norm_normalises_each_sample_over_channels_and_positions():
    norm = FDNLayerNorm(3)
    with torch.no_grad():
        norm.gamma.fill_(1.0)
    x = torch.randn(4, 3, 5, 6) * torch.tensor([1.0, 5.0, 0.1, 3.0]).view(4, 1, 1, 1) + 7.0
    y = norm(x)
    flat = y.reshape(4, -1)
    assert torch.allclose(flat.mean(1), torch.zeros(4), atol=1e-5)
    assert torch.allclose(flat.std(1), torch.ones(4), atol=1e-4)
    assert FDNLayerNorm(3, affine="scalar").gamma.shape == (1,)
    with pytest.raises(ValueError, match="affine 'row'"):
        FDNLayerNorm(3, affine="row")


def test_gradients_reach_every_parameter():
    x = torch.randn(2, 3, 32, 32)
    nets = [PlaceEncoder(base=8, place_channels=8), AppearanceEncoder(base=8, appearance_dim=4),
            FDNDecoder(base=8, place_channels=8, appearance_dim=4)]
    place, appearance = nets[0](x), nets[1](x)
    compat = AppearanceCompatibilityDiscriminator(place_channels=8, appearance_dim=4)
    domain = PlaceDomainDiscriminator(place_channels=8)
    x8 = torch.randn(2, 3, 128, 128)
    p8 = PlaceEncoder(base=8, place_channels=8)(x8)
    loss = nets[2](place, appearance).square().mean() + compat(p8, appearance).mean() + domain(p8, p8).mean()
    loss.backward()
    for net in nets + [compat, domain]:
        for name, p in net.named_parameters():
            assert p.grad is not None and torch.isfinite(p.grad).all(), (type(net).__name__, name)
