"""Masks are coloured with the MFNet palette, and the overlay grid PNG is written whole, at its documented width."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from domadapt.errors import DataError
from domadapt_segmentation.metrics import MFNET_CLASSES
from domadapt_segmentation.plots import PALETTE, colorize, overlay, save_overlays

H, W = 12, 16


def _masks(n: int, seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return [torch.randint(0, 9, (H, W), generator=g) for _ in range(n)]


def test_palette_is_the_mfnet_codes_colours():
    assert PALETTE.dtype == np.uint8 and PALETTE.shape == (9, 3)
    assert PALETTE[0].tolist() == [0, 0, 0]          # unlabeled
    assert PALETTE[1].tolist() == [64, 0, 128]       # car
    assert PALETTE[8].tolist() == [192, 64, 0]       # bump
    assert len({tuple(c) for c in PALETTE.tolist()}) == 9


def test_colorize_maps_ids_to_the_palette():
    mask = torch.tensor([[0, 1, 2], [8, 7, 3]])
    out = colorize(mask)
    assert out.dtype == np.uint8 and out.shape == (2, 3, 3)
    assert out[0, 1].tolist() == [64, 0, 128] and out[1, 0].tolist() == [192, 64, 0]
    np.testing.assert_array_equal(out, PALETTE[mask.numpy()])
    np.testing.assert_array_equal(colorize(mask.numpy().astype(np.uint8)[None]), out)  # (1, H, W), uint8


def test_colorize_refuses_bad_ids():
    with pytest.raises(ValueError, match="class id 9, outside 0..8"):
        colorize(np.array([[0, 9]]))
    with pytest.raises(ValueError, match="class id -1"):
        colorize(torch.tensor([[-1, 0]]))
    with pytest.raises(ValueError, match="integer class ids"):
        colorize(np.zeros((2, 2)))
    with pytest.raises(DataError, match="class id 2, outside 0..1"):
        colorize(np.array([[2]]), palette=[[0, 0, 0], [255, 255, 255]])


def test_overlay_tints_classes_and_leaves_unlabeled_grey():
    image = np.full((3, 2, 2), 0.5, np.float32)  # mid grey
    out = overlay(image, np.array([[0, 1], [4, 0]]), alpha=0.5)
    assert out[0, 0].tolist() == [128, 128, 128] and out[1, 1].tolist() == [128, 128, 128]
    # 0.5 * 0.5 + 0.5 * (64, 0, 128) / 255, times 255, rounded.
    assert out[0, 1].tolist() == [96, 64, 128]
    # Four channels: the thermal channel (here 1.0) is tinted by default, RGB (0.5) with on="rgb".
    rgbt = np.concatenate([image, np.ones((1, 2, 2), np.float32)])
    assert overlay(rgbt, np.zeros((2, 2), int))[0, 0].tolist() == [255, 255, 255]
    assert overlay(rgbt, np.zeros((2, 2), int), on="rgb")[0, 0].tolist() == [128, 128, 128]
    with pytest.raises(ValueError, match="a mask must have its image's height and width"):
        overlay(image, np.zeros((3, 2), int))


def test_save_overlays_writes_one_png_of_the_documented_width(tmp_path):
    g = torch.Generator().manual_seed(1)
    images = torch.rand(2, 4, H, W, generator=g)  # RGB + thermal: two input columns
    truths = _masks(2)
    preds = {"Source only": _masks(2, 1), "MDI": [m.numpy().astype(np.uint8) for m in _masks(2, 2)]}
    out = save_overlays(tmp_path / "sub" / "overlays.png", images, truths, preds, list(MFNET_CLASSES),
                        titles=["00001N.png  mIoU 12.3 %", "00002D.png  mIoU 45.6 %"], cell=1.5, dpi=80)
    assert out == tmp_path / "sub" / "overlays.png"
    with Image.open(out) as im:
        assert im.format == "PNG"
        # RGB | thermal | ground truth | Source only | MDI: 5 columns of 1.5 inch at 80 dpi.
        assert im.size[0] == 5 * 1.5 * 80
        # Two rows of 1.5 * 12/16 inch images plus headings, row titles and the legend.
        assert 2 * 1.125 * 80 < im.size[1] < 2 * 1.125 * 80 + 3.0 * 80
        pixels = np.asarray(im.convert("RGB"))
    assert pixels.std() > 0
    # Every legend swatch is drawn in its class colour (car, bump).
    for cid in (1, 8):
        assert (np.abs(pixels.astype(int) - PALETTE[cid].astype(int)).sum(-1) == 0).sum() > 0
    assert sorted(p.name for p in out.parent.iterdir()) == ["overlays.png"]  # no temporary file left


def test_save_overlays_one_prediction_list_and_grey_inputs(tmp_path):
    images = [np.random.default_rng(0).random((1, H, W)), np.random.default_rng(1).random((H, W))]
    out = save_overlays(tmp_path / "o.png", images, _masks(2), _masks(2, 3), cell=1.0, dpi=60)
    with Image.open(out) as im:
        assert im.size[0] == 3 * 60  # input | ground truth | prediction


def test_save_overlays_refuses_bad_input(tmp_path):
    images, truths = [np.zeros((3, H, W))], _masks(1)
    path = tmp_path / "x.png"
    with pytest.raises(ValueError, match="1 images but 2 predictions 'a'"):
        save_overlays(path, images, truths, {"a": _masks(2)})
    with pytest.raises(ValueError, match=r"ground truth mask of image 0 holds class id 9"):
        save_overlays(path, images, [torch.full((H, W), 9)], _masks(1))
    with pytest.raises(ValueError, match=r"prediction mask of a\.png is 4x4 but its image is 12x16"):
        save_overlays(path, images, truths, [np.zeros((4, 4), int)], titles=["a.png"])
    with pytest.raises(ValueError, match="C = 1 .*got shape \\(2, 12, 16\\)"):
        save_overlays(path, [np.zeros((2, H, W))], truths, _masks(1))
    with pytest.raises(ValueError, match="10 classes but the palette has 9 colours"):
        save_overlays(path, images, truths, _masks(1), [f"c{i}" for i in range(10)])
    with pytest.raises(ValueError, match=r"images with \[1, 3\] channels"):
        save_overlays(path, [np.zeros((3, H, W)), np.zeros((1, H, W))], _masks(2), _masks(2))
    assert not path.exists()


def test_a_failed_write_leaves_the_previous_png_and_no_temporary(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    path = save_overlays(tmp_path / "o.png", [np.zeros((1, H, W))], _masks(1), _masks(1), cell=1.0, dpi=40)
    before = path.read_bytes()

    def broken(self, *args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError, match="disk full"):
        save_overlays(path, [np.ones((1, H, W))], _masks(1, 5), _masks(1, 6), cell=1.0, dpi=40)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["o.png"]
