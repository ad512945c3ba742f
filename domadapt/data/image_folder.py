"""A folder of images as one domain: ``root/<train_dir>/*.png|jpg|...`` and ``root/<test_dir>/...``.

This is the layout of CycleGAN's unaligned datasets (``trainA``, ``testA``, ...) when ``train_dir``/``test_dir``
are set accordingly. Images are read lazily by their mode (8-bit divided by 255, deeper images by the ``depth``
rule: :mod:`domadapt.data.imageio`); there are no labels (``-1``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import Dataset

from ..errors import DataError
from .base import DomainDataset, check_split
from .imageio import DepthNorm, read_image

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")


def list_images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file())


class ImageFiles(Dataset):
    """Image files read on access."""

    def __init__(self, paths: list[Path], depth: DepthNorm | None = None):
        self.paths = paths
        self.depth = depth

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, int]:
        return read_image(self.paths[i], self.depth), -1


class ImageFolderDataset(DomainDataset):
    """Unlabelled images of one domain from a folder per split."""

    description = "images from a local folder"

    @dataclass
    class Config:
        root: str = "."
        train_dir: str = "train"
        test_dir: str = "test"
        depth: DepthNorm = field(default_factory=DepthNorm)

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
        return ImageFiles(paths, self.config.depth)

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """4 made-up 16x16 8-bit grey PNGs (a bright square each) in ``<workdir>/train`` and in ``<workdir>/test``."""
        import numpy as np
        from PIL import Image

        for split in ("train", "test"):
            (workdir / split).mkdir()
            for i in range(4):
                pixels = np.zeros((16, 16), np.uint8)
                pixels[4 + i: 10 + i, 2 + 2 * i: 8 + 2 * i] = 255
                Image.fromarray(pixels).save(workdir / split / f"{i:02d}.png")
        return {"root": str(workdir)}
