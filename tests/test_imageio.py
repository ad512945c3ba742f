"""Reading images by their mode (8-bit, 16-bit with a DepthNorm rule, alpha, palette, 1-bit) and image sizes that
are not square: the recipe's sizes, the training crops, the GAN size check, and a tiny non-square MDI run."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
import yaml
from PIL import Image

from domadapt.api import prepare_run_dir
from domadapt.config import build
from domadapt.data.base import TensorImages
from domadapt.data.image_folder import ImageFolderDataset
from domadapt.data.imageio import DepthNorm, image_header, read_image
from domadapt.data.transforms import augment
from domadapt.data.unaligned import UnalignedPairs
from domadapt.errors import DataError, RecipeError
from domadapt.methods.base import check_gan_image_size
from domadapt.recipe import apply_overrides, dump_recipe, parse_recipe
from domadapt.testing import tiny_recipe_data
from domadapt.train.trainer import Trainer, load_method


def save(tmp_path, name, array_or_image, mode=None):
    path = tmp_path / name
    im = array_or_image if isinstance(array_or_image, Image.Image) else Image.fromarray(array_or_image, mode)
    im.save(path)
    return path


# --------------------------------------------------------------------------------------------- 8-bit


def test_a_dark_8bit_image_is_divided_by_255(tmp_path):
    dark = np.zeros((5, 7), np.uint8)
    dark[2, 3] = 1
    x = read_image(save(tmp_path, "dark.png", dark))
    assert x.shape == (1, 5, 7) and x.dtype == torch.float32
    assert x.max().item() == np.float32(1) / np.float32(255)  # 1/255, not stretched to 1.0
    assert x.sum().item() == pytest.approx(1 / 255)
    zero = read_image(save(tmp_path, "zero.png", np.zeros((5, 7), np.uint8)))
    assert zero.abs().max().item() == 0.0
    full = read_image(save(tmp_path, "full.png", np.full((5, 7), 255, np.uint8)))
    assert full.min().item() == 1.0


def test_rgb_rgba_and_grey_alpha(tmp_path):
    rgba = np.zeros((3, 4, 4), np.uint8)
    rgba[..., 0], rgba[..., 1], rgba[..., 2], rgba[..., 3] = 255, 51, 0, 102
    path = save(tmp_path, "rgba.png", rgba)
    assert Image.open(path).mode == "RGBA"
    dropped = read_image(path)
    assert dropped.shape == (3, 3, 4)
    assert dropped[:, 0, 0].tolist() == pytest.approx([1.0, 0.2, 0.0])  # the colour as stored, not blended
    kept = read_image(path, keep_alpha=True)
    assert kept.shape == (4, 3, 4)
    assert kept[:, 0, 0].tolist() == pytest.approx([1.0, 0.2, 0.0, 0.4])
    la = np.stack([np.full((3, 4), 204, np.uint8), np.full((3, 4), 51, np.uint8)], -1)
    la_path = save(tmp_path, "la.png", Image.fromarray(la, "LA"))
    assert read_image(la_path).shape == (1, 3, 4)
    assert read_image(la_path, keep_alpha=True)[:, 0, 0].tolist() == pytest.approx([0.8, 0.2])


def test_palette_and_1bit_images(tmp_path):
    pal = Image.new("P", (5, 3))
    pal.putpalette([10, 20, 30, 255, 102, 51] + [0] * (256 * 3 - 6))
    pal.putpixel((4, 1), 1)
    x = read_image(save(tmp_path, "pal.png", pal))
    assert x.shape == (3, 3, 5)  # expanded to RGB through the palette, not the indices
    assert x[:, 0, 0].tolist() == pytest.approx([10 / 255, 20 / 255, 30 / 255])
    assert x[:, 1, 4].tolist() == pytest.approx([1.0, 0.4, 0.2])
    bits = np.zeros((4, 6), bool)
    bits[1, 2] = True
    one = Image.fromarray(bits)
    assert one.mode == "1"
    y = read_image(save(tmp_path, "one.png", one))
    assert y.shape == (1, 4, 6) and y[0, 1, 2].item() == 1.0 and y.sum().item() == 1.0


# --------------------------------------------------------------------------------------------- 16-bit

# Radiometric counts of a thermal core, as a 16-bit PNG: (2, 3).
COUNTS = np.array([[0, 7000, 7500], [8000, 9000, 65535]], np.uint16)


@pytest.fixture
def thermal(tmp_path):
    path = save(tmp_path, "thermal.png", COUNTS)
    assert Image.open(path).mode == "I;16"
    return path


def test_16bit_keeps_its_depth_with_the_default_full_range(thermal):
    x = read_image(thermal)
    assert x.shape == (1, 2, 3)
    np.testing.assert_allclose(x[0].numpy(), COUNTS / 65535.0, rtol=0, atol=1e-7)
    # Full depth: 7000 and 7500 counts stay apart (an 8-bit conversion would clip both to 1.0 or to one level).
    assert x[0, 0, 1].item() == pytest.approx(7000 / 65535) and x[0, 0, 2] > x[0, 0, 1]


def test_16bit_fixed_range_is_clipped(thermal):
    x = read_image(thermal, DepthNorm("fixed", low=7000, high=9000))
    assert x[0].tolist() == [[0.0, 0.0, 0.25], [0.5, 1.0, 1.0]]


def test_16bit_minmax_is_per_image(tmp_path, thermal):
    x = read_image(thermal, DepthNorm("minmax"))
    np.testing.assert_allclose(x[0].numpy(), COUNTS / 65535.0, atol=1e-7)  # this image's range is 0..65535
    narrow = save(tmp_path, "narrow.png", np.array([[7000, 7500], [8000, 9000]], np.uint16))
    assert read_image(narrow, DepthNorm("minmax"))[0].tolist() == [[0.0, 0.25], [0.5, 1.0]]
    flat = save(tmp_path, "flat.png", np.full((2, 2), 8000, np.uint16))
    assert read_image(flat, DepthNorm("minmax"))[0].tolist() == [[0.0, 0.0], [0.0, 0.0]]  # no division by zero


def test_16bit_percentile_range(tmp_path):
    # 0, 100, ..., 10000: the 1st percentile is 100 and the 99th 9900 (linear interpolation over 101 values).
    values = (np.arange(101) * 100).astype(np.uint16).reshape(1, 101)
    path = save(tmp_path, "ramp.png", values)
    x = read_image(path, DepthNorm("percentile"))[0, 0].numpy()
    np.testing.assert_allclose(x, np.clip((values[0] - 100.0) / 9800.0, 0, 1), atol=1e-6)
    assert x[0] == 0.0 and x[1] == 0.0 and x[-1] == 1.0 and x[50] == pytest.approx(4900 / 9800)
    y = read_image(path, DepthNorm("percentile", percentiles=[10.0, 90.0]))[0, 0].numpy()
    np.testing.assert_allclose(y, np.clip((values[0] - 1000.0) / 8000.0, 0, 1), atol=1e-6)


def test_image_folder_reads_with_the_recipes_depth_rule(tmp_path):
    (tmp_path / "train").mkdir()
    save(tmp_path / "train", "a.png", COUNTS)
    recipe = parse_recipe(apply_overrides(tiny_recipe_data(), [
        f"data.source={{name: image_folder, root: '{tmp_path}', depth: {{rule: fixed, low: 7000, high: 9000}}}}"]))
    assert recipe.source.config.depth == DepthNorm("fixed", 7000.0, 9000.0)
    image, label = recipe.source.cls(recipe.source.config).load("train")[0]
    assert label == -1 and image[0].tolist() == [[0.0, 0.0, 0.25], [0.5, 1.0, 1.0]]
    default = ImageFolderDataset(ImageFolderDataset.Config(root=str(tmp_path))).load("train")[0][0]
    assert default[0, 1, 0].item() == pytest.approx(8000 / 65535)


@pytest.mark.parametrize("depth, message", [
    ({"low": 9000, "high": 7000}, "high 7000.0 must be greater than low 9000.0"),
    ({"low": 5, "high": 5}, "must be greater than low"),
    ({"rule": "percentile", "percentiles": [99, 1]}, "percentiles"),
    ({"rule": "percentile", "percentiles": [1, 50, 99]}, "percentiles"),
    ({"rule": "percentile", "percentiles": [1, 101]}, "percentiles"),
])
def test_a_bad_depth_rule_is_a_recipe_error_with_its_key_path(tmp_path, depth, message):
    with pytest.raises(RecipeError, match=message) as info:
        build(DepthNorm, depth, "data.source.depth", "r.yaml")
    assert info.value.key_path == "data.source.depth" and str(info.value).startswith("r.yaml: data.source.depth: ")
    data = tiny_recipe_data()
    data["data"]["source"] = {"name": "image_folder", "root": str(tmp_path), "depth": depth}
    with pytest.raises(RecipeError, match=message) as info:
        parse_recipe(data)
    assert info.value.key_path == "data.source.depth"


def test_an_unknown_depth_rule_names_the_choices():
    with pytest.raises(RecipeError, match="'gamma'.*'fixed', 'minmax', 'percentile'") as info:
        build(DepthNorm, {"rule": "gamma"}, "data.source.depth")
    assert info.value.key_path == "data.source.depth.rule"


# --------------------------------------------------------------------------------------------- errors, headers


def test_an_unreadable_file_is_a_data_error_naming_it(tmp_path):
    bad = tmp_path / "frame_0007.png"
    bad.write_bytes(b"not a png at all")
    with pytest.raises(DataError, match="frame_0007.png"):
        read_image(bad)
    with pytest.raises(DataError, match="frame_0007.png"):
        image_header(bad)
    with pytest.raises(DataError, match="missing.png"):
        read_image(tmp_path / "missing.png")
    with pytest.raises(DataError, match="missing.png"):
        image_header(tmp_path / "missing.png")


def test_image_header_reports_size_channels_and_bits(tmp_path, thermal):
    h = image_header(thermal)
    assert (h.height, h.width, h.channels, h.bits) == (2, 3, 1, 16)
    cases = {
        "grey.png": (Image.new("L", (14, 10)), False, (10, 14, 1, 8)),
        "rgb.png": (Image.new("RGB", (14, 10)), False, (10, 14, 3, 8)),
        "rgba.png": (Image.new("RGBA", (14, 10)), False, (10, 14, 3, 8)),
        "rgba_kept.png": (Image.new("RGBA", (14, 10)), True, (10, 14, 4, 8)),
        "la_kept.png": (Image.new("LA", (14, 10)), True, (10, 14, 2, 8)),
        "one.png": (Image.new("1", (14, 10)), False, (10, 14, 1, 1)),
        "pal.png": (Image.new("P", (14, 10)), False, (10, 14, 3, 8)),
        "float.tif": (Image.new("F", (14, 10)), False, (10, 14, 1, 32)),
    }
    for name, (im, keep_alpha, expected) in cases.items():
        path = save(tmp_path, name, im)
        h = image_header(path, keep_alpha=keep_alpha)
        assert (h.height, h.width, h.channels, h.bits) == expected, name
        if name != "float.tif":  # the header's channels are what read_image gives
            assert read_image(path, keep_alpha=keep_alpha).shape == (h.channels, h.height, h.width), name


def test_image_header_does_not_decode_the_pixels(tmp_path, thermal):
    # A file cut short inside its pixel data: the header is whole, the pixels are not.
    raw = thermal.read_bytes()
    cut = tmp_path / "cut.png"
    cut.write_bytes(raw[: raw.index(b"IDAT") + 6])
    h = image_header(cut)
    assert (h.height, h.width, h.channels, h.bits) == (2, 3, 1, 16)
    with pytest.raises(DataError, match="cut.png"):
        read_image(cut)


def test_image_header_agrees_with_read_image_on_a_transparent_palette(tmp_path):
    pal = Image.new("P", (5, 3))
    pal.putpalette([10, 20, 30] * 256)
    pal.info["transparency"] = 0
    path = save(tmp_path, "pal_t.png", pal)
    assert image_header(path, keep_alpha=True).channels == read_image(path, keep_alpha=True).shape[0]


# --------------------------------------------------------------------------------------------- non-square sizes


def data_with(**data_keys):
    data = tiny_recipe_data()
    data["data"].update(data_keys)
    return data


def test_the_recipe_takes_an_int_or_height_width():
    r = parse_recipe(data_with(image_size=[16, 24], load_size=[18, 26]))
    assert r.data.image_size == [16, 24] and r.data.load_size == [18, 26] and r.data.hw == (16, 24)
    again = parse_recipe(yaml.safe_load(dump_recipe(r)))  # the saved recipe reads back the same
    assert again.data.image_size == [16, 24] and again.data.load_size == [18, 26]
    assert parse_recipe(tiny_recipe_data()).data.hw == (16, 16)
    # [s, s] is the square s: one spelling in the saved recipe.
    square = parse_recipe(data_with(image_size=[16, 16], load_size=[20, 20]))
    assert square.data.image_size == 16 and square.data.load_size == 20
    assert yaml.safe_load(dump_recipe(square))["data"]["image_size"] == 16
    mixed = parse_recipe(data_with(image_size=16, load_size=[18, 26]))
    assert mixed.data.load_size == [18, 26]


@pytest.mark.parametrize("keys, path, needle", [
    ({"image_size": [16, 24], "load_size": [18, 22]}, "data", "load_size [18, 22] is smaller than image_size"),
    ({"image_size": [16, 24], "load_size": 20}, "data", "load_size 20 is smaller than image_size [16, 24]"),
    ({"image_size": [16, 24], "load_size": [14, 30]}, "data", "smaller"),
    ({"image_size": [16]}, "data", "image_size [16] must be one int or [height, width]"),
    ({"image_size": [16, 24, 32]}, "data", "image_size [16, 24, 32] must be one int or [height, width]"),
    ({"image_size": [4, 24]}, "data", "each at least 8"),
    ({"image_size": [16, 24], "load_size": [18]}, "data", "load_size [18] must be one int"),
    ({"image_size": [16.5, 24]}, "data.image_size", "16.5"),
    ({"image_size": "16x24"}, "data.image_size", "16x24"),
    ({"image_size": 4}, "data.image_size", "at least 8"),
])
def test_bad_sizes_are_refused_with_the_key_path(keys, path, needle):
    with pytest.raises(RecipeError) as info:
        parse_recipe(data_with(**keys))
    # The key path, then the message naming the key and its value ("data: image_size [16] must be ...").
    error = info.value
    assert error.key_path.startswith(path) and str(error).startswith(f"{error.key_path}: "), str(error)
    assert needle in str(info.value)


def test_gan_size_check_holds_for_height_and_width():
    check_gan_image_size((16, 24), 2)
    check_gan_image_size([24, 16], 2)
    for size in [(16, 22), (22, 16), [16, 18]]:
        with pytest.raises(ValueError, match="not a multiple of 4"):
            check_gan_image_size(size, 2)
    # A 2-layer PatchGAN needs at least 3 * 2**2 = 12 on each side.
    with pytest.raises(ValueError, match="at least 12"):
        check_gan_image_size((16, 8), 2)
    with pytest.raises(ValueError, match="at least 12"):
        check_gan_image_size((8, 16), 2)
    for method in ({"name": "mdi", "ngf": 4, "nef": 4, "ndf": 4, "n_blocks": 1, "n_layers_d": 2},
                   {"name": "cyclegan", "ngf": 4, "ndf": 4, "n_blocks": 1, "n_layers_d": 2}):
        data = data_with(image_size=[16, 22], load_size=None)
        data["method"] = method
        data["losses"] = {"cycle": {"weight": 10.0}}
        with pytest.raises(RecipeError, match="not a multiple of 4") as info:
            parse_recipe(data)
        assert info.value.key_path == "data.image_size"


def _augment_before_non_square(x, load_size, image_size, flip, generator, interpolation="bilinear"):
    """``augment`` as it was before non-square sizes (commit 11a8334), the reference for square recipes."""
    x = F.interpolate(x[None], size=(load_size, load_size), mode=interpolation, align_corners=False,
                      antialias=True)[0]
    if load_size > image_size:
        top = int(torch.randint(0, load_size - image_size + 1, (), generator=generator))
        left = int(torch.randint(0, load_size - image_size + 1, (), generator=generator))
        x = x[:, top:top + image_size, left:left + image_size]
    if flip and torch.rand((), generator=generator).item() < 0.5:
        x = x.flip(-1)
    return x


def test_square_crops_are_the_crops_of_before():
    x = torch.rand(1, 20, 20, generator=torch.Generator().manual_seed(1))
    flips = 0
    for seed in range(24):
        g_new, g_old = torch.Generator().manual_seed(seed), torch.Generator().manual_seed(seed)
        new = augment(x, 18, 16, True, g_new)
        old = _augment_before_non_square(x, 18, 16, True, g_old)
        assert torch.equal(new, old), seed
        # The same number of draws: the next image of the pair sees the same generator state.
        assert torch.rand((), generator=g_new).item() == torch.rand((), generator=g_old).item(), seed
        flips += int(not torch.equal(new, _augment_before_non_square(x, 18, 16, False,
                                                                      torch.Generator().manual_seed(seed))))
    assert 0 < flips < 24  # both branches were taken


def _find_crop(big: torch.Tensor, crop: torch.Tensor) -> tuple[int, int]:
    """Where ``crop`` lies in ``big`` (C, H, W), by exhaustive search."""
    (_, h, w), (_, H, W) = crop.shape, big.shape
    found = [(t, l) for t in range(H - h + 1) for l in range(W - w + 1) if torch.equal(big[:, t:t + h, l:l + w], crop)]
    assert len(found) == 1
    return found[0]


def test_non_square_crops_cover_the_height_and_the_width_ranges():
    x = torch.rand(1, 10, 14, generator=torch.Generator().manual_seed(2))
    resized = F.interpolate(x[None], size=(18, 30), mode="bilinear", align_corners=False, antialias=True)[0]
    tops, lefts = set(), set()
    for seed in range(40):
        crop = augment(x, (18, 30), (16, 24), False, torch.Generator().manual_seed(seed))
        assert crop.shape == (1, 16, 24)
        top, left = _find_crop(resized, crop)
        tops.add(top)
        lefts.add(left)
        # The offsets are the generator's draws: the top in [0, 2], then the left in [0, 6].
        g = torch.Generator().manual_seed(seed)
        assert (top, left) == (int(torch.randint(0, 3, (), generator=g)), int(torch.randint(0, 7, (), generator=g)))
    assert tops == {0, 1, 2} and max(lefts) > 2 and lefts <= set(range(7))
    # A load size equal to the crop on one side crops only along the other.
    crop = augment(x, (16, 30), (16, 24), False, torch.Generator().manual_seed(3))
    assert crop.shape == (1, 16, 24)


def test_unaligned_pairs_give_non_square_crops():
    a = TensorImages(torch.rand(3, 1, 10, 14), torch.zeros(3, dtype=torch.long))
    b = TensorImages(torch.rand(5, 1, 12, 12), torch.zeros(5, dtype=torch.long))
    pairs = UnalignedPairs(a, b, [16, 24], [18, 30], True, 3, seed=0)
    assert len(pairs) == 5
    for x_a, x_b, _ in (pairs[i] for i in range(len(pairs))):
        assert x_a.shape == x_b.shape == (3, 16, 24)
        assert x_a.min() >= -1 and x_a.max() <= 1
    no_load = UnalignedPairs(a, b, (16, 24), None, False, 1, seed=0)[0][0]
    assert no_load.shape == (1, 16, 24)  # resized straight to the size, no crop
    # [s, s] normalised to s by the recipe gives the very pairs of the int spelling.
    r_list = parse_recipe(data_with(image_size=[16, 16], load_size=[18, 18]))
    r_int = parse_recipe(tiny_recipe_data())
    p_list = UnalignedPairs(a, b, r_list.data.image_size, r_list.data.load_size, True, 1, seed=0)
    p_int = UnalignedPairs(a, b, r_int.data.image_size, r_int.data.load_size, True, 1, seed=0)
    assert all(torch.equal(p_list[i][0], p_int[i][0]) and torch.equal(p_list[i][1], p_int[i][1]) for i in range(5))


def test_a_tiny_mdi_trains_on_non_square_crops_and_encodes_at_any_size(tmp_path):
    data = data_with(image_size=[16, 24], load_size=[18, 26])
    data["train"].update(epochs=1, decay_epochs=0, steps_per_epoch=1, checkpoint_every=1, sample_every=1)
    recipe = parse_recipe(data)
    run = prepare_run_dir(tmp_path / "run", recipe)
    method = Trainer(recipe, run, show_progress=False).fit()
    (record,) = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert record["step"] == 1
    assert all(np.isfinite(v) for k, v in record.items() if isinstance(v, float))
    c = method.encoded_channels()
    x = torch.rand(2, 1, 16, 24) * 2 - 1
    with torch.no_grad():
        y = method.encode(x, "A")
        assert y.shape == (2, c, 16, 24)
        # M is fully convolutional: another size, not even a multiple of 4, comes back at its size.
        assert method.encode(torch.rand(2, 1, 13, 17) * 2 - 1, "B").shape == (2, c, 13, 17)
        assert method.G_IA(y).shape == (2, 1, 16, 24)
        # The checkpoint of a non-square run loads and encodes the same.
        reloaded = load_method(recipe, run, "cpu")
        assert torch.allclose(reloaded.encode(x, "A"), y, atol=1e-6)
