"""The MFNet RGB-thermal segmentation dataset (Ha et al., IROS 2017) in its published layout, and the item contract
every segmentation dataset of this plugin follows.

Items are ``(image, mask)``: ``image`` float32 (C, H, W) in [0, 1] (an 8-bit file divided by 255), ``mask`` a
``torch.int64`` tensor (H, W) of class ids 0-8 named by :data:`CLASS_NAMES`. A dataset also offers ``target(i)``
(the ``i``-th mask without decoding the image), ``name(i)`` (the file stem or scene name, for per-image CSVs) and
``len()``. A source's ``modality`` picks the channels: ``rgb`` (3), ``thermal`` (1) or ``rgbt`` (all 4).

The layout under ``root`` (the published download)::

    images/<stem>.png    480x640, 4 channels: R, G, B and thermal as the fourth (stored as the PNG's alpha)
    labels/<stem>.png    480x640, single channel, 8-bit class ids 0-8
    train.txt val.txt test.txt             one file stem per line, no extension
    test_day.txt test_night.txt            the day and night halves of test.txt (optional)

An image and its label share one file stem, and an MFNet image holds both sensors, so item ``i`` of the ``rgb``
and of the ``thermal`` load of a split are the same scene with the same label (``name(i)`` tells which). That
pairing is what the target-only upper bound and the per-image reports use; the unsupervised learners sample the
two domains independently and never see it.

Bad input is one :class:`~domadapt.errors.DataError` line naming the file and the fix. :meth:`MFNetDataset.load`
checks that the list file, every image and every label exist; :meth:`MFNetDataset.check` also reads every image's
header (size, channels) and decodes every label (single channel, same size as its image, ids 0-8). Reading an
item checks the same things again, lazily, so a file changed after the check is still reported by name.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from PIL import Image
from torch.utils.data import Dataset

from domadapt.plugin import READ_ERRORS, DataError, DomainDataset, check_split, image_header, read_image

__all__ = ["CLASS_NAMES", "NUM_CLASSES", "SPLITS", "OPTIONAL_SPLITS", "MODALITIES", "MODALITY_CHANNELS",
           "MFNET_URL", "MFNET_IMAGE_SIZE", "Modality", "select_modality", "check_modality", "read_label",
           "MFNetImages", "MFNetDataset"]

# Class ids 0-8 of MFNet, in id order ("curve" is MFNet's spelling of the kerb class).
CLASS_NAMES = ("unlabeled", "car", "person", "bike", "curve", "car_stop", "guardrail", "color_cone", "bump")
NUM_CLASSES = len(CLASS_NAMES)
SPLITS = ("train", "val", "test", "test_day", "test_night")
# Splits whose list file is optional: only loading them needs it.
OPTIONAL_SPLITS = ("test_day", "test_night")

Modality = Literal["rgb", "thermal", "rgbt"]
MODALITIES = ("rgb", "thermal", "rgbt")
# The channels of a 4-channel RGB + thermal image each modality keeps.
MODALITY_CHANNELS = {"rgb": (0, 1, 2), "thermal": (3,), "rgbt": (0, 1, 2, 3)}

MFNET_URL = "https://www.mi.t.u-tokyo.ac.jp/static/projects/mil_multispectral/"
MFNET_IMAGE_SIZE = (480, 640)  # (height, width) of the published images
# PIL modes a label may have: one integer sample per pixel, read without any scaling.
_LABEL_MODES = ("1", "L", "P", "I;16", "I;16B", "I;16L", "I;16N", "I")
_IDS = f"0-{NUM_CLASSES - 1}"


def check_modality(modality: str) -> str:
    """``modality`` when it is one of :data:`MODALITIES`; else ValueError naming the option."""
    if modality not in MODALITIES:
        raise ValueError(f"modality {modality!r} must be one of {', '.join(MODALITIES)}")
    return modality


def select_modality(image: torch.Tensor, modality: str) -> torch.Tensor:
    """The channels of a 4-channel RGB + thermal image (4, H, W) that ``modality`` keeps: ``rgb`` 0-2,
    ``thermal`` 3, ``rgbt`` all four."""
    keep = MODALITY_CHANNELS[check_modality(modality)]
    return image if len(keep) == image.shape[0] else image[list(keep)].contiguous()


def _size(h: int, w: int) -> str:
    return f"{w}x{h} px (width x height)"


def read_label(path: str | Path, size: tuple[int, int] | None = None, image: str | Path | None = None) -> np.ndarray:
    """A label file's class ids as an (H, W) integer array, read without any scaling.

    Args:
        path: the label PNG (single channel: 8-bit grey or palette indices; 16/32-bit integers are accepted).
        size: the (height, width) it must have, that of its image.
        image: the image it belongs to, for the message when the sizes differ.

    Raises:
        DataError: one line naming ``path`` when it is missing or unreadable, not single-channel, of another size
            than its image, or holds an id outside 0-8 (the message names the id).
    """
    try:
        with Image.open(path) as im:
            mode = im.mode
            if mode not in _LABEL_MODES:
                bands = len(im.getbands())
                raise DataError(f"label {path} has {bands} channel(s) (mode {mode}); an MFNet label is a "
                                f"single-channel 8-bit PNG of class ids {_IDS}, not a colour rendering (use the "
                                f"files of the dataset's labels/ folder)")
            if size is not None and (im.height, im.width) != tuple(size):
                raise DataError(f"label {path} is {_size(im.height, im.width)} but its image {image} is "
                                f"{_size(*size)}; a label must have its image's size (use the label published "
                                f"with that image)")
            arr = np.asarray(im)
    except READ_ERRORS as exc:
        raise DataError(f"cannot read label {path}: {exc}") from None
    if arr.dtype == bool:
        arr = arr.astype(np.uint8)
    lo, hi = int(arr.min()), int(arr.max())
    if lo < 0 or hi >= NUM_CLASSES:
        values, counts = np.unique(arr[(arr < 0) | (arr >= NUM_CLASSES)], return_counts=True)
        shown = ", ".join(str(int(v)) for v in values[:5]) + (", ..." if len(values) > 5 else "")
        raise DataError(f"label {path} holds class id {int(values[0])} ({int(counts.sum())} px with ids {shown}); "
                        f"MFNet ids are {_IDS} ({', '.join(CLASS_NAMES)}): use the published label, or map "
                        f"the ids to 0-{NUM_CLASSES - 1} (0 = unlabeled)")
    return arr


def _channels_error(path: Path, channels: int) -> DataError:
    return DataError(f"{path} has {channels} channel(s); an MFNet image is a 4-channel PNG (R, G, B and thermal "
                     f"as the fourth); use the dataset's images/ files, not RGB-only or thermal-only exports")


class MFNetImages(Dataset):
    """One split of MFNet: image and label files read on access.

    Attributes:
        root: the dataset folder.
        split: the split's name.
        names: the file stems, in list order.
        list_file: the list file the names come from.
        modality: ``rgb``, ``thermal`` or ``rgbt``.
        description: what this split is.
    """

    def __init__(self, root: Path, split: str, names: list[str], list_file: Path, modality: str = "rgb",
                 description: str = ""):
        self.root = Path(root)
        self.split = split
        self.names = list(names)
        self.list_file = Path(list_file)
        self.modality = check_modality(modality)
        self.description = description

    @property
    def channels(self) -> int:
        """The channel count of the images this split gives."""
        return len(MODALITY_CHANNELS[self.modality])

    def image_path(self, i: int) -> Path:
        return self.root / "images" / f"{self.names[i]}.png"

    def label_path(self, i: int) -> Path:
        return self.root / "labels" / f"{self.names[i]}.png"

    def __len__(self) -> int:
        return len(self.names)

    def name(self, i: int) -> str:
        """The file stem of item ``i`` (shared by its image and its label)."""
        return self.names[i]

    def _image_size(self, i: int) -> tuple[int, int]:
        path = self.image_path(i)
        h = image_header(path, keep_alpha=True)
        if h.channels != 4:
            raise _channels_error(path, h.channels)
        return h.height, h.width

    def target(self, i: int) -> torch.Tensor:
        """The mask of item ``i`` (int64, (H, W)), checked against its image's header; the image is not decoded.

        Raises:
            DataError: naming the file when the image or the label is missing or bad.
        """
        arr = read_label(self.label_path(i), self._image_size(i), self.image_path(i))
        return torch.from_numpy(arr.astype(np.int64))

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        path = self.image_path(i)
        image = read_image(path, keep_alpha=True)
        if image.shape[0] != 4:
            raise _channels_error(path, image.shape[0])
        mask = read_label(self.label_path(i), tuple(image.shape[1:]), path)
        return select_modality(image, self.modality), torch.from_numpy(mask.astype(np.int64))

    def _check_item(self, i: int) -> None:
        read_label(self.label_path(i), self._image_size(i), self.image_path(i))

    def check(self, workers: int | None = None) -> None:
        """Reads every image's header and decodes every label: 4 channels, single-channel labels of their image's
        size, ids 0-8. Labels are decoded on ``workers`` threads (default: up to 4, one per CPU core).

        Raises:
            DataError: for the first bad file in list order.
        """
        workers = workers or min(4, os.cpu_count() or 1)
        if workers <= 1 or len(self) < 8:
            for i in range(len(self)):
                self._check_item(i)
            return
        with ThreadPoolExecutor(max_workers=workers) as pool:
            # map yields in list order, so the first bad file in the list is the one reported.
            for _ in pool.map(self._check_item, range(len(self)), chunksize=16):
                pass


class MFNetDataset(DomainDataset):
    """The MFNet RGB-thermal urban scenes (Ha et al., IROS 2017) from a local copy in the published layout.

    1,569 images of 480x640 (820 by day, 749 by night), each RGB + thermal in one 4-channel PNG, with pixel labels
    of nine classes (:data:`CLASS_NAMES`). ``modality`` picks what the images give: ``rgb`` (channels 0-2),
    ``thermal`` (channel 3) or ``rgbt`` (all four). The splits are the published lists ``train.txt``, ``val.txt``,
    ``test.txt`` and, where present, ``test_day.txt`` / ``test_night.txt``.

    Registered as ``mfnet_rgbt`` (formerly ``mfnet``, which now names only the segmentation net).
    """

    former_names = ("mfnet",)

    @dataclass
    class Config:
        """Options of the MFNet source.

        Attributes:
            root: the dataset folder holding ``images/``, ``labels/`` and the list files (``~`` is expanded).
            modality: ``rgb`` (3 channels), ``thermal`` (1 channel) or ``rgbt`` (4 channels, RGB then thermal).
        """

        root: str = "data/mfnet"
        modality: Modality = "rgb"

        def check(self) -> None:
            check_modality(self.modality)

    description = ("MFNet RGB-thermal urban scenes (Ha et al., IROS 2017): 1,569 4-channel 480x640 images with "
                   "9-class pixel labels, from a local copy")
    num_classes = NUM_CLASSES
    class_names = CLASS_NAMES
    splits = SPLITS

    @property
    def short_name(self) -> str:
        """The source's name in tables."""
        return {"rgb": "MFNet RGB", "thermal": "MFNet thermal", "rgbt": "MFNet RGB-T"}[self.config.modality]

    @property
    def root(self) -> Path:
        return Path(self.config.root).expanduser()

    def list_file(self, split: str) -> Path:
        """The list file of ``split``: ``<root>/<split>.txt``."""
        return self.root / f"{split}.txt"

    def _layout(self) -> str:
        r = self.root
        return (f"{r}/images/<stem>.png (RGB + thermal, 4 channels), {r}/labels/<stem>.png (class ids {_IDS}), "
                f"{r}/train.txt, val.txt, test.txt (optional test_day.txt, test_night.txt; one stem per line)")

    def _read_list(self, split: str) -> list[str]:
        root, path = self.root, self.list_file(split)
        if not root.is_dir():
            raise DataError(f"MFNet root {root} does not exist; put the dataset there as {self._layout()}; download "
                            f"it from the MFNet dataset page {MFNET_URL}, or set root")
        if not path.is_file():
            if split in OPTIONAL_SPLITS:
                part, mark = ("daytime", "D") if split == "test_day" else ("nighttime", "N")
                raise DataError(f"MFNet list file {path} does not exist (the {split} split); copy it from the "
                                f"release of the dataset that RTFNet's README links (RTFNet reads test_day.txt "
                                f"and test_night.txt from it), or write there the stems of test.txt taken at "
                                f"{part} (MFNet stems end in {mark} for those), or use the test split")
            raise DataError(f"MFNet list file {path} does not exist; {root} should hold {self._layout()}, as in the "
                            f"download from the MFNet dataset page {MFNET_URL}")
        names = []
        for line_no, line in enumerate(path.read_text(encoding="utf-8-sig").splitlines(), 1):
            stem = line.strip()
            if not stem:
                continue
            stem = stem[:-4] if stem.lower().endswith(".png") else stem
            image = root / "images" / f"{stem}.png"
            if not image.is_file():
                raise DataError(f"{path}: line {line_no}: image {stem!r} not found (looked for {image}); put it "
                                f"there or remove the line")
            label = root / "labels" / f"{stem}.png"
            if not label.is_file():
                raise DataError(f"image {image} has no label: {label} does not exist; put its label (class ids "
                                f"{_IDS}, the image's size) there or remove {stem!r} from {path}")
            names.append(stem)
        if not names:
            raise DataError(f"MFNet list file {path} lists no images; write one image stem per line (no extension)")
        return names

    def load(self, split: str) -> MFNetImages:
        """The images of ``split``, read on access.

        Raises:
            ValueError: for a split not in :attr:`splits`.
            DataError: when the root, the list file, an image or a label is missing (one line naming it).
        """
        check_split(split, "the mfnet_rgbt dataset", self.splits)
        modality = check_modality(self.config.modality)
        names = self._read_list(split)
        return MFNetImages(self.root, split, names, self.list_file(split), modality,
                           f"MFNet {split} ({len(names)} images, {modality}) from {self.root}")

    def check(self, split: str) -> MFNetImages:
        """Validates ``split`` before any training: :meth:`load`, then every image's header (4 channels) and every
        label decoded (single channel, its image's size, ids 0-8): about 1 s for MFNet's 1,569 labels of 480x640 on
        two cores (``docs/segmentation_data.md``).

        Returns:
            The checked split.

        Raises:
            ValueError: for a split not in :attr:`splits`.
            DataError: for the first bad file, one line naming it and the fix.
        """
        ds = self.load(split)
        ds.check()
        return ds

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """Three made-up 24x32 4-channel scenes with their labels and every list file, under ``workdir`` (3 train,
        1 val, 2 test, 1 test_day, 1 test_night)."""
        from .examples import write_root

        return {"root": str(write_root(workdir))}
