"""Classifier shapes and the self-ensembling network's size."""

import pytest
import torch

from domadapt_digits.nets import LeNet, SEClassifier, create_classifier


@pytest.mark.parametrize("name", ["se", "lenet"])
@pytest.mark.parametrize("size", [28, 32])
@pytest.mark.parametrize("channels", [1, 3])
def test_output_shapes(name, size, channels):
    net = create_classifier(name, in_channels=channels, num_classes=10, image_size=size).eval()
    assert net(torch.zeros(5, channels, size, size)).shape == (5, 10)


def test_non_square_input():
    assert SEClassifier(image_size=(16, 24)).eval()(torch.zeros(2, 1, 16, 24)).shape == (2, 10)


def _conv(k, cin, cout):
    return k * k * cin * cout + cout


def _fc(i, o):
    return i * o + o


def test_se_parameter_count_at_32():
    expected = (_conv(5, 1, 32) + 2 * 32 + _conv(3, 32, 64) + 2 * 64 + _conv(3, 64, 64) + 2 * 64
                + _fc(64 * 8 * 8, 256) + _fc(256, 10))
    assert sum(p.numel() for p in SEClassifier(1, 10, 32).parameters()) == expected


def test_lenet_parameter_count_at_32():
    expected = _conv(5, 1, 6) + _conv(5, 6, 16) + _fc(16 * 5 * 5, 120) + _fc(120, 84) + _fc(84, 10)
    assert sum(p.numel() for p in LeNet(1, 10, 32).parameters()) == expected


def test_unknown_name_lists_choices():
    with pytest.raises(ValueError, match=r"'resnet'.*'se', 'lenet'"):
        create_classifier("resnet")


def test_too_small_input_is_refused():
    with pytest.raises(ValueError, match="at least 16x16.*got 8x8"):
        LeNet(image_size=8)
    with pytest.raises(ValueError, match="got 2x2"):
        SEClassifier(image_size=2)
