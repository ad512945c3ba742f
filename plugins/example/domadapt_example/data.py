"""``folder_pair_csv``: one domain as a folder of images with a ``labels.csv`` that gives each file its label and split.

The layout of one domain (a recipe names one such folder for ``data.source`` and one for ``data.target``, hence
a folder *pair*)::

    ROOT/
      labels.csv          file,label,split   (a header row, then one row per image)
      images/0001.png     any image file domadapt reads (PNG, JPEG, TIFF, 16-bit thermal, ...)
      ...

* ``file``: the image's path relative to ``ROOT`` (sub-folders allowed);
* ``label``: an integer class id (0, 1, ...), or a class name; names get ids in sorted order (or in the order of
  the source's ``classes`` option), ids and names are not mixed unless ``classes`` is given; an empty label (or
  ``-1``) marks an unlabelled image;
* ``split``: ``train`` or ``test``.

The columns may come in any order; other columns are ignored. Every row is checked when the source is first used:
a missing image, a malformed row, an unknown split or label stops with one :class:`~domadapt.errors.DataError`
naming the CSV file and the line.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import Dataset

from domadapt.plugin import SPLITS, DataError, DomainDataset, DepthNorm, read_image

__all__ = ["FolderCSVDataset", "LabelledImageFiles", "COLUMNS"]

COLUMNS = ("file", "label", "split")
_INTEGER = re.compile(r"[+-]?\d+")
_DEMO_HINT = "python -m domadapt_example.make_demo_data DIR writes a demo folder pair"


class LabelledImageFiles(Dataset):
    """Image files read on access, each with its integer label (``-1``: unlabelled)."""

    def __init__(self, paths: list[Path], labels: list[int], depth: DepthNorm | None = None):
        if len(paths) != len(labels):
            raise ValueError(f"{len(paths)} paths but {len(labels)} labels")
        self.paths = paths
        self.labels = labels
        self.depth = depth

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, int]:
        return read_image(self.paths[i], self.depth), self.labels[i]

    def target(self, i: int) -> int:
        """The ``i``-th label, without reading the image."""
        return self.labels[i]


@dataclass
class _Table:
    rows: dict[str, tuple[list[Path], list[int]]]
    num_classes: int | None
    class_names: tuple[str, ...] | None


class FolderCSVDataset(DomainDataset):
    """Labelled images of one domain: a folder and its ``labels.csv`` of ``file,label,split`` rows."""

    description = "labelled images from a local folder, listed in a labels.csv of file,label,split rows"

    @dataclass
    class Config:
        """Options of ``folder_pair_csv``.

        Attributes:
            root: the domain's folder.
            labels: the CSV file, relative to ``root``.
            classes: class names in id order; when given, names map to their place in this list, integer ids
                must be below its length, and it fixes ``num_classes`` (give both domains the same list when one
                lacks a class). Empty: ids as written, names in sorted order.
            depth: how images of more than 8 bits per sample are brought to [0, 1] (8-bit: divided by 255).
        """

        root: str = "."
        labels: str = "labels.csv"
        classes: list[str] = field(default_factory=list)
        depth: DepthNorm = field(default_factory=DepthNorm)

        def check(self) -> None:
            if not self.labels.strip():
                raise ValueError("labels is empty; expected the CSV file's name, e.g. labels.csv")
            seen: set[str] = set()
            for name in self.classes:
                if not name.strip() or _INTEGER.fullmatch(name.strip()):
                    raise ValueError(f"classes: {name!r} is not a class name (empty, or an integer, which is an "
                                     f"id already)")
                if name in seen:
                    raise ValueError(f"classes: {name!r} is listed twice")
                seen.add(name)

    def __init__(self, config=None):
        super().__init__(config)
        self._table: _Table | None = None

    # ---- what the tasks read ------------------------------------------------------------------------------------

    @property
    def root(self) -> Path:
        return Path(self.config.root).expanduser()

    @property
    def csv_path(self) -> Path:
        return self.root / self.config.labels

    @property
    def short_name(self) -> str:
        """The folder's name, for tables (``A -> B``)."""
        return self.root.resolve().name or str(self.root)

    @property
    def num_classes(self) -> int | None:  # type: ignore[override]
        """Classes: ``len(classes)``; else the distinct names, or the largest integer id + 1 (reads the CSV)."""
        return self.table().num_classes

    @property
    def class_names(self) -> tuple[str, ...] | None:  # type: ignore[override]
        """The names of the class ids, when the CSV uses names or ``classes`` is given; else ``None``."""
        return self.table().class_names

    def load(self, split: str) -> LabelledImageFiles:
        if split not in self.splits:
            raise DataError(f"unknown split {split!r} for folder_pair_csv ({self.csv_path}); expected one of "
                            f"{', '.join(self.splits)}")
        paths, labels = self.table().rows[split]
        if not paths:
            raise DataError(f"{self.csv_path} has no rows of split {split!r}; give some images the split "
                            f"{split!r} in its split column")
        return LabelledImageFiles(paths, labels, self.config.depth)

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """Domain ``A`` of the demo pair (``make_demo_data``) written under ``workdir``: 10 train and 10 test 16x16
        grey digits from scikit-learn's optdigits, with their ``labels.csv``."""
        from .make_demo_data import write_pair

        domain_a, _ = write_pair(workdir, train=10, test=10, size=16)
        return {"root": str(domain_a)}

    # ---- reading the CSV ----------------------------------------------------------------------------------------

    def table(self) -> _Table:
        """Every row of the CSV, checked, by split (read once)."""
        if self._table is None:
            self._table = self._read()
        return self._table

    def _read(self) -> _Table:
        root, path = self.root, self.csv_path
        if not root.is_dir():
            raise DataError(f"folder_pair_csv: {root} is not a folder; put the domain's images and its "
                            f"{self.config.labels} there or set root ({_DEMO_HINT})")
        if not path.is_file():
            raise DataError(f"folder_pair_csv: no {self.config.labels} in {root}; it lists the images as rows of "
                            f"{','.join(COLUMNS)} after a header row ({_DEMO_HINT})")
        try:
            with path.open(newline="", encoding="utf-8-sig") as fh:
                return self._parse(csv.reader(fh), root, path)
        except UnicodeDecodeError as exc:
            raise DataError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
        except csv.Error as exc:
            raise DataError(f"{path}: not a readable CSV file: {exc}") from None

    def _parse(self, reader, root: Path, path: Path) -> _Table:
        def fail(line: int, message: str) -> DataError:
            return DataError(f"{path}:{line}: {message}")

        header = next(reader, None)
        if header is None:
            raise fail(1, f"the file is empty; expected a header row {','.join(COLUMNS)}")
        names = [h.strip().lower() for h in header]
        missing = [c for c in COLUMNS if c not in names]
        twice = sorted({c for c in COLUMNS if names.count(c) > 1})
        if missing or twice:
            problem = (f"lacks the column(s) {', '.join(missing)}" if missing
                       else f"names the column(s) {', '.join(twice)} twice")
            raise fail(reader.line_num, f"the header {','.join(header)!r} {problem}; expected the columns "
                                        f"{', '.join(COLUMNS)} (in any order; other columns are ignored)")
        col = {c: names.index(c) for c in COLUMNS}

        classes = list(self.config.classes)
        seen: dict[str, int] = {}           # file -> the line that listed it
        raw: list[tuple[int, str, Path, str]] = []   # (line, split, path, label text)
        first_id = first_name = None         # the first line with an integer id / a class name
        line = reader.line_num
        for row in reader:
            start, line = line + 1, reader.line_num
            if not any(cell.strip() for cell in row):
                continue                      # a blank line
            if len(row) != len(header):
                raise fail(start, f"{len(row)} field(s) but the header has {len(header)}; expected "
                                  f"{','.join(header)}")
            file, label, split = (row[col[c]].strip() for c in COLUMNS)
            if not file:
                raise fail(start, "the file field is empty")
            if split not in SPLITS:
                raise fail(start, f"unknown split {split!r} for {file!r}; expected one of {', '.join(SPLITS)}")
            if file in seen:
                raise fail(start, f"{file!r} is listed already on line {seen[file]}; each image has one row")
            seen[file] = start
            image = root / file
            if not image.is_file():
                raise fail(start, f"image {file!r} not found (looked for {image})")
            if _INTEGER.fullmatch(label):
                if int(label) < -1:
                    raise fail(start, f"label {label!r} of {file!r} is not a class id (0, 1, ...; -1 or empty "
                                      f"for an unlabelled image)")
                if int(label) >= 0:
                    first_id = first_id or start
                    if classes and int(label) >= len(classes):
                        raise fail(start, f"label {label} of {file!r} is not below the {len(classes)} classes "
                                          f"of the classes option")
            elif label:
                first_name = first_name or start
                if classes and label not in classes:
                    raise fail(start, f"label {label!r} of {file!r} is not one of the classes option's "
                                      f"{', '.join(classes)}")
            if not classes and first_id and first_name:
                other = first_id if first_name == start else first_name
                raise fail(start, f"label {label!r} of {file!r} mixes class ids and names (line {other} has "
                                  f"the other kind); use one kind, or list the names in the classes option")
            raw.append((start, split, image, label))

        if classes:
            ids = {name: i for i, name in enumerate(classes)}
            num_classes, class_names = len(classes), tuple(classes)
        elif first_name:
            class_names = tuple(sorted({label for *_, label in raw if label and not _INTEGER.fullmatch(label)}))
            ids = {name: i for i, name in enumerate(class_names)}
            num_classes = len(class_names)
        else:
            ids, class_names = {}, None
            labelled = [int(label) for *_, label in raw if label]
            num_classes = max(labelled) + 1 if labelled and max(labelled) >= 0 else None
        rows: dict[str, tuple[list[Path], list[int]]] = {s: ([], []) for s in SPLITS}
        for _, split, image, label in raw:
            target = -1 if not label else int(label) if _INTEGER.fullmatch(label) else ids[label]
            rows[split][0].append(image)
            rows[split][1].append(target)
        return _Table(rows, num_classes, class_names)
