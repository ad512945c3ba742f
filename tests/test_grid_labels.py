"""Sample grids say what they show: each row labelled in a left margin, each column in a header, the labels again in
a JSON sidecar, and the tiles still exactly the pixels ``to_unit_range`` gives."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from PIL import Image

from domadapt.methods.base import MODEL_RANGE, NONNEGATIVE, UNBOUNDED, VisualRow, input_labels
from domadapt.recipe import parse_recipe
from domadapt.testing import tiny_recipe_data
from domadapt.train.trainer import build_method
from domadapt.train.visuals import save_grid, sidecar_path, to_unit_range

DARK = 128  # a pixel of drawn text is darker than this; the background is white

_METHODS = {
    "passthrough": ({"name": "passthrough"}, 16),
    "mdi": ({"name": "mdi", "ngf": 4, "nef": 4, "ndf": 4, "n_blocks": 1, "invariant_blocks": 2, "n_layers_d": 2}, 16),
    "cyclegan": ({"name": "cyclegan", "ngf": 4, "ndf": 4, "n_blocks": 1, "n_layers_d": 2}, 16),
    "fdn": ({"name": "fdn", "arch": "mnist"}, 28),
}

_EXPECTED = {
    "passthrough": [],
    "mdi": ["invariant A", "invariant B"],
    "cyclegan": ["A→B translated", "B→A translated"],
    "fdn": ["reconstructed A", "reconstructed B", "place A, appearance B", "place B, appearance A"],
}


def _method(name):
    from domadapt import registry

    config, size = _METHODS[name]
    cls = registry.load("methods", name)
    options = {k: v for k, v in config.items() if k != "name"}
    torch.manual_seed(0)
    method = cls(cls.Config(**options) if cls.Config is not None else None, channels=1)
    return method.eval(), size


def _rows(name, domains, batch=3):
    method, size = _method(name)
    x_a, x_b = (torch.rand(batch, 1, size, size) * 2 - 1 for _ in range(2))
    with torch.no_grad():
        return [r.detach().float().cpu() for r in method.visuals(method.context(x_a, x_b, domains))]


def _pixels(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def _tile(grid, layout, i, j) -> np.ndarray:
    y = layout["top"] + i * (layout["tile_height"] + layout["padding"])
    x = layout["left"] + j * (layout["tile_width"] + layout["padding"])
    return grid[y:y + layout["tile_height"], x:x + layout["tile_width"]]


def _expected_tile(images, value_range, j, scale) -> np.ndarray:
    """The 8-bit RGB pixels of image ``j`` as ``to_unit_range`` maps it, each pixel repeated ``scale`` times."""
    unit = to_unit_range(images, value_range)[j]
    unit = unit.expand(3, -1, -1) if unit.shape[0] == 1 else unit
    pixels = (unit * 255 + 0.5).clamp(0, 255).to(torch.uint8).permute(1, 2, 0).numpy().astype(int)
    return pixels.repeat(scale, axis=0).repeat(scale, axis=1)


@pytest.mark.parametrize("domains", [("mnist", "usps"), ("A", "B")])
@pytest.mark.parametrize("name", list(_METHODS))
def test_every_built_in_method_labels_each_row(name, domains):
    rows = _rows(name, domains)
    assert all(isinstance(r, VisualRow) for r in rows)
    labels = [r.label for r in rows]
    if domains == ("A", "B"):
        assert labels[:2] == ["input A", "input B"]
    else:
        assert labels[:2] == ["input A (mnist)", "input B (usps)"]
    assert labels[2:] == _EXPECTED[name]
    assert len(set(labels)) == len(labels)


def test_a_method_built_from_a_recipe_labels_its_inputs_by_the_pair_s_names():
    method = build_method(parse_recipe(tiny_recipe_data()))
    x = torch.rand(2, 1, 16, 16) * 2 - 1
    with torch.no_grad():
        rows = method.visuals(method.context(x, x, ("shapes", "inverted")))
    assert [r.label for r in rows] == ["input A (shapes)", "input B (inverted)", "invariant A", "invariant B"]


def test_visual_row_stays_positional_and_keeps_its_label_when_moved():
    x = torch.rand(2, 1, 4, 4, dtype=torch.float64, requires_grad=True)
    plain = VisualRow(x, MODEL_RANGE)
    assert plain.label == "" and plain.value_range == MODEL_RANGE
    row = VisualRow(x, NONNEGATIVE, "invariant A")
    for moved in (row.detach(), row.float(), row.cpu(), row.to("cpu"), row.to(torch.float32)):
        assert (moved.label, moved.value_range) == ("invariant A", NONNEGATIVE)
    assert row.float().images.dtype == torch.float32 and not row.detach().images.requires_grad
    assert input_labels(("A", "B")) == ("input A", "input B")
    assert input_labels(["svhn", "mnist"]) == ("input A (svhn)", "input B (mnist)")


@pytest.mark.parametrize("name", ["mdi", "cyclegan", "fdn"])
def test_the_labels_are_drawn_and_the_sidecar_repeats_them(tmp_path, name):
    rows = _rows(name, ("mnist", "usps"), batch=3)
    path = save_grid(rows, tmp_path / "samples" / "step_0001500.png")
    assert sorted(p.name for p in path.parent.iterdir()) == ["step_0001500.png", "step_0001500.png.json"]
    captions = json.loads(sidecar_path(path).read_text(encoding="utf-8"))
    assert captions["rows"] == [r.label for r in rows]
    assert captions["columns"] == 3 and captions["title"] == "step 1500"
    layout = captions["layout"]
    grid = _pixels(path)
    step_h, step_w = layout["tile_height"] + layout["padding"], layout["tile_width"] + layout["padding"]
    assert grid.shape[:2] == (layout["top"] + len(rows) * step_h, layout["left"] + 3 * step_w)
    margin = grid[:, :layout["left"] - layout["padding"]]
    header = grid[:layout["top"] - layout["padding"]]
    for i in range(len(rows)):  # each row's label, beside the row
        y = layout["top"] + i * step_h
        assert (margin[y:y + layout["tile_height"]] < DARK).any(), f"no label drawn beside row {i + 1}"
    for j in range(3):  # each column's label, above the column
        x = layout["left"] + j * step_w
        assert (header[:, x:x + layout["tile_width"]] < DARK).any(), f"no label drawn above column {j + 1}"
    assert (header[:, :layout["left"] - layout["padding"]] < DARK).any()  # the title
    # Nothing but tiles and white padding right of the margin and below the header.
    body = grid[layout["top"]:, layout["left"]:]
    assert (body[layout["tile_height"]::step_h] == 255).all() and (body[:, layout["tile_width"]::step_w] == 255).all()


def test_the_tiles_are_the_pixels_to_unit_range_gives_upscaled_by_nearest_neighbour(tmp_path):
    torch.manual_seed(1)
    rows = [VisualRow(torch.rand(4, 1, 16, 16) * 2 - 1, MODEL_RANGE, "input A"),
            VisualRow(torch.rand(4, 3, 16, 16) * 3, NONNEGATIVE, "invariant A"),
            VisualRow(torch.randn(4, 1, 8, 8), UNBOUNDED, "half size")]  # shown at the first row's size
    path = save_grid(rows, tmp_path / "grid.png", max_columns=3, title="")
    captions = json.loads(sidecar_path(path).read_text())
    layout = captions["layout"]
    assert captions["columns"] == 3 and captions["title"] is None
    assert layout["scale"] == 4 and layout["tile_height"] == layout["tile_width"] == 64
    grid = _pixels(path)
    nearest = torch.nn.functional.interpolate(rows[2].images, size=(16, 16), mode="nearest")
    for i, (images, value_range) in enumerate([(r.images, r.value_range) for r in rows[:2]]
                                              + [(nearest, UNBOUNDED)]):
        for j in range(3):
            np.testing.assert_array_equal(_tile(grid, layout, i, j), _expected_tile(images, value_range, j, 4))


@pytest.mark.parametrize("side, scale", [(16, 4), (28, 3), (32, 2), (64, 1), (128, 1)])
def test_tiny_tiles_are_upscaled_to_at_least_64_pixels_high(tmp_path, side, scale):
    x = torch.rand(2, 1, side, side)
    path = save_grid([VisualRow(x, (0.0, 1.0), "input A")], tmp_path / "grid.png")
    layout = json.loads(sidecar_path(path).read_text())["layout"]
    assert layout["scale"] == scale and layout["tile_height"] == side * scale >= 64
    tile = _tile(_pixels(path), layout, 0, 1)
    np.testing.assert_array_equal(tile, _expected_tile(x, (0.0, 1.0), 1, scale))


def test_bare_tensors_and_unlabelled_rows_are_labelled_by_their_place(tmp_path):
    signed = torch.linspace(-0.5, 0.5, 2 * 256).view(2, 1, 16, 16)
    rows = [signed, (signed.abs(), NONNEGATIVE), VisualRow(signed, MODEL_RANGE), VisualRow(signed, MODEL_RANGE, "mine")]
    path = save_grid(rows, tmp_path / "grid.png", title="a title")
    captions = json.loads(sidecar_path(path).read_text())
    assert captions["rows"] == ["row 1", "row 2", "row 3", "mine"]
    assert captions["title"] == "a title" and captions["columns"] == 2
    layout = captions["layout"]
    grid = _pixels(path)
    for i in range(4):
        y = layout["top"] + i * (layout["tile_height"] + layout["padding"])
        assert (grid[y:y + layout["tile_height"], :layout["left"] - layout["padding"]] < DARK).any()
    # The bare tensor is still shown by the range guessed from its values, [-1, 1] here.
    np.testing.assert_array_equal(_tile(grid, layout, 0, 0), _expected_tile(signed, MODEL_RANGE, 0, 4))
    np.testing.assert_array_equal(_tile(grid, layout, 1, 1), _expected_tile(signed.abs(), NONNEGATIVE, 1, 4))


def test_a_grid_is_rewritten_in_place_and_leaves_no_temporary_file(tmp_path):
    folder = tmp_path / "samples"
    for value in (0.0, 1.0):
        save_grid([VisualRow(torch.full((2, 1, 16, 16), value), MODEL_RANGE, "input A")], folder / "step_0000003.png")
    assert sorted(p.name for p in folder.iterdir()) == ["step_0000003.png", "step_0000003.png.json"]
    layout = json.loads(sidecar_path(folder / "step_0000003.png").read_text())["layout"]
    assert (_tile(_pixels(folder / "step_0000003.png"), layout, 0, 0) == 255).all()  # the second write


def test_a_pillow_without_a_scalable_default_font_falls_back_to_the_bitmap_one(tmp_path, monkeypatch):
    from PIL import ImageFont

    from domadapt.train import visuals

    bitmap = getattr(ImageFont, "load_default_imagefont", None)
    if bitmap is None:
        pytest.skip("this Pillow's default font is the bitmap one already")

    def old_load_default(**kwargs):  # as Pillow before 10.1: no size, a bitmap font of ASCII
        if kwargs:
            raise TypeError("load_default() got an unexpected keyword argument 'size'")
        return bitmap()

    monkeypatch.setattr(ImageFont, "load_default", old_load_default)
    visuals._font.cache_clear()
    try:
        rows = [VisualRow(torch.zeros(2, 1, 16, 16), MODEL_RANGE, "A→B translated"), torch.zeros(2, 1, 16, 16)]
        path = save_grid(rows, tmp_path / "grid.png")
        assert isinstance(visuals._font(12), ImageFont.ImageFont)
    finally:
        visuals._font.cache_clear()
    captions = json.loads(sidecar_path(path).read_text(encoding="utf-8"))
    assert captions["rows"] == ["A→B translated", "row 2"]  # the sidecar keeps the symbol the font lacks
    layout = captions["layout"]
    grid = _pixels(path)
    for i in range(2):
        y = layout["top"] + i * (layout["tile_height"] + layout["padding"])
        assert (grid[y:y + layout["tile_height"], :layout["left"] - layout["padding"]] < DARK).any()
