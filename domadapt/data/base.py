"""The data-source contract.

A dataset is a plugin in the ``domadapt.datasets`` group. A recipe names one per domain (``data.source`` is
domain A, ``data.target`` domain B). :meth:`DomainDataset.load` returns a ``torch.utils.data.Dataset`` for a split
whose items are ``(image, target)``: ``image`` a float tensor (C, H, W) with values in [0, 1] (read by its mode:
:mod:`domadapt.data.imageio`), ``target`` whatever the source's task needs — an int class id (``-1`` where the
source has no labels), a mask tensor, or a dict of metadata such as ``{"position": [east, north], "frame": i,
"name": "file.png"}``. Targets keep their kind through the core (:func:`domadapt.tasks.collate_targets`); the
invariance learner ignores them. A dataset may also offer ``target(i)``, the ``i``-th target without reading the
image, which tasks use to read every position or label of a pass cheaply. Sources that fit in memory return
:class:`TensorImages`.

Every source says what it is in :attr:`DomainDataset.description`; a stand-in or synthetic dataset is named as such.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import torch
from torch.utils.data import Dataset

from ..errors import renamed_attribute

if TYPE_CHECKING:
    import pathlib

__all__ = ["DomainDataset", "TensorImages", "SPLITS"]

SPLITS = ("train", "test")


class TensorImages(Dataset):
    """Images held in memory: ``images`` (N, C, H, W) float in [0, 1] or uint8, ``labels`` (N,) int64."""

    def __init__(self, images: torch.Tensor, labels: torch.Tensor | None = None):
        if images.ndim != 4:
            raise ValueError(f"images must be (N, C, H, W), got shape {tuple(images.shape)}")
        self.images = images
        self.labels = labels if labels is not None else torch.full((images.shape[0],), -1, dtype=torch.long)
        if self.labels.shape[0] != images.shape[0]:
            raise ValueError(f"{images.shape[0]} images but {self.labels.shape[0]} labels")

    def __len__(self) -> int:
        return self.images.shape[0]

    def __getitem__(self, i: int) -> tuple[torch.Tensor, int]:
        img = self.images[i]
        if img.dtype == torch.uint8:
            img = img.float() / 255.0
        return img, int(self.labels[i])

    def target(self, i: int) -> int:
        """The ``i``-th label, without touching the image."""
        return int(self.labels[i])

    def all(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Every image as float in [0, 1] and every label."""
        imgs = self.images.float() / 255.0 if self.images.dtype == torch.uint8 else self.images
        return imgs, self.labels


class DomainDataset:
    """Base class of the datasets.

    Subclasses set ``Config`` (a dataclass of options, e.g. ``root``), ``description`` and ``num_classes``, and
    implement :meth:`load`.

    Raises (from :meth:`load`):
        DataError: when the files are missing or not in the published layout, saying where they should be.

    Class attributes:
        Config: the dataclass of the source's options (``None``: it takes none).
        former_names: names the plugin had before a rename; a recipe that uses one still resolves to it, with a
            one-line deprecation message.
        description: one line saying what the data are (``domadapt plugins`` shows it; a stand-in says so).
        num_classes: the number of classes of its targets, for a classification source (else ``None``).
        class_names: the classes' names, in class-id order (else ``None``).
        splits: the splits :meth:`load` accepts; training reads ``train``.
    """

    Config: ClassVar[type | None] = None
    former_names: ClassVar[tuple[str, ...]] = ()  # names before a rename (registry.current_name)
    description: ClassVar[str] = ""
    num_classes: ClassVar[int | None] = None
    class_names: ClassVar[tuple[str, ...] | None] = None
    # The splits :meth:`load` accepts; training reads ``train``. A source may offer more (``val``, ``test_day``).
    splits: ClassVar[tuple[str, ...]] = SPLITS

    def __init__(self, config: Any = None):
        self.config = config if config is not None or self.Config is None else self.Config()

    def load(self, split: str) -> Dataset:  # pragma: no cover - interface
        """The items of ``split`` (one of :attr:`splits`): a dataset of ``(image, target)``, each image a floating
        (C, H, W) tensor in [0, 1]."""
        raise NotImplementedError

    @classmethod
    def conformance_example(cls, workdir: pathlib.Path) -> dict[str, Any]:
        """Plain options (as a recipe's data section would give them, minus `name`) for a tiny instance whose
        `load(split)` works for every split in `cls.splits`, quickly (well under a second each) and offline;
        files it needs are written under `workdir` (an empty directory) in the source's published layout."""
        return {}


def check_split(split: str, where: str, splits: tuple[str, ...] = SPLITS) -> str:
    """``split`` when it is one of ``splits``; else ValueError naming it, ``where`` and the accepted ones."""
    if split not in splits:
        raise ValueError(f"unknown split {split!r} for {where}; expected one of {', '.join(splits)}")
    return split

_RENAMED = {"DataSource": "DomainDataset"}  # old name -> new name; the old one still imports, with a message


def __getattr__(name: str):
    return renamed_attribute(__name__, globals(), _RENAMED, name)
