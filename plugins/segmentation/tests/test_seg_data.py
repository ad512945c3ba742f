"""The MFNet dataset: its layout, the modalities, the item contract, and every bad-input message."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

_PLUGIN = Path(__file__).resolve().parents[1]
for _p in (_PLUGIN, _PLUGIN.parents[1]):  # the plugin, then the repository root (the core)
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from domadapt.config import build  # noqa: E402
from domadapt.errors import DataError, RecipeError  # noqa: E402
from domadapt_segmentation.data import (CLASS_NAMES, MFNET_URL, SPLITS, MFNetDataset, read_label,  # noqa: E402
                                        select_modality)
from domadapt_segmentation.examples import NAMES, H, W, label, rgbt, write_root  # noqa: E402


def source(root: Path, **options) -> MFNetDataset:
    return MFNetDataset(build(MFNetDataset.Config, {"root": str(root), **options}))


@pytest.fixture
def root(tmp_path) -> Path:
    return write_root(tmp_path / "mfnet")


def one_line_error(fn, *args) -> str:
    with pytest.raises(DataError) as err:
        fn(*args)
    msg = str(err.value)
    assert "\n" not in msg
    return msg


# ------------------------------------------------------------------------------------------ good loading


def test_source_attributes():
    assert CLASS_NAMES == ("unlabeled", "car", "person", "bike", "curve", "car_stop", "guardrail", "color_cone",
                           "bump")
    assert MFNetDataset.num_classes == 9 and MFNetDataset.class_names == CLASS_NAMES
    assert MFNetDataset.splits == SPLITS == ("train", "val", "test", "test_day", "test_night")
    assert "MFNet" in MFNetDataset.description and "\n" not in MFNetDataset.description
    c = MFNetDataset.Config()
    assert (c.root, c.modality) == ("data/mfnet", "rgb")
    with pytest.raises(RecipeError, match="modality"):
        build(MFNetDataset.Config, {"modality": "infrared"})


@pytest.mark.parametrize("modality, channels", [("rgb", (0, 1, 2)), ("thermal", (3,)), ("rgbt", (0, 1, 2, 3))])
def test_items_per_modality(root, modality, channels):
    ds = source(root, modality=modality).load("train")
    assert len(ds) == 3 and ds.channels == len(channels)
    for i in range(3):
        image, mask = ds[i]
        assert image.dtype == torch.float32 and image.shape == (len(channels), H, W)
        expected = torch.from_numpy(rgbt(i)[..., list(channels)].astype(np.float32) / 255).permute(2, 0, 1)
        assert torch.equal(image, expected)
        assert mask.dtype == torch.int64 and mask.shape == (H, W)
        assert torch.equal(mask, torch.from_numpy(label(i).astype(np.int64)))
        assert torch.equal(ds.target(i), mask)
        assert ds.name(i) == NAMES[i]


def test_rgb_and_thermal_items_are_the_same_scene(root):
    rgb = source(root, modality="rgb").load("test")
    thermal = source(root, modality="thermal").load("test")
    both = source(root, modality="rgbt").load("test")
    for i in range(len(both)):
        assert rgb.name(i) == thermal.name(i) == both.name(i)
        assert torch.equal(rgb[i][1], thermal[i][1])
        assert torch.equal(torch.cat([rgb[i][0], thermal[i][0]]), both[i][0])


def test_splits_follow_the_list_files(root):
    s = source(root)
    assert [s.load("val").name(i) for i in range(1)] == ["00002N"]  # blank lines are skipped
    assert len(s.load("val")) == 1 and len(s.load("test")) == 2
    assert s.load("test_day").names == ["00001D"] and s.load("test_night").names == ["00002N"]
    # Names with an extension are accepted.
    (root / "val.txt").write_text("00003D.png\n")
    assert s.load("val").names == ["00003D"]


def test_check_passes_and_returns_the_split(root):
    ds = source(root, modality="thermal").check("train")
    assert ds.names == list(NAMES) and ds.modality == "thermal"
    ds.check(workers=2)  # the threaded path gives the same verdict
    assert "MFNet train (3 images, thermal)" in ds.description


def test_unknown_split_is_a_value_error(root):
    with pytest.raises(ValueError, match="unknown split 'night' for the mfnet_rgbt dataset; expected one of train, "
                                         "val, test, test_day, test_night"):
        source(root).load("night")
    with pytest.raises(ValueError, match="unknown split"):
        source(root).check("night")


def test_select_modality():
    x = torch.arange(4.0).view(4, 1, 1)
    assert select_modality(x, "thermal").flatten().tolist() == [3.0]
    assert select_modality(x, "rgb").flatten().tolist() == [0.0, 1.0, 2.0]
    assert select_modality(x, "rgbt") is x
    with pytest.raises(ValueError, match="modality 'ir' must be one of rgb, thermal, rgbt"):
        select_modality(x, "ir")


def test_palette_labels_are_read_as_ids(root):
    im = Image.fromarray(label(0), "L").convert("P")
    im.putpalette([v for k in range(256) for v in (k * 7 % 256, 0, k)])
    im.save(root / "labels" / "00001D.png")
    assert np.array_equal(read_label(root / "labels" / "00001D.png"), label(0))


# --------------------------------------------------------------------------------------------- bad input


def test_missing_root_says_where_the_files_go_and_where_to_get_them(tmp_path):
    absent = tmp_path / "nowhere"
    msg = one_line_error(source(absent).load, "train")
    assert msg.startswith(f"MFNet root {absent} does not exist; put the dataset there as ")
    for part in (f"{absent}/images/<stem>.png", f"{absent}/labels/<stem>.png", f"{absent}/train.txt", "val.txt",
                 "test.txt", "test_day.txt"):
        assert part in msg
    assert MFNET_URL in msg and msg.endswith("or set root")
    assert MFNET_URL == "https://www.mi.t.u-tokyo.ac.jp/static/projects/mil_multispectral/"


def test_missing_list_file(root):
    (root / "val.txt").unlink()
    msg = one_line_error(source(root).load, "val")
    assert msg.startswith(f"MFNet list file {root / 'val.txt'} does not exist; {root} should hold")
    assert MFNET_URL in msg


def test_day_night_lists_are_optional(tmp_path):
    root = write_root(tmp_path / "m", day_night=False)
    s = source(root)
    assert len(s.load("train")) == 3 and len(s.check("test")) == 2  # the other splits do not need them
    msg = one_line_error(s.load, "test_day")
    assert msg.startswith(f"MFNet list file {root / 'test_day.txt'} does not exist (the test_day split)")
    assert "taken at daytime (MFNet stems end in D for those)" in msg and "or use the test split" in msg
    msg = one_line_error(s.check, "test_night")
    assert f"{root / 'test_night.txt'}" in msg and "nighttime" in msg and "end in N" in msg


def test_list_naming_a_missing_image(root):
    (root / "train.txt").write_text("00001D\n00009N\n")
    msg = one_line_error(source(root).load, "train")
    assert msg == (f"{root / 'train.txt'}: line 2: image '00009N' not found (looked for "
                   f"{root / 'images' / '00009N.png'}); put it there or remove the line")


def test_image_without_its_label(root):
    (root / "labels" / "00002N.png").unlink()
    msg = one_line_error(source(root).load, "train")
    assert msg.startswith(f"image {root / 'images' / '00002N.png'} has no label: "
                          f"{root / 'labels' / '00002N.png'} does not exist")
    assert f"remove '00002N' from {root / 'train.txt'}" in msg


def test_empty_list(root):
    (root / "val.txt").write_text("\n\n")
    assert "lists no images" in one_line_error(source(root).load, "val")


def test_label_of_another_size(root):
    Image.fromarray(np.zeros((H, W - 2), np.uint8)).save(root / "labels" / "00003D.png")
    ds = source(root).load("train")  # existence only: cheap
    expected = (f"label {root / 'labels' / '00003D.png'} is 30x24 px (width x height) but its image "
                f"{root / 'images' / '00003D.png'} is 32x24 px (width x height)")
    for fn, arg in ((source(root).check, "train"), (ds.__getitem__, 2), (ds.target, 2)):
        assert one_line_error(fn, arg).startswith(expected)
    ds[0]  # the other items still read


def test_image_with_the_wrong_number_of_channels(root):
    Image.fromarray(rgbt(1)[..., :3], "RGB").save(root / "images" / "00002N.png")
    expected = (f"{root / 'images' / '00002N.png'} has 3 channel(s); an MFNet image is a 4-channel PNG (R, G, B "
                f"and thermal as the fourth)")
    ds = source(root).load("train")
    for fn, arg in ((source(root).check, "train"), (ds.__getitem__, 1), (ds.target, 1)):
        assert one_line_error(fn, arg).startswith(expected)


def test_label_ids_outside_the_classes(root):
    bad = label(0)
    bad[3, 4], bad[5, 6] = 12, 255
    Image.fromarray(bad).save(root / "labels" / "00001D.png")
    expected = f"label {root / 'labels' / '00001D.png'} holds class id 12 (2 px with ids 12, 255); MFNet ids are 0-8"
    ds = source(root).load("train")
    for fn, arg in ((source(root).check, "train"), (ds.__getitem__, 0), (ds.target, 0)):
        assert one_line_error(fn, arg).startswith(expected)


def test_label_that_is_not_single_channel(root):
    colour = np.repeat(label(2)[..., None], 3, 2) * 20
    Image.fromarray(colour, "RGB").save(root / "labels" / "00003D.png")
    msg = one_line_error(source(root).check, "train")
    assert msg.startswith(f"label {root / 'labels' / '00003D.png'} has 3 channel(s) (mode RGB); an MFNet "
                          f"label is a single-channel 8-bit PNG of class ids 0-8")


def test_unreadable_files(root):
    (root / "labels" / "00001D.png").write_bytes(b"not a png")
    assert one_line_error(source(root).check, "train").startswith(
        f"cannot read label {root / 'labels' / '00001D.png'}")
    (root / "images" / "00002N.png").write_bytes(b"not a png")
    ds = source(root).load("train")
    assert one_line_error(ds.__getitem__, 1).startswith(f"cannot read image {root / 'images' / '00002N.png'}")


def test_the_first_bad_file_in_list_order_is_reported(tmp_path):
    names = [f"{i:05d}D" for i in range(12)]
    root = write_root(tmp_path / "m", names=names)
    for k in (9, 4):
        bad = label(0)
        bad[0, 0] = 9
        Image.fromarray(bad).save(root / "labels" / f"{names[k]}.png")
    assert "00004D.png holds class id 9" in one_line_error(source(root).check, "train")


def test_a_file_changed_after_the_check_is_caught_when_read(root):
    ds = source(root).check("train")
    Image.fromarray(np.full((H, W), 9, np.uint8)).save(root / "labels" / "00002N.png")
    assert "holds class id 9" in one_line_error(ds.__getitem__, 1)


def test_sources_are_registered():
    from domadapt import registry

    from domadapt_segmentation.synthetic import SyntheticDrivingDataset

    registry.refresh()
    assert registry.load("datasets", "mfnet_rgbt") is MFNetDataset
    assert registry.load("datasets", "synthetic_driving") is SyntheticDrivingDataset
