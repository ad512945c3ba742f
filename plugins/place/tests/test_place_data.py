"""The place recognition datasets: VPR names, CSV poses, KAIST passes, and every bad-input message."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

_PLUGIN = Path(__file__).resolve().parents[1]
for _p in (_PLUGIN, _PLUGIN.parents[1]):  # the plugin, then the repository root (the core)
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from domadapt.config import build  # noqa: E402
from domadapt.data.imageio import DepthNorm  # noqa: E402
from domadapt.errors import DataError  # noqa: E402
from domadapt_place.data import (CSVPosesDataset, KAISTDataset, VPRFolderDataset, check_pass_headers,  # noqa: E402
                                 parse_vpr_name)
from domadapt_place.examples import write_csv_pass as csv_pass  # noqa: E402
from domadapt_place.examples import write_png as png  # noqa: E402
from domadapt_place.examples import write_vpr_pass as vpr  # noqa: E402


def source(root, **options):
    return VPRFolderDataset(build(VPRFolderDataset.Config, {"root": str(root), **options}))


# -------------------------------------------------------------------------------------------- VPR names


@pytest.mark.parametrize("name, expected", [
    ("@0585358.98@4477339.78@17@T@037.74731@-122.40611@000037@00@@@@@@pitch1_yaw1@.jpg", (585358.98, 4477339.78)),
    ("000/@0585001.51@4477001.00@.jpg", (585001.51, 4477001.0)),
    ("00012@3.50@-1.25@.png", (3.5, -1.25)),
    ("photo.jpg", None),
    ("x@1@2.jpg", None),        # no field after the northing
    ("@abc@1@.jpg", None),
    ("@nan@1@.jpg", None),
])
def test_parse_vpr_name(name, expected):
    assert parse_vpr_name(name) == expected


def test_vpr_pass_positions_frames_names_and_images(tmp_path):
    names = ["@585003.00@4477001.50@x@.png", "@585001.25@4477000.00@x@.png", "sub/@585002.00@4477002.00@@.png"]
    vpr(tmp_path, names, size=(16, 12), value=51)
    ds = source(tmp_path).load("test")
    assert len(ds) == 3
    # Name order (the layout stores no capture order); names are relative to the pass folder.
    assert ds.names == sorted(names)
    assert ds.target(0) == {"position": [585001.25, 4477000.0], "frame": 0, "name": "@585001.25@4477000.00@x@.png"}
    assert ds.target(2)["name"] == "sub/@585002.00@4477002.00@@.png"
    assert ds.target(2)["frame"] == 2
    np.testing.assert_allclose(ds.positions, [[585001.25, 4477000.0], [585003.0, 4477001.5], [585002.0, 4477002.0]])
    image, target = ds[1]
    assert image.dtype == torch.float32 and image.shape == (3, 12, 16)
    assert torch.allclose(image, torch.full_like(image, 51 / 255))
    assert target == ds.target(1)
    assert (ds.header.width, ds.header.height, ds.header.channels, ds.header.bits) == (16, 12, 3, 8)


def test_vpr_16bit_queries_read_by_the_depth_rule(tmp_path):
    vpr(tmp_path, ["@1.0@2.0@.png", "@3.0@4.0@.png"], pass_name="queries", mode="I;16", value=8000)
    ds = source(tmp_path, pass_name="queries", depth={"rule": "fixed", "low": 7000, "high": 9000}).load("test")
    image, target = ds[0]
    assert image.shape == (1, 12, 16)
    assert torch.allclose(image, torch.full_like(image, 0.5))
    assert target["position"] == [1.0, 2.0]
    assert ds.header.bits == 16


def test_vpr_split_dirs_and_root_itself(tmp_path):
    vpr(tmp_path, ["@1@2@.png"], split_dir="train")
    vpr(tmp_path, ["@5@6@.png"], split_dir="val")
    assert source(tmp_path).load("train").target(0)["position"] == [1.0, 2.0]
    assert source(tmp_path, test_dir="val").load("test").target(0)["position"] == [5.0, 6.0]
    vpr(tmp_path / "flat", ["@7@8@.png"], split_dir=None)
    both = source(tmp_path / "flat", train_dir=None, test_dir=None)
    assert both.load("train").target(0)["position"] == both.load("test").target(0)["position"] == [7.0, 8.0]


def test_vpr_missing_folder(tmp_path):
    with pytest.raises(DataError) as err:
        source(tmp_path, pass_name="queries").load("test")
    msg = str(err.value)
    assert f"VPR pass folder {tmp_path / 'test' / 'queries'} does not exist" in msg
    assert "put the queries images of the test split under" in msg and "set root / test_dir" in msg
    assert "\n" not in msg


def test_vpr_empty_folder(tmp_path):
    (tmp_path / "test" / "database").mkdir(parents=True)
    (tmp_path / "test" / "database" / "notes.txt").write_text("no images")
    with pytest.raises(DataError, match=r"no images \(.png, .jpg.*\) under .*database; put the database images"):
        source(tmp_path).load("test")


def test_vpr_name_without_position(tmp_path):
    folder = vpr(tmp_path, ["@1@2@.png", "frame_0003.png", "zz@3@4@.png"])
    with pytest.raises(DataError) as err:
        source(tmp_path).load("test")
    msg = str(err.value)
    assert msg.startswith(f"{folder / 'frame_0003.png'}: no position in the file name 'frame_0003.png'")
    assert "expected <anything>@<east m>@<north m>@<anything>.<ext>" in msg


def test_mixed_sizes_name_the_odd_file_and_the_majority(tmp_path):
    vpr(tmp_path, ["@1@0@.png", "@2@0@.png", "@4@0@.png"], size=(16, 12))
    odd = png(tmp_path / "test" / "database" / "@3@0@.png", size=(20, 10))
    with pytest.raises(DataError) as err:
        source(tmp_path).load("test")
    msg = str(err.value)
    assert msg.startswith(f"{odd} is 20x10 px (width x height), 3 channel(s), 8-bit")
    assert "(3 of 4) are 16x12 px (width x height), 3 channel(s), 8-bit" in msg
    assert "uniform_size: false accepts mixed sizes" in msg
    # Mixed sizes are accepted when asked for; the first file's header is kept.
    assert len(source(tmp_path, uniform_size=False).load("test")) == 4


def test_mixed_channels_and_bit_depths(tmp_path):
    vpr(tmp_path, ["@1@0@.png", "@2@0@.png"], mode="L")
    odd = png(tmp_path / "test" / "database" / "@3@0@.png", mode="RGB")
    for options in ({}, {"uniform_size": False}):
        with pytest.raises(DataError, match=r"@3@0@.png is 16x12 px .*3 channel\(s\), 8-bit, but most files of .* "
                                             r"\(2 of 3\) are 16x12 px .*1 channel\(s\), 8-bit"):
            source(tmp_path, **options).load("test")
    odd.unlink()
    odd = png(tmp_path / "test" / "database" / "@3@0@.png", mode="I;16", value=9000)
    with pytest.raises(DataError, match=r"@3@0@.png is .*1 channel\(s\), 16-bit, but most .* 1 channel\(s\), 8-bit"):
        source(tmp_path).load("test")


def test_channels_option(tmp_path):
    folder = vpr(tmp_path, ["@1@0@.png", "@2@0@.png"], mode="L")
    assert source(tmp_path, channels=1).load("test").header.channels == 1
    with pytest.raises(DataError) as err:
        source(tmp_path, channels=3).load("test")
    assert str(err.value) == (f"{folder / '@1@0@.png'} has 1 channel(s); this source expects channels: 3 "
                              f"(set channels: null to accept any count the whole pass shares)")


def test_check_pass_headers_reads_headers_only(tmp_path, monkeypatch):
    paths = [png(tmp_path / f"{i}.png") for i in range(3)]
    import domadapt_place.data_pass as data_pass

    def no_decode(*a, **k):
        raise AssertionError("a pass check must not decode images")

    monkeypatch.setattr(data_pass, "read_image", no_decode)
    assert check_pass_headers(paths, "here").width == 16


# -------------------------------------------------------------------------------------------- CSV poses


def csv_source(root, **options):
    return CSVPosesDataset(build(CSVPosesDataset.Config, {"root": str(root), **options}))


def test_csv_pass_with_and_without_frames(tmp_path):
    csv_pass(tmp_path, "filename,x,y,lat\nb.png,10.5,-2,37.1\na.png,11.0,-3.25,37.2\n")
    ds = csv_source(tmp_path).load("test")
    assert [ds.target(i) for i in range(2)] == [
        {"position": [10.5, -2.0], "frame": 0, "name": "b.png"},
        {"position": [11.0, -3.25], "frame": 1, "name": "a.png"}]
    (tmp_path / "framed.csv").write_text(" Filename , X , Y , Frame \nb.png,1,2,40\na.png,3,4,41\n")
    ds = csv_source(tmp_path, test_csv="framed.csv").load("test")
    assert ds.frames.tolist() == [40, 41]
    image, target = ds[1]
    assert image.shape == (3, 12, 16) and target == {"position": [3.0, 4.0], "frame": 41, "name": "a.png"}


def test_csv_images_dir_16bit_and_train_csv(tmp_path):
    csv_pass(tmp_path, "filename,x,y\nt0.png,0,0\nt1.png,1,0\n", name="thermal.csv", images=("t0.png", "t1.png"),
             images_dir="img", mode="I;16", value=7500)
    csv_pass(tmp_path, "filename,x,y\nt1.png,5,5\n", name="train.csv", images=(), images_dir="img")
    src = csv_source(tmp_path, test_csv="thermal.csv", images_dir="img",
                     depth={"rule": "fixed", "low": 7000, "high": 8000})
    image, _ = src.load("test")[0]
    assert torch.allclose(image, torch.full_like(image, 0.5))
    # train_csv null: training uses the test pass's images, and says so.
    train = src.load("train")
    assert train.names == ["t0.png", "t1.png"]
    assert "train split: the test pass's images, since train_csv is null" in train.description
    src.config.train_csv = "train.csv"
    train = src.load("train")
    assert train.names == ["t1.png"] and train.target(0)["position"] == [5.0, 5.0]
    assert "since" not in train.description


def test_csv_missing_file(tmp_path):
    csv_path = csv_pass(tmp_path, "filename,x,y\na.png,0,0\nmissing.png,1,1\nb.png,2,2\n")
    with pytest.raises(DataError) as err:
        csv_source(tmp_path).load("test")
    assert str(err.value) == (f"{csv_path}: line 3: image 'missing.png' not found "
                              f"(looked for {tmp_path / 'missing.png'})")


@pytest.mark.parametrize("text, fragment", [
    ("filename,x\na.png,0\n", "has columns filename,x but lacks y; it needs filename, x, y (metres)"),
    ("file,east,north\na.png,0,0\n", "lacks filename, x, y; it needs filename, x, y"),
    ("", "is empty; expected a header filename,x,y (optional frame)"),
    ("filename,x,y\n", "lists no images (only its header); add rows filename,x,y"),
    ("filename,x,y\na.png,abc,0\n", "line 2: x is 'abc'; expected a finite number of metres"),
    ("filename,x,y\na.png,0\n", "line 2: y is missing; expected a finite number of metres"),
    ("filename,x,y\n\na.png,1,inf\n", "line 3: y is 'inf'; expected a finite number of metres"),
    ("filename,x,y,frame\na.png,0,0,1.5\n", "line 2: frame is '1.5'; expected an integer"),
    ("filename,x,y\n,0,0\n", "line 2: image '' not found"),
])
def test_csv_bad_input(tmp_path, text, fragment):
    csv_path = csv_pass(tmp_path, text)
    with pytest.raises(DataError) as err:
        csv_source(tmp_path).load("test")
    assert str(err.value).startswith(f"{csv_path}: " if "line" in fragment else f"poses CSV {csv_path} ")
    assert fragment in str(err.value)


def test_csv_missing_and_mixed(tmp_path):
    with pytest.raises(DataError, match=r"poses CSV .*nope.csv does not exist; write the pass's images there as "
                                        r"rows filename,x,y \(metres\) or set root / train_csv"):
        csv_source(tmp_path, train_csv="nope.csv").load("train")
    csv_pass(tmp_path, "filename,x,y\na.png,0,0\nb.png,1,1\nc.png,2,2\n", images=("a.png", "b.png"))
    png(tmp_path / "c.png", size=(8, 8))
    with pytest.raises(DataError, match=r"c.png is 8x8 px .* but most files of .*poses.csv \(2 of 3\) are 16x12"):
        csv_source(tmp_path).load("test")


# ---------------------------------------------------------------------------------------------------- KAIST


def kaist(root, **options):
    return KAISTDataset(build(KAISTDataset.Config, {"root": str(root), **options}))


def test_kaist_passes_and_count_check(tmp_path):
    csv_pass(tmp_path, "filename,x,y,frame\nrgb/a.png,0,0,0\nrgb/b.png,1,0,1\n", name="rgb_0900.csv",
             images=("rgb/a.png", "rgb/b.png"))
    csv_pass(tmp_path, "filename,x,y\nlwir/a.png,0.5,0\n", name="thermal_0500.csv", images=("lwir/a.png",),
             mode="L")
    with pytest.warns(UserWarning, match=r"rgb_0900.csv lists 2 images; the MDI paper's rgb_9am pass has 1332 "
                                         r"\(count_check: off silences this, error makes it an error\)"):
        ref = kaist(tmp_path).load("test")
    assert ref.names == ["rgb/a.png", "rgb/b.png"] and ref.description.startswith("KAIST rgb_9am (test)")
    with pytest.raises(DataError, match=r"thermal_0500.csv lists 1 images; the MDI paper's thermal_5am pass has "
                                        r"3061"):
        kaist(tmp_path, pass_name="thermal_5am", count_check="error").load("test")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        query = kaist(tmp_path, pass_name="thermal_5am", count_check="off").load("test")
        assert query.target(0) == {"position": [0.5, 0.0], "frame": 0, "name": "lwir/a.png"}
        assert query[0][0].shape == (1, 12, 16)
        # A separate train CSV is not the paper's pass: no count check.
        train = kaist(tmp_path, pass_name="thermal_5am", train_thermal_csv="rgb_0900.csv").load("train")
        assert len(train) == 2
    with pytest.warns(UserWarning, match="thermal_5am pass has 3061"):
        train = kaist(tmp_path, pass_name="thermal_5am").load("train")
    assert "since train_thermal_csv is null" in train.description


def test_kaist_default_depth_and_missing_root(tmp_path):
    assert KAISTDataset.Config().depth == DepthNorm(rule="percentile")
    with pytest.raises(DataError, match=r"poses CSV .*rgb_0900.csv does not exist.* or set root / rgb_csv"):
        kaist(tmp_path / "absent").load("test")


def test_sources_are_registered():
    from domadapt import registry

    registry.refresh()
    for name, cls in (("vpr_folder", VPRFolderDataset), ("csv_poses", CSVPosesDataset),
                      ("kaist_multispectral", KAISTDataset)):
        assert registry.load("datasets", name) is cls
