"""FDN's toy networks (MNIST and linear): parameter counts against the reference code's architectures
(dawnos/fdn-pr, fdn/networks/mnist.py and fdn/networks/gaussian_nd.py), code shapes, gradients."""

from __future__ import annotations

import pytest
import torch

from domadapt.nets.fdn_small import (LinearAppearanceCompatibilityDiscriminator, LinearAppearanceEncoder,
                                     LinearDecoder, LinearPlaceDomainDiscriminator, LinearPlaceEncoder,
                                     MNISTAppearanceCompatibilityDiscriminator, MNISTAppearanceEncoder,
                                     MNISTDecoder, MNISTPlaceDomainDiscriminator, MNISTPlaceEncoder)


def params(net: torch.nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


def conv(cin: int, cout: int, k: int) -> int:
    return cin * cout * k * k + cout


linear = lambda cin, cout: cin * cout + cout  # noqa: E731


# The reference architecture's counts: its MNIST modules built with their default sizes and counted.
MNIST_REFERENCE = {"place": 24_528, "appearance": 21_064, "decoder": 55_147, "compat": 27_901, "domain": 102_441}
# The reference architecture's counts for the N-d Gaussian experiment, dim_x = 50, dim_enc_s = dim_enc_a = 5.
LINEAR_REFERENCE = {"place": 255, "appearance": 255, "decoder": 550, "compat": 3_761, "domain": 3_761}


def test_mnist_parameter_counts_equal_the_reference():
    assert params(MNISTPlaceEncoder()) == MNIST_REFERENCE["place"]
    assert params(MNISTAppearanceEncoder()) == MNIST_REFERENCE["appearance"]
    assert params(MNISTDecoder()) == MNIST_REFERENCE["decoder"]
    assert params(MNISTDecoder(tanh=True)) == MNIST_REFERENCE["decoder"]
    assert params(MNISTAppearanceCompatibilityDiscriminator()) == MNIST_REFERENCE["compat"]
    assert params(MNISTPlaceDomainDiscriminator()) == MNIST_REFERENCE["domain"]


def test_mnist_counts_follow_from_the_architecture():
    trunk = conv(3, 8, 3) + conv(8, 16, 3) + conv(16, 32, 3)
    assert MNIST_REFERENCE["place"] == trunk + conv(32, 64, 3)
    assert MNIST_REFERENCE["appearance"] == trunk + conv(32, 32, 3) + conv(32, 16, 3) + conv(16, 8, 3)
    assert MNIST_REFERENCE["decoder"] == (conv(72, 128, 1) + conv(128, 32, 3) + conv(32, 16, 3) + conv(16, 16, 3)
                                          + conv(16, 8, 3) + conv(8, 8, 3) + conv(8, 3, 3))
    assert MNIST_REFERENCE["compat"] == (conv(72, 32, 3) + conv(32, 16, 3) + conv(16, 8, 3) + conv(8, 4, 3)
                                         + linear(64, 16) + linear(16, 1))
    assert MNIST_REFERENCE["domain"] == (conv(128, 64, 3) + conv(64, 32, 3) + conv(32, 16, 3) + conv(16, 8, 3)
                                         + linear(128, 32) + linear(32, 8) + linear(8, 1))


def test_linear_parameter_counts_equal_the_reference_at_dim_x_50():
    shape = (50, 1, 1)
    assert params(LinearPlaceEncoder(shape, 5)) == LINEAR_REFERENCE["place"]
    assert params(LinearAppearanceEncoder(shape, 5)) == LINEAR_REFERENCE["appearance"]
    assert params(LinearDecoder(shape, 5, 5)) == LINEAR_REFERENCE["decoder"]
    assert params(LinearAppearanceCompatibilityDiscriminator(5, 5)) == LINEAR_REFERENCE["compat"]
    assert params(LinearPlaceDomainDiscriminator(5)) == LINEAR_REFERENCE["domain"]
    # The defaults are the reference's sizes.
    assert params(LinearPlaceEncoder()) == 255 and params(LinearDecoder()) == 550


def test_linear_counts_follow_from_the_architecture():
    assert LINEAR_REFERENCE["place"] == linear(50, 5)
    assert LINEAR_REFERENCE["decoder"] == linear(10, 50)
    hidden = 4 * 10  # (dim_s + dim_a) * 4, and dim_s * 2 * 4 for the place-domain one
    mlp = linear(10, hidden) + 2 * linear(hidden, hidden) + linear(hidden, 1)
    assert LINEAR_REFERENCE["compat"] == mlp and LINEAR_REFERENCE["domain"] == mlp
    assert params(LinearAppearanceCompatibilityDiscriminator(3, 7)) == mlp
    assert params(LinearPlaceDomainDiscriminator(8)) == (linear(16, 64) + 2 * linear(64, 64) + linear(64, 1))


def test_mnist_codes_images_and_logits_have_the_reference_shapes():
    x = torch.randn(2, 3, 28, 28)
    place, appearance = MNISTPlaceEncoder()(x), MNISTAppearanceEncoder()(x)
    assert place.shape == (2, 64, 4, 4)
    assert appearance.shape == (2, 8, 1, 1)
    image = MNISTDecoder()(place, appearance)
    assert image.shape == (2, 3, 28, 28)
    assert MNISTDecoder(tanh=True)(place, appearance).abs().max() <= 1.0
    assert MNISTAppearanceCompatibilityDiscriminator()(place, appearance).shape == (2, 1, 1, 1)
    assert MNISTPlaceDomainDiscriminator()(place, place.flip(0)).shape == (2, 1, 1, 1)


def test_mnist_decoder_ends_without_an_activation_as_the_reference():
    dec = MNISTDecoder()
    assert isinstance(dec.net[-1], torch.nn.Conv2d)
    with torch.no_grad():
        dec.net[-1].bias.fill_(5.0)
    out = dec(torch.zeros(1, 64, 4, 4), torch.zeros(1, 8, 1, 1))
    assert out.min() > 1.0  # not squashed into [-1, 1]


def test_mnist_appearance_code_tiles_like_the_reference_repeat():
    dec = MNISTDecoder()
    place, appearance = torch.randn(2, 64, 4, 4), torch.randn(2, 8, 1, 1)
    tiled = appearance.repeat(1, 1, 4, 4)
    assert torch.allclose(dec(place, appearance), dec(place, tiled))


def test_mnist_nets_reject_other_sizes_clearly():
    with pytest.raises(ValueError, match="28 x 28"):
        MNISTAppearanceEncoder()(torch.randn(1, 3, 64, 64))
    with pytest.raises(ValueError, match="code_size"):
        MNISTPlaceDomainDiscriminator()(torch.randn(1, 64, 8, 8), torch.randn(1, 64, 8, 8))


def test_mnist_in_channels_are_configurable():
    x = torch.randn(2, 1, 28, 28)
    place, appearance = MNISTPlaceEncoder(in_channels=1)(x), MNISTAppearanceEncoder(in_channels=1)(x)
    assert MNISTDecoder(out_channels=1)(place, appearance).shape == (2, 1, 28, 28)


@pytest.mark.parametrize("shape", [(1, 8, 8), (50, 1, 1), (3, 4, 5)])
def test_linear_nets_flatten_images_and_reshape_back(shape):
    x = torch.randn(4, *shape)
    enc_p, enc_a = LinearPlaceEncoder(shape, 6), LinearAppearanceEncoder(shape, 3)
    place, appearance = enc_p(x), enc_a(x)
    assert place.shape == (4, 6, 1, 1) and appearance.shape == (4, 3, 1, 1)
    image = LinearDecoder(shape, 6, 3)(place, appearance)
    assert image.shape == (4, *shape)
    assert LinearAppearanceCompatibilityDiscriminator(6, 3)(place, appearance).shape == (4, 1, 1, 1)
    assert LinearPlaceDomainDiscriminator(6)(place, place.flip(0)).shape == (4, 1, 1, 1)


def test_linear_encoder_is_one_affine_map_of_the_flattened_image():
    enc = LinearPlaceEncoder((1, 8, 8), 5)
    x = torch.randn(3, 1, 8, 8)
    w, b = enc.net.weight.view(5, 64), enc.net.bias
    assert torch.allclose(enc(x).view(3, 5), x.view(3, 64) @ w.T + b, atol=1e-6)
    with pytest.raises(ValueError, match="image_shape"):
        enc(torch.randn(3, 64, 1, 1))


def test_linear_discriminator_matches_the_reference_layer_order():
    d = LinearAppearanceCompatibilityDiscriminator(5, 5)
    kinds = [type(m).__name__ for m in d.net]
    assert kinds == ["Conv2d", "LeakyReLU", "Conv2d", "LeakyReLU", "Conv2d"]
    assert d.net[1].negative_slope == 0.2 and d.classifier.in_features == 40


def test_gradients_reach_every_parameter():
    x = torch.randn(2, 3, 28, 28)
    nets = [MNISTPlaceEncoder(), MNISTAppearanceEncoder(), MNISTDecoder(),
            MNISTAppearanceCompatibilityDiscriminator(), MNISTPlaceDomainDiscriminator()]
    enc_p, enc_a, dec, compat, domain = nets
    place, appearance = enc_p(x), enc_a(x)
    loss = (dec(place, appearance).square().mean() + compat(place, appearance).mean()
            + domain(place, place.flip(0)).mean())
    loss.backward()
    for net in nets:
        assert all(p.grad is not None for p in net.parameters()), type(net).__name__

    v = torch.randn(4, 1, 8, 8)
    lin = [LinearPlaceEncoder((1, 8, 8)), LinearAppearanceEncoder((1, 8, 8)), LinearDecoder((1, 8, 8)),
           LinearAppearanceCompatibilityDiscriminator(), LinearPlaceDomainDiscriminator()]
    enc_p, enc_a, dec, compat, domain = lin
    place, appearance = enc_p(v), enc_a(v)
    loss = (dec(place, appearance).square().mean() + compat(place, appearance).mean()
            + domain(place, place.flip(0)).mean())
    loss.backward()
    for net in lin:
        assert all(p.grad is not None for p in net.parameters()), type(net).__name__


def test_bad_image_shape_is_rejected():
    with pytest.raises(ValueError, match="image_shape"):
        LinearDecoder((64,))
