"""The ``csv_poses`` source: a pass of a route listed in a CSV of file names and positions.

``<root>/<csv>`` has the header ``filename,x,y`` (metres in any planar frame; an optional ``frame`` column), the
file names relative to ``root`` or to ``images_dir``. :func:`load_csv_pass` reads such a CSV; the
``kaist_multispectral`` source reads its passes with it too.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from domadapt.plugin import DataError, DomainDataset, DepthNorm, bounded, check_split

from .data_pass import PlaceImages, check_pass_headers

__all__ = ["CSVPosesDataset", "load_csv_pass"]

CSV_COLUMNS = ("filename", "x", "y")


def _number(value: str | None, column: str, csv_path: Path, line: int) -> float:
    try:
        x = float(value) if value is not None else math.nan
    except ValueError:
        x = math.nan
    if not math.isfinite(x):
        shown = "missing" if value is None else repr(value)
        raise DataError(f"{csv_path}: line {line}: {column} is {shown}; expected a finite number of metres")
    return x


def load_csv_pass(csv_path: Path, images_root: Path, depth: DepthNorm | None, hint: str,
                  channels: int | None = None, uniform_size: bool = True, description: str = "") -> PlaceImages:
    """One pass listed in a CSV (header ``filename,x,y``, optional ``frame``) as :class:`PlaceImages`.

    Columns other than these are ignored (latitude, time stamps). Without a ``frame`` column an image's frame is
    its row index (0-based). Rows keep the CSV's order.

    Args:
        csv_path: the CSV file.
        images_root: the folder the ``filename`` column is relative to.
        depth: the rule for images of more than 8 bits per sample.
        hint: which options move the CSV, for messages (``"set root / test_csv"``).
        channels, uniform_size: as :func:`check_pass_headers`.
        description: the dataset's description.

    Raises:
        DataError: when the CSV is missing, lacks a needed column, lists no image, holds a bad number, names a
            missing file (with its line), or the files differ in size, channels or bit depth.
    """
    if not csv_path.is_file():
        raise DataError(f"poses CSV {csv_path} does not exist; write the pass's images there as rows "
                        f"filename,x,y (metres) or {hint}")
    with open(csv_path, newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise DataError(f"poses CSV {csv_path} is empty; expected a header filename,x,y (optional frame)")
        columns = [h.strip().lower() for h in header]
        missing = [c for c in CSV_COLUMNS if c not in columns]
        if missing:
            raise DataError(f"poses CSV {csv_path} has columns {','.join(columns)} but lacks "
                            f"{', '.join(missing)}; it needs filename, x, y (metres) and optionally frame")
        col = {c: columns.index(c) for c in (*CSV_COLUMNS, "frame") if c in columns}
        paths, names, positions, frames = [], [], [], []
        for row in reader:
            if not any(cell.strip() for cell in row):
                continue
            line = reader.line_num

            def cell(name: str) -> str | None:
                i = col[name]
                return row[i].strip() if i < len(row) else None

            name = cell("filename") or ""
            path = images_root / name
            if not name or not path.is_file():
                raise DataError(f"{csv_path}: line {line}: image {name!r} not found (looked for {path})")
            positions.append((_number(cell("x"), "x", csv_path, line), _number(cell("y"), "y", csv_path, line)))
            if "frame" in col:
                raw = cell("frame")
                try:
                    frames.append(int(raw or ""))
                except ValueError:
                    raise DataError(f"{csv_path}: line {line}: frame is {raw!r}; expected an integer") from None
            else:
                frames.append(len(frames))
            paths.append(path)
            names.append(name)
    if not paths:
        raise DataError(f"poses CSV {csv_path} lists no images (only its header); add rows filename,x,y")
    header_ = check_pass_headers(paths, str(csv_path), channels, uniform_size)
    return PlaceImages(images_root, paths, np.array(positions), np.array(frames), names, depth, header_,
                       description)


class CSVPosesDataset(DomainDataset):
    """One pass of a route listed in a CSV: ``<root>/<csv>`` with rows ``filename,x,y`` (metres; optional frame).

    ``x`` / ``y`` are east / north in metres in any planar frame shared by the reference and query passes (UTM,
    or a local frame). File names are relative to ``root``, or to ``<root>/<images_dir>``. With ``train_csv``
    null, the train split (what the invariance learner trains on, unpaired) is the test pass's own images.
    """

    @dataclass
    class Config:
        """Options of the CSV poses source.

        Attributes:
            root: the dataset folder (``~`` is expanded); CSV paths are relative to it.
            train_csv: the CSV of the train split's pass; null: the train split uses the ``test_csv`` pass's
                images (the invariance learner never reads positions, but it then trains on the evaluated
                images).
            test_csv: the CSV of the evaluated pass.
            images_dir: the folder under ``root`` the file names are relative to; null: ``root``.
            depth: how images of more than 8 bits per sample are brought to [0, 1].
            channels: the channel count every image must have; null accepts any count the whole pass shares.
            uniform_size: require one image size across the pass.
        """

        root: str = "."
        train_csv: str | None = None
        test_csv: str = "poses.csv"
        images_dir: str | None = None
        depth: DepthNorm = field(default_factory=DepthNorm)
        channels: int | None = bounded(None, min=1, max=4)
        uniform_size: bool = True

    description = "a route pass listed in a local CSV (filename,x,y in metres)"

    def _csv_for(self, split: str) -> tuple[str, str]:
        """The CSV of ``split`` and the option that names it."""
        c = self.config
        if split == "train" and c.train_csv is not None:
            return c.train_csv, "train_csv"
        return c.test_csv, "test_csv"

    def _load_csv(self, split: str, label: str) -> PlaceImages:
        c = self.config
        name, option = self._csv_for(split)
        note = f" (train split: the test pass's images, since train_{option.removeprefix('test_')} is null)" \
            if split == "train" and not option.startswith("train") else ""
        root = Path(c.root).expanduser()
        csv_path = root / name
        images_root = root / c.images_dir if c.images_dir else root
        return load_csv_pass(csv_path, images_root, c.depth, f"set root / {option}", c.channels, c.uniform_size,
                             f"{label} ({split}) from {csv_path}{note}")

    def load(self, split: str) -> PlaceImages:
        check_split(split, "the csv_poses source")
        return self._load_csv(split, "CSV pass")

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """``<workdir>/train.csv`` and ``poses.csv`` (``filename,x,y``), 8 rows each, naming flat 16x12 RGB PNGs
        under ``<workdir>/images/``."""
        from .examples import write_numbered_csv_pass

        return {"root": str(workdir),
                "train_csv": write_numbered_csv_pass(workdir, "train.csv", "images/train_{:02d}.png"),
                "test_csv": write_numbered_csv_pass(workdir, "poses.csv", "images/test_{:02d}.png")}
