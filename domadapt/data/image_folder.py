"""A folder of images as one domain: ``root/<train_dir>/*.png|jpg|...`` and ``root/<test_dir>/...``.

This is the layout of CycleGAN's unaligned datasets (``trainA``, ``testA``, ...) when ``train_dir``/``test_dir``
are set accordingly. Images are read lazily with Pillow; there are no labels (``-1``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch.utils.data import Dataset

from ..errors import DataError
from .base import DataSource, check_split

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")


def list_images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file())


def read_image(path: Path) -> torch.Tensor:
    """An image file as a float (C, H, W) tensor in [0, 1] (grey stays 1 channel, colour becomes RGB).

    Raises:
        DataError: when the file cannot be read as an image.
    """
    try:
        with Image.open(path) as im:
            im = im.convert("L") if im.mode in ("L", "I", "I;16", "F", "1") else im.convert("RGB")
            arr = np.asarray(im, dtype=np.float32)
    except (OSError, ValueError) as exc:
        raise DataError(f"cannot read image {path}: {exc}") from None
    if arr.max() > 1.0:
        arr = arr / 255.0
    t = torch.from_numpy(arr)
    return t.unsqueeze(0) if t.ndim == 2 else t.permute(2, 0, 1).contiguous()


class ImageFiles(Dataset):
    """Image files read on access."""

    def __init__(self, paths: list[Path]):
        self.paths = paths

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, int]:
        return read_image(self.paths[i]), -1


class ImageFolderSource(DataSource):
    """Unlabelled images of one domain from a folder per split."""

    description = "images from a local folder"

    @dataclass
    class Config:
        root: str = "."
        train_dir: str = "train"
        test_dir: str = "test"

    def load(self, split: str) -> Dataset:
        check_split(split, "image_folder")
        sub = self.config.train_dir if split == "train" else self.config.test_dir
        folder = Path(self.config.root).expanduser() / sub
        if not folder.is_dir():
            raise DataError(f"image folder {folder} does not exist; put the {split} images of this domain there "
                            f"or set root / {split}_dir")
        paths = list_images(folder)
        if not paths:
            raise DataError(f"no images ({', '.join(IMAGE_EXTENSIONS)}) under {folder}")
        return ImageFiles(paths)
