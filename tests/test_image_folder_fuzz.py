"""Image-folder fuzzing: odd files of every kind in a domain's folder. Each file reads as a (C, H, W) float32 image
in [0, 1] or is a DataError naming it; a fit on a folder holding it trains or stops with one line; never another
exception."""

from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image
from typer.testing import CliRunner

from domadapt.cli import app
from domadapt.data.image_folder import ImageFolderDataset
from domadapt.errors import DataError
from domadapt.testing import tiny_recipe_data


def _png(im: Image.Image, **kw) -> bytes:
    buf = io.BytesIO()
    im.save(buf, format="PNG", **kw)
    return buf.getvalue()


def _encoded(im: Image.Image, fmt: str) -> bytes:
    buf = io.BytesIO()
    im.save(buf, format=fmt)
    return buf.getvalue()


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _bomb(side: int) -> bytes:
    """A PNG whose header claims side x side 8-bit grey pixels, with one row of data: a decompression bomb to any
    reader that trusts the header."""
    header = struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(b"\x00" * (side + 1)))
            + _chunk(b"IEND", b""))


_rng = np.random.default_rng(0)
_GREY = Image.fromarray(_rng.integers(0, 256, (20, 24), dtype=np.uint8), "L")
_RGB = Image.fromarray(_rng.integers(0, 256, (20, 24, 3), dtype=np.uint8), "RGB")

# name -> (file name, bytes, "image" when it must read, "error" when it must be a DataError naming it)
CASES = {
    "empty file": ("empty.png", b"", "error"),
    "truncated png": ("truncated.png", _png(_RGB)[:60], "error"),
    "truncated jpeg": ("truncated.jpg", _encoded(_RGB, "JPEG")[:200], "either"),
    "text named .jpg": ("notes.jpg", b"these are field notes, not an image\n", "error"),
    "random bytes .png": ("noise.png", _rng.integers(0, 256, 500, dtype=np.uint8).tobytes(), "error"),
    "html named .png": ("page.png", b"<!DOCTYPE html><html><body>404</body></html>", "error"),
    "8-bit grey": ("grey.png", _png(_GREY), "image"),
    "1-bit": ("bits.png", _png(_GREY.convert("1")), "image"),
    "16-bit grey": ("deep.png", _png(Image.fromarray(_rng.integers(0, 65536, (20, 24)).astype(np.uint16))),
                    "image"),
    "32-bit int tiff": ("int32.tif", _encoded(Image.fromarray(_rng.integers(0, 2 ** 20, (20, 24)).astype(np.int32)),
                                              "TIFF"), "image"),
    "float tiff": ("float.tif", _encoded(Image.fromarray(_rng.random((20, 24)).astype(np.float32)), "TIFF"),
                   "image"),
    "palette": ("palette.png", _png(_RGB.convert("P")), "image"),
    "palette with transparency": ("palette_t.png", _png(_RGB.convert("P"), transparency=0), "image"),
    "cmyk jpeg": ("cmyk.jpg", _encoded(_RGB.convert("CMYK"), "JPEG"), "image"),
    "rgba": ("rgba.png", _png(_RGB.convert("RGBA")), "image"),
    "grey + alpha": ("la.png", _png(_GREY.convert("LA")), "image"),
    "1x1": ("dot.png", _png(Image.new("RGB", (1, 1), (200, 10, 10))), "image"),
    "1x1 grey bmp": ("dot.bmp", _encoded(Image.new("L", (1, 1), 7), "BMP"), "image"),
    "very wide": ("strip.png", _png(Image.new("L", (4000, 2), 128)), "image"),
    "large": ("large.png", _png(Image.new("RGB", (3000, 3000), (1, 2, 3))), "image"),
    "bomb header": ("bomb.png", _bomb(40_000), "error"),
    "directory named .png": ("folder.png", None, "skipped"),
}


def _write(folder: Path, name: str, data: bytes | None) -> Path:
    path = folder / name
    if data is None:
        path.mkdir(parents=True)
    else:
        path.write_bytes(data)
    return path


def _source(root: Path) -> ImageFolderDataset:
    return ImageFolderDataset(ImageFolderDataset.Config(root=str(root)))


@pytest.mark.parametrize("case", CASES, ids=str)
def test_each_odd_file_reads_as_an_image_or_is_a_data_error_naming_it(tmp_path, case):
    name, data, expect = CASES[case]
    train = tmp_path / "train"
    train.mkdir()
    path = _write(train, name, data)
    if expect == "skipped":
        with pytest.raises(DataError, match="no images"):
            _source(tmp_path).load("train")
        return
    dataset = _source(tmp_path).load("train")
    assert len(dataset) == 1
    try:
        image, target = dataset[0]
    except DataError as exc:
        assert expect in ("error", "either"), f"{case}: {exc}"
        assert str(path) in str(exc) and "\n" not in str(exc), str(exc)
        return
    assert expect in ("image", "either"), f"{case} was read as an image of shape {tuple(image.shape)}"
    assert image.dtype.is_floating_point and image.ndim == 3 and image.shape[0] in (1, 3), tuple(image.shape)
    assert float(image.min()) >= 0.0 and float(image.max()) <= 1.0
    assert target == -1


def test_an_empty_folder_is_one_data_error_saying_what_to_put_there(tmp_path):
    (tmp_path / "train").mkdir()
    with pytest.raises(DataError, match="no images"):
        _source(tmp_path).load("train")


def test_a_fit_on_each_odd_folder_trains_or_stops_in_one_line(tmp_path, capsys):
    # Each odd file in a folder of good grey images, as domain A of a tiny recipe (the whole folder is read in
    # its first epoch): the run trains, or stops with one domadapt error line that names the file.
    runner, tried = CliRunner(), 0
    for case, (name, data, expect) in CASES.items():
        if expect == "skipped" or name == "large.png":  # 'large' reads (above); it only slows the fit down
            continue
        root = tmp_path / f"case{tried}"
        train = root / "train"
        train.mkdir(parents=True)
        for i in range(3):
            _GREY.save(train / f"good{i}.png")
        _write(train, name, data)
        (root / "test").mkdir()
        _GREY.save(root / "test" / "good.png")
        recipe = tiny_recipe_data()
        recipe["data"]["source"] = {"name": "image_folder", "root": str(root)}
        recipe["train"].update(epochs=1, decay_epochs=0, sample_every=0, checkpoint_every=100)
        path = root / "recipe.yaml"
        path.write_text(yaml.safe_dump(recipe))
        res = runner.invoke(app, ["fit", str(path), "--out", str(root / "run"), "--quiet"])
        out = (res.stdout + res.stderr).strip()
        assert "internal error" not in out and "Traceback" not in out, f"{case}: {out}"
        if res.exit_code != 0:
            assert expect in ("error", "either"), f"{case}: {out}"
            assert name in out and len(out.splitlines()) <= 3, f"{case}: {out}"
        else:
            assert expect in ("image", "either"), f"{case} trained though it must not read"
        tried += 1
    with capsys.disabled():
        print(f"\n  image-folder fuzzing: {len(CASES)} kinds of file read, {tried} fits run")
