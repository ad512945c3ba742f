"""The synthetic driving scenes: the item contract, determinism, the splits, the classes and the two renderings."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

_PLUGIN = Path(__file__).resolve().parents[1]
for _p in (_PLUGIN, _PLUGIN.parents[1]):  # the plugin, then the repository root (the core)
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from domadapt.config import build  # noqa: E402
from domadapt.errors import RecipeError  # noqa: E402
from domadapt_segmentation import data, synthetic  # noqa: E402
from domadapt_segmentation.synthetic import SyntheticDrivingDataset, render_mask, render_scene  # noqa: E402

SMALL = {"size": [48, 64], "train": 12, "val": 6, "test": 10}


def source(**options) -> SyntheticDrivingDataset:
    return SyntheticDrivingDataset(build(SyntheticDrivingDataset.Config, options))


def test_source_attributes():
    s = SyntheticDrivingDataset()
    assert s.description.startswith("synthetic driving scenes (a stand-in for the MFNet dataset")
    assert "\n" not in s.description
    assert synthetic.CLASS_NAMES is data.CLASS_NAMES and s.class_names == data.CLASS_NAMES and s.num_classes == 9
    assert s.splits == ("train", "val", "test", "test_day", "test_night")
    c = s.config
    assert (c.modality, c.seed, c.size, c.train, c.val, c.test) == ("rgb", 0, [96, 128], 240, 40, 120)
    assert [len(s.load(split)) for split in s.splits] == [240, 40, 120, 60, 60]
    assert "stand-in" in s.load("test_night").description


@pytest.mark.parametrize("modality, channels", [("rgb", 3), ("thermal", 1), ("rgbt", 4)])
def test_items_per_modality(modality, channels):
    ds = source(modality=modality, **SMALL).load("val")
    for i in (0, 1):
        image, mask = ds[i]
        assert image.dtype == torch.float32 and image.shape == (channels, 48, 64)
        assert 0.0 <= image.min() and image.max() <= 1.0 and image.std() > 0.02
        assert mask.dtype == torch.int64 and mask.shape == (48, 64)
        assert 0 <= mask.min() and mask.max() <= 8
        assert torch.equal(ds.target(i), mask)


def test_rgbt_stacks_the_rgb_and_thermal_renderings_of_one_scene():
    rgb, thermal, both = (source(modality=m, **SMALL).load("train") for m in ("rgb", "thermal", "rgbt"))
    for i in (0, 3):
        assert torch.equal(both[i][0][:3], rgb[i][0]) and torch.equal(both[i][0][3:], thermal[i][0])
        assert torch.equal(rgb[i][1], thermal[i][1]) and rgb.name(i) == thermal.name(i)


def test_default_size():
    image, mask = source(modality="rgbt").load("test")[1]
    assert image.shape == (4, 96, 128) and mask.shape == (96, 128)


def test_deterministic_by_seed_and_different_across_splits():
    a, b = source(**SMALL).load("train"), source(**SMALL).load("train")
    for i in (0, 5):
        assert torch.equal(a[i][0], b[i][0]) and torch.equal(a[i][1], b[i][1])
    other = source(seed=1, **SMALL).load("train")
    assert not torch.equal(a[0][0], other[0][0])
    firsts = [source(**SMALL).load(split)[0][0] for split in ("train", "val", "test")]
    assert not torch.equal(firsts[0], firsts[1]) and not torch.equal(firsts[1], firsts[2])
    assert not torch.equal(a[0][0], a[1][0])
    assert np.array_equal(render_mask(0, "train", 4, (48, 64)), render_scene(0, "train", 4, (48, 64)).mask)


def test_test_is_test_day_and_test_night():
    s = source(**SMALL)
    test, day, night = s.load("test"), s.load("test_day"), s.load("test_night")
    assert len(day) == len(night) == 5
    assert sorted([day.name(i) for i in range(5)] + [night.name(i) for i in range(5)]) == \
        sorted(test.name(i) for i in range(10))
    assert all(day.name(i).endswith("D") and not day.is_night(i) for i in range(5))
    assert all(night.name(i).endswith("N") and night.is_night(i) for i in range(5))
    assert day.name(2) == test.name(4) == "test_00004D" and night.name(0) == test.name(1) == "test_00001N"
    assert torch.equal(day[2][0], test[4][0]) and torch.equal(night[1][1], test[3][1])


def test_train_mixes_day_and_night_like_mfnet():
    ds = SyntheticDrivingDataset().load("train")
    share = np.mean([ds.is_night(i) for i in range(len(ds))])
    assert 0.35 < share < 0.6
    assert all(ds.name(i) == f"train_{i:05d}{'N' if ds.is_night(i) else 'D'}" for i in (0, 1, 2))


def test_every_class_appears_in_the_default_train_split():
    ds = SyntheticDrivingDataset().load("train")
    counts = np.zeros(9, np.int64)
    for i in range(len(ds)):
        counts += np.bincount(ds.target(i).flatten().numpy(), minlength=9)
    assert (counts > 0).all()
    freq = counts / counts.sum()
    assert freq[0] > 0.85                      # most pixels unlabeled (road included)
    assert freq[1] == freq[1:].max()           # cars the most common object class


def test_versions_share_the_layouts_and_differ_in_the_lens():
    """v1 is the wide lens every table was measured on; v2 sees the same world through a 40-46 degree lens."""
    v1, v2 = (source(version=v, **SMALL).load("train") for v in ("v1", "v2"))
    assert SyntheticDrivingDataset().config.version == "v1" and "version v2 (a 40-46 degree lens)" in v2.description
    assert "version v1 (a 64-71 degree lens)" in source(**SMALL).load("val").description
    assert v1.fov is None and v2.fov == (40.0, 46.0)
    assert np.array_equal(v1[2][1].numpy(), render_scene(0, "train", 2, (48, 64)).mask)  # v1: the old renderer
    assert not torch.equal(v1[2][0], v2[2][0])
    assert [v1.is_night(i) for i in range(12)] == [v2.is_night(i) for i in range(12)]
    cars = [np.mean([(ds.target(i) == 1).float().mean().item() for i in range(12)]) for ds in (v1, v2)]
    assert cars[1] > 1.3 * cars[0]            # the narrower lens: the same cars over more pixels
    wide = source(version="v2", fov=[64, 71], **SMALL).load("train")
    assert wide.fov == (64.0, 71.0) and wide[0][0].shape == v2[0][0].shape


def test_v3_is_v2_seen_by_a_thermal_sensor_of_fewer_pixels():
    """v3: v2's layouts, lens and RGB; only the thermal image changes, made at half the pixels a side and shown at
    the image's size (smoother: less energy in the finest detail)."""
    v2, v3 = (source(version=v, modality="rgbt", **SMALL).load("train") for v in ("v2", "v3"))
    assert v3.sensor_scale == 0.5 and v2.sensor_scale == 1.0
    assert "a thermal sensor of 0.5 the image's pixels a side" in v3.description
    assert "thermal sensor" not in v2.description
    fine = []
    for i in range(4):
        (x2, m2), (x3, m3) = v2[i], v3[i]
        assert torch.equal(m2, m3) and torch.equal(x2[:3], x3[:3]) and x3.shape == x2.shape
        assert not torch.equal(x2[3], x3[3])
        fine.append([float((x[3, :, 1:] - x[3, :, :-1]).abs().mean()) for x in (x2, x3)])
    assert all(b < 0.8 * a for a, b in fine), fine
    quarter = source(version="v3", sensor_scale=0.25, modality="thermal", **SMALL).load("train")
    assert quarter.sensor_scale == 0.25 and quarter[0][0].shape == (1, 48, 64)


def _contrast(image: torch.Tensor, mask: torch.Tensor, cls: int) -> float | None:
    """A class's mean thermal intensity above the unlabeled pixels', in units of the unlabeled pixels' spread."""
    t = image[-1]
    if (mask == cls).sum() < 4:
        return None
    back = t[mask == 0]
    return float((t[mask == cls].mean() - back.mean()) / back.std())


def test_v4_is_v3_with_a_harder_thermal_world():
    """v4: v2's layouts and RGB, v3's sensor; its thermal objects stand out less (crossover, haze) among more
    unlabeled structure (clutter) and more noise; each option narrows or widens what a scene draws."""
    v3, v4 = (source(version=v, modality="rgbt", **SMALL).load("train") for v in ("v3", "v4"))
    assert v3.world is None and v4.world == synthetic.V4_WORLD and v4.sensor_scale == 0.5
    assert "crossover 0.35-1, clutter 4-12, haze 40-200 m, sensor noise 0.02-0.045" in v4.description
    contrast = {"v3": [], "v4": []}
    for i in range(12):
        (x3, m3), (x4, m4) = v3[i], v4[i]
        assert torch.equal(m3, m4) and torch.equal(x3[:3], x4[:3]) and not torch.equal(x3[3], x4[3])
        for c in (1, 2):
            pair = _contrast(x3, m3, c), _contrast(x4, m4, c)
            if None not in pair:
                contrast["v3"].append(pair[0])
                contrast["v4"].append(pair[1])
    assert len(contrast["v3"]) >= 8 and np.mean(contrast["v4"]) < 0.8 * np.mean(contrast["v3"]), contrast
    assert torch.equal(v4[3][0], source(version="v4", modality="rgbt", **SMALL).load("train")[3][0])
    # No crossover, clutter or haze and v3's noise: the objects stand out as much as in v3.
    plain = source(version="v4", modality="rgbt", crossover=[1, 1], clutter=[0, 0], haze=[1e6, 1e6],
                   sensor_noise=[0.015, 0.015], **SMALL).load("train")
    assert plain.world == synthetic.ThermalWorld((1.0, 1.0), (0, 0), (1e6, 1e6), (0.015, 0.015))
    near = [abs(_contrast(plain[i][0], plain[i][1], 1) - _contrast(v3[i][0], v3[i][1], 1))
            for i in range(12) if _contrast(v3[i][0], v3[i][1], 1) is not None]
    assert np.mean(near) < 0.25 * np.mean(contrast["v3"]), near
    # Clutter: warm and cool patches in the scene's temperatures, on unlabeled pixels only.
    from domadapt_segmentation.driving_scene import _Layout
    from domadapt_segmentation.driving_thermal import _clutter
    touched = 0
    for i in range(6):
        L = _Layout(np.random.default_rng([0, 1, i, 0]), (96, 128), False, (40.0, 46.0))
        T = np.zeros((96, 128), np.float32)
        _clutter(L, T, synthetic.ThermalWorld(clutter=(8, 8)), np.random.default_rng(i))
        assert not T[L.mask() != 0].any()
        touched += int((np.abs(T) > 0.5).sum())
    assert touched > 6 * 20, touched


def test_the_frozen_versions_parameters():
    """v4 was calibrated and then frozen before a learner ran on it (docs/segmentation_data.md): its defaults, and
    the v2 lens and v3 sensor it builds on, stay as calibrated. A change belongs in a new version."""
    assert synthetic.V2_FOV == (40.0, 46.0) and synthetic.V3_SENSOR_SCALE == 0.5
    assert synthetic.V4_WORLD == synthetic.ThermalWorld(contrast=(0.35, 1.0), clutter=(4, 12), haze=(40.0, 200.0),
                                                        noise=(0.02, 0.045))
    config = SyntheticDrivingDataset.Config(version="v4")
    assert config.lens() == (40.0, 46.0) and config.sensor() == 0.5 and config.world() == synthetic.V4_WORLD


def test_night_is_darker_in_rgb():
    s = source(modality="rgb")
    day, night = s.load("test_day"), s.load("test_night")
    d = np.mean([day[i][0].mean().item() for i in range(6)])
    n = np.mean([night[i][0].mean().item() for i in range(6)])
    assert n < 0.7 * d


def test_thermal_people_and_cars_are_warmer_than_the_background():
    ds = source(modality="thermal").load("test")
    warmer = {1: [], 2: []}
    for i in range(16):
        image, mask = ds[i]
        t, m = image[0], mask
        background = t[m == 0].mean()
        for c in warmer:
            if (m == c).sum() >= 4:
                warmer[c].append((t[m == c].mean() - background).item())
    for c, diffs in warmer.items():
        assert len(diffs) >= 4 and np.mean(diffs) > 0.03, (data.CLASS_NAMES[c], diffs)


def test_the_renderings_differ_in_their_intensities():
    """By day the bright sky is the coldest thing: RGB brightness and thermal are anti-correlated."""
    day = source(modality="rgbt").load("test_day")
    corr = []
    for i in range(4):
        image = day[i][0]
        corr.append(np.corrcoef(image[:3].mean(0).flatten().numpy(), image[3].flatten().numpy())[0, 1])
    assert np.mean(corr) < 0.0


@pytest.mark.parametrize("options, key", [
    ({"size": [16, 128]}, "size"), ({"size": [96]}, "size"), ({"train": 0}, "train"), ({"test": 1}, "test"),
    ({"val": -3}, "val"), ({"seed": -1}, "seed"), ({"modality": "infrared"}, "modality"), ({"count": 3}, "count"),
    ({"version": "v5"}, "version"), ({"fov": [50, 40]}, "fov"), ({"fov": [40]}, "fov"),
    ({"version": "v3", "clutter": [2, 4]}, "clutter"), ({"version": "v4", "clutter": [2.5, 4]}, "clutter"),
    ({"version": "v4", "crossover": [0.5, 1.5]}, "crossover"), ({"version": "v4", "haze": [50]}, "haze"),
    ({"version": "v4", "sensor_noise": [0.05, 0.01]}, "sensor_noise"), ({"version": "v4", "haze": 40}, "haze"),
    ({"version": "v1", "fov": [40, 46]}, "fov"), ({"version": "v2", "sensor_scale": 0.5}, "sensor_scale"),
    ({"version": "v3", "sensor_scale": 0.05}, "sensor_scale"), ({"version": "v3", "sensor_scale": 1.5}, "sensor_scale"),
])
def test_bad_options_name_the_option(options, key):
    with pytest.raises(RecipeError, match=key):
        build(SyntheticDrivingDataset.Config, options)


def test_bad_options_built_directly_are_value_errors():
    bad = SyntheticDrivingDataset.Config(size=[20, 64])
    with pytest.raises(ValueError, match=r"size \[20, 64\] must be \[height, width\], each at least 32"):
        bad.check()
    with pytest.raises(ValueError, match="size"):
        SyntheticDrivingDataset(bad).load("train")
    with pytest.raises(ValueError, match="modality 'x' must be one of rgb, thermal, rgbt"):
        SyntheticDrivingDataset(SyntheticDrivingDataset.Config(modality="x")).check("train")


def test_unknown_split_and_check():
    s = source(**SMALL)
    with pytest.raises(ValueError, match="unknown split 'night' for the synthetic_driving source"):
        s.load("night")
    assert len(s.check("test_night")) == 5
    with pytest.raises(IndexError):
        s.load("val")[6]
