"""Value ranges: methods declare the range of their encodings and of their sample-grid rows, and ``extract`` and
the grids turn tensors into pixels by the one rule, ``to_unit_range``, instead of guessing from the values."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml
from PIL import Image

from domadapt import registry
from domadapt.api import extract
from domadapt.errors import PluginError, RunDirError
from domadapt.methods import Method
from domadapt.methods.base import MODEL_RANGE, NONNEGATIVE, UNBOUNDED, VisualRow, check_value_range
from domadapt.testing import tiny_recipe_data
from domadapt.train.visuals import save_grid, sidecar_path, to_unit_range

SIZE = 16  # the tiny recipe's image_size


class FixedOutput(Method):
    """A method whose encoding of any image is one fixed (1, SIZE, SIZE) tensor; ``output_range`` is set per test
    (left undeclared by default, as a third-party method written before ranges were declared)."""

    trainable = False

    def __init__(self, output: torch.Tensor, output_range=None):
        super().__init__(channels=output.shape[0])
        self.output = output
        if output_range is not None:
            self.output_range = output_range

    def encode(self, x, domain):
        return self.output.expand(x.shape[0], *self.output.shape)


def _ramp(low: float, high: float) -> torch.Tensor:
    return torch.linspace(low, high, SIZE * SIZE).view(1, SIZE, SIZE)


def _pixels(path) -> np.ndarray:
    """The 8-bit values of a grey PNG (written as L or as RGB with three equal channels), (H, W)."""
    a = np.asarray(Image.open(path)).astype(int)
    if a.ndim == 3:
        assert (a == a[..., :1]).all()
        a = a[..., 0]
    return a


def _expected(unit: torch.Tensor) -> np.ndarray:
    """8-bit pixels of a (1, H, W) tensor in [0, 1], rounded as torchvision's save_image rounds."""
    return (unit[0] * 255 + 0.5).clamp(0, 255).to(torch.uint8).numpy().astype(int)


def _grid_tiles(rows, path) -> list[np.ndarray]:
    """The first tile of each row of the grid ``save_grid`` writes for ``rows`` ((1, H, W) tensors or
    ``VisualRow``s of them), each row shown twice, at the rows' own size (the grid's upscale undone); where the
    tiles are comes from the grid's sidecar."""
    twice = [VisualRow(r.images[None].repeat(2, 1, 1, 1), r.value_range) if isinstance(r, VisualRow)
             else r[None].repeat(2, 1, 1, 1) for r in rows]
    grid = _pixels(save_grid(twice, path))
    layout = json.loads(sidecar_path(path).read_text())["layout"]
    left, top, s = layout["left"], layout["top"], layout["scale"]
    step = layout["tile_height"] + layout["padding"]
    return [grid[top + i * step:top + i * step + SIZE * s:s, left:left + SIZE * s:s] for i in range(len(rows))]


@pytest.fixture
def run_dir(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "recipe.yaml").write_text(yaml.safe_dump(tiny_recipe_data()))
    return run


@pytest.fixture
def images(tmp_path):
    folder = tmp_path / "images"
    folder.mkdir()
    Image.fromarray(np.full((SIZE, SIZE), 200, np.uint8)).save(folder / "im.png")
    return folder


def _extract_with(monkeypatch, method, run_dir, images, out):
    monkeypatch.setattr("domadapt.train.trainer.load_method", lambda recipe, run, device: method)
    [written] = extract(run_dir, "A", images, out, device="cpu")
    return _pixels(written)


def test_a_translation_with_no_negative_value_is_mapped_from_minus_one_one_not_stretched(monkeypatch, run_dir,
                                                                                         images, tmp_path):
    y = _ramp(0.0, 0.5)  # a translation in [-1, 1] that happens to be dark-to-mid grey
    got = _extract_with(monkeypatch, FixedOutput(y, MODEL_RANGE), run_dir, images, tmp_path / "out")
    np.testing.assert_array_equal(got, _expected((y + 1) / 2))
    assert got.max() == 191  # (0.5 + 1) / 2, not stretched to white


def test_identity_writes_a_bright_image_back_as_it_was(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "recipe.yaml").write_text(yaml.safe_dump(tiny_recipe_data(method={"name": "passthrough"}, losses={})))
    folder = tmp_path / "images"
    folder.mkdir()
    image = np.tile(np.linspace(128, 230, SIZE).astype(np.uint8), (SIZE, 1))  # all >= 0 in [-1, 1]
    Image.fromarray(image).save(folder / "bright.png")
    [written] = extract(run, "B", folder, tmp_path / "out", device="cpu")
    assert np.abs(_pixels(written) - image.astype(int)).max() <= 1


def test_an_invariant_image_is_divided_by_its_maximum_in_extract_and_in_the_grid(monkeypatch, run_dir, images,
                                                                                  tmp_path):
    from domadapt.methods.mdi import MDIMethod

    assert MDIMethod.output_range == NONNEGATIVE
    y = _ramp(0.2, 0.4)
    expected = _expected(y / 0.4)
    got = _extract_with(monkeypatch, FixedOutput(y, NONNEGATIVE), run_dir, images, tmp_path / "out")
    np.testing.assert_array_equal(got, expected)
    [tile] = _grid_tiles([VisualRow(y, NONNEGATIVE)], tmp_path / "grid.png")
    np.testing.assert_array_equal(tile, expected)
    assert tile.min() == 128  # 0.2 / 0.4, not stretched to black


@pytest.mark.parametrize("value_range", [MODEL_RANGE, (0.0, 2.0), NONNEGATIVE, UNBOUNDED])
def test_the_grid_and_extract_give_the_same_pixels(monkeypatch, run_dir, images, tmp_path, value_range):
    y = torch.linspace(-0.3, 1.7, SIZE * SIZE).view(1, SIZE, SIZE) ** 2 - 0.5
    got = _extract_with(monkeypatch, FixedOutput(y, value_range), run_dir, images, tmp_path / "out")
    [tile] = _grid_tiles([VisualRow(y, value_range)], tmp_path / "grid.png")
    np.testing.assert_array_equal(tile, got)
    np.testing.assert_array_equal(got, _expected(to_unit_range(y[None], value_range)[0]))


def test_a_method_that_declares_no_range_still_works(monkeypatch, run_dir, images, tmp_path):
    signed, nonnegative = _ramp(-0.5, 0.5), _ramp(0.1, 0.6)
    assert FixedOutput(signed).output_range is None
    got = _extract_with(monkeypatch, FixedOutput(signed), run_dir, images, tmp_path / "a")
    np.testing.assert_array_equal(got, _expected((signed + 1) / 2))
    got = _extract_with(monkeypatch, FixedOutput(nonnegative), run_dir, images, tmp_path / "b")
    np.testing.assert_array_equal(got, _expected(nonnegative / 0.6))
    # Bare tensors as grid rows: the fallback guess, the same as to_unit_range with no range.
    first, second = _grid_tiles([signed, nonnegative], tmp_path / "grid.png")
    np.testing.assert_array_equal(first, _expected((signed + 1) / 2))
    np.testing.assert_array_equal(second, _expected(nonnegative / 0.6))


def test_a_bad_declaration_and_an_encoding_that_is_no_image_are_one_line_errors(monkeypatch, run_dir, images,
                                                                               tmp_path):
    from domadapt.methods.fdn import FDNMethod

    with pytest.raises(PluginError, match="output_range"):
        _extract_with(monkeypatch, FixedOutput(_ramp(0, 1), "tanh01"), run_dir, images, tmp_path / "a")
    fdn = FDNMethod(FDNMethod.Config(arch="mnist"), channels=1)
    with pytest.raises(RunDirError, match="64-channel"):
        _extract_with(monkeypatch, fdn, run_dir, images, tmp_path / "b")
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("name", registry.list_names("methods"))
def test_every_registered_method_declares_the_range_of_its_encoding(name):
    cls = registry.load("methods", name)
    assert check_value_range(cls.output_range) is not None


def _tiny_methods():
    from domadapt.methods.cyclegan import CycleGANMethod
    from domadapt.methods.fdn import FDNMethod
    from domadapt.methods.passthrough import PassthroughMethod
    from domadapt.methods.mdi import MDIMethod

    return {
        "passthrough": (lambda: PassthroughMethod(channels=1), SIZE),
        "mdi": (lambda: MDIMethod(MDIMethod.Config(ngf=4, nef=4, ndf=4, n_blocks=1, invariant_blocks=2,
                                                   n_layers_d=2), channels=1), SIZE),
        "cyclegan": (lambda: CycleGANMethod(CycleGANMethod.Config(ngf=4, ndf=4, n_blocks=1, n_layers_d=2),
                                            channels=1), SIZE),
        "fdn": (lambda: FDNMethod(FDNMethod.Config(arch="mnist"), channels=1), 28),
    }


@pytest.mark.parametrize("name", ["passthrough", "mdi", "cyclegan", "fdn"])
def test_built_in_methods_give_every_grid_row_its_range_and_encode_within_their_declared_range(name):
    torch.manual_seed(0)
    build, size = _tiny_methods()[name]
    method = build().eval()
    x_a, x_b = (torch.rand(2, 1, size, size) * 2 - 1 for _ in range(2))
    with torch.no_grad():
        rows = method.visuals(method.context(x_a, x_b))
        y = method.encode(x_a, "A")
    assert rows and all(isinstance(r, VisualRow) for r in rows)
    assert rows[0].value_range == rows[1].value_range == MODEL_RANGE
    # The trainer moves rows as tensors; the range goes with them.
    moved = [r.detach().float().cpu() for r in rows]
    assert [r.value_range for r in moved] == [r.value_range for r in rows]
    declared = check_value_range(type(method).output_range)
    if declared == NONNEGATIVE:
        assert y.min() >= 0
    elif isinstance(declared, tuple):
        assert declared[0] <= y.min() and y.max() <= declared[1]
    if name == "mdi":
        assert [r.value_range for r in rows[2:]] == [NONNEGATIVE, NONNEGATIVE]


def test_to_unit_range_rules():
    x = torch.tensor([[-2.0, -1.0, 0.0, 1.0, 3.0]]).view(1, 1, 1, 5)
    assert to_unit_range(x, MODEL_RANGE).flatten().tolist() == [0.0, 0.0, 0.5, 1.0, 1.0]
    two = torch.stack([torch.tensor([0.0, 1.0, 2.0]), torch.tensor([0.0, 2.0, 8.0])]).view(2, 1, 1, 3)
    assert to_unit_range(two, NONNEGATIVE).flatten(1).tolist() == [[0.0, 0.5, 1.0], [0.0, 0.25, 1.0]]
    assert to_unit_range(torch.zeros(1, 1, 2, 2), NONNEGATIVE).max() == 0  # an all-black image stays black
    assert to_unit_range(two + 1, UNBOUNDED).flatten(1).tolist() == [[0.0, 0.5, 1.0], [0.0, 0.25, 1.0]]
    assert to_unit_range(torch.full((1, 1, 2, 2), 5.0), UNBOUNDED).max() == 0
    for bad in ("tanh01", (1.0, 1.0), (0.0,), 3):
        with pytest.raises(ValueError, match="value range"):
            to_unit_range(x, bad)
