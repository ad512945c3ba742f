"""Data sources of place recognition: one pass of a route (reference map or queries) per source.

A place recognition recipe names two sources, one per domain: the reference pass (``data.source``, e.g. RGB at
9 AM) and the query pass (``data.target``, e.g. thermal at 5 AM), each with its own ``pass_name`` (``pass`` is a
Python keyword, so the option is spelled ``pass_name``). :meth:`load` returns a :class:`PlaceImages` whose items
are ``(image, target)``: ``image`` float32 (C, H, W) in [0, 1] read by its mode
(:func:`domadapt.data.imageio.read_image`: 8-bit divided by 255, 16-bit by the source's ``depth`` rule), and
``target`` a dict ``{"position": [east_m, north_m], "frame": int, "name": str}``. ``target(i)`` gives the same
dict without reading the image, so the task can read every position first.

Splits: ``train`` holds the images the invariance learner trains on (unpaired; their positions are never used
by it), ``test`` the passes the task evaluates.

Layouts:

* ``vpr_folder``: the layout of Pittsburgh / Tokyo 24/7 style VPR benchmarks, ``<root>/<split_dir>/database/``
  and ``<root>/<split_dir>/queries/``, positions in the file names: fields split by ``@``, field 1 the UTM
  easting and field 2 the northing in metres (``@0585358.98@4477339.78@...@.jpg``). With ``layout: frames``,
  frame-aligned sequences (Partitioned Nordland's seasons, Alderley's day and night passes):
  ``<root>/<split_dir>/<pass_name>/`` of frame-numbered files, the frame the number in each name and the
  position ``(frame * frame_spacing, 0)``.
* ``csv_poses``: a CSV per pass, ``<root>/<csv>`` with the header ``filename,x,y`` (metres, any planar frame;
  an optional ``frame`` column), file names relative to ``root`` or to ``images_dir``.
* ``kaist_multispectral``: the KAIST multispectral sequences as the MDI paper used them (Han et al., ICRA 2020,
  Sec. V-A): RGB at 9 AM as reference, thermal at 5 AM as query, as CSV passes (``docs/place_data.md``).

Every pass is checked when it is loaded, before any training starts, from the files' headers only
(:func:`domadapt.data.imageio.image_header`): each file has a position, exists, and all files share one size,
channel count and bit depth. A failure is one :class:`~domadapt.errors.DataError` line naming the file.
"""

from __future__ import annotations

import csv
import math
import re
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from domadapt.plugin import (IMAGE_EXTENSIONS, DataError, DataSource, DepthNorm, ImageHeader, bounded, check_split,
                             image_header, list_images, read_image)

__all__ = ["PlaceImages", "VPRFolderSource", "CSVPosesSource", "KAISTSource", "parse_vpr_name",
           "parse_frame_name", "load_vpr_pass", "load_frame_pass", "load_csv_pass", "check_pass_headers",
           "VPR_PATTERN", "FRAME_PATTERN", "KAIST_COUNTS"]

VPR_PATTERN = "<anything>@<east m>@<north m>@<anything>.<ext> (e.g. @0585358.98@4477339.78@.jpg)"
FRAME_PATTERN = "<anything><frame number>.<ext> (e.g. 00001.png, 1.png, Image00001.jpg)"
_FRAME_NUMBER = re.compile(r"(\d+)(?!.*\d)")
CSV_COLUMNS = ("filename", "x", "y")

# The passes of the MDI paper's KAIST experiment (Han et al., ICRA 2020, Sec. V-A) and their image counts.
KAIST_COUNTS = {"rgb_9am": 1332, "thermal_5am": 3061}


class PlaceImages(Dataset):
    """One pass of a route: image files read on access, with a position per image.

    Attributes:
        folder: the pass folder (names are relative to it).
        paths: the image files, in pass order.
        positions: (N, 2) float64 east, north in metres.
        frames: (N,) int64 index of each image along the pass.
        names: each file's path relative to ``folder``.
        depth: the rule for images of more than 8 bits per sample.
        header: the size, channels and bit depth all files share (``None`` when sizes may differ).
        description: what this pass is (source, split, count).
    """

    def __init__(self, folder: Path, paths: list[Path], positions: np.ndarray, frames: np.ndarray,
                 names: list[str], depth: DepthNorm | None, header: ImageHeader | None, description: str = ""):
        if not (len(paths) == len(positions) == len(frames) == len(names)):
            raise ValueError(f"{len(paths)} paths, {len(positions)} positions, {len(frames)} frames, "
                             f"{len(names)} names")
        self.folder = folder
        self.paths = paths
        self.positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        self.frames = np.asarray(frames, dtype=np.int64)
        self.names = names
        self.depth = depth
        self.header = header
        self.description = description

    def __len__(self) -> int:
        return len(self.paths)

    def target(self, i: int) -> dict:
        """The target of item ``i`` without reading its image: ``{"position", "frame", "name"}``."""
        east, north = self.positions[i]
        return {"position": [float(east), float(north)], "frame": int(self.frames[i]), "name": self.names[i]}

    def __getitem__(self, i: int) -> tuple[torch.Tensor, dict]:
        return read_image(self.paths[i], self.depth), self.target(i)


def check_pass_headers(paths: list[Path], where: str, channels: int | None = None,
                       uniform_size: bool = True) -> ImageHeader | None:
    """Reads every file's header and checks that the pass is uniform.

    Args:
        paths: the image files of the pass.
        where: what the pass is, for messages (its folder or CSV).
        channels: the channel count every file must have; ``None`` accepts any count shared by all files.
        uniform_size: require one size for all files (false accepts mixed sizes; channels and bit depth must
            still agree).

    Returns:
        The header all files share (the first file's size when ``uniform_size`` is false), or ``None`` for an
        empty list.

    Raises:
        DataError: naming the first file whose size, channel count or bit depth differs from most files', or
            whose channel count is not ``channels``.
    """
    if not paths:
        return None
    headers = [image_header(p) for p in paths]

    def key(h: ImageHeader) -> tuple:
        return (h.width, h.height, h.channels, h.bits) if uniform_size else (h.channels, h.bits)

    counts = Counter(key(h) for h in headers)
    majority, n_major = counts.most_common(1)[0]
    major = next(h for h in headers if key(h) == majority)
    if channels is not None and major.channels != channels:
        odd = next(i for i, h in enumerate(headers) if h.channels != channels)
        raise DataError(f"{paths[odd]} has {headers[odd].channels} channel(s); this source expects channels: "
                        f"{channels} (set channels: null to accept any count the whole pass shares)")
    if len(counts) > 1:
        odd = next(i for i, h in enumerate(headers) if key(h) != majority)
        raise DataError(f"{paths[odd]} is {_describe(headers[odd])}, but most files of {where} "
                        f"({n_major} of {len(paths)}) are {_describe(major)}; a pass needs one size, channel "
                        f"count and bit depth" + ("" if not uniform_size else
                                                  " (uniform_size: false accepts mixed sizes)"))
    return major


def _describe(h: ImageHeader) -> str:
    return f"{h.width}x{h.height} px (width x height), {h.channels} channel(s), {h.bits}-bit"


# ----------------------------------------------------------------------------------------------- VPR folder


def parse_vpr_name(name: str) -> tuple[float, float] | None:
    """The (east, north) position in metres written in a VPR file name, or ``None`` when it has none.

    Fields are split by ``@``: field 1 is the easting, field 2 the northing, and a field must follow them
    (``@0585358.98@4477339.78@17@T@...@.jpg``, or ``00012@3.50@-1.25@.png``).
    """
    fields = Path(name).name.split("@")
    if len(fields) < 4:
        return None
    try:
        east, north = float(fields[1]), float(fields[2])
    except ValueError:
        return None
    if not (math.isfinite(east) and math.isfinite(north)):
        return None
    return east, north


def load_vpr_pass(folder: Path, depth: DepthNorm | None, what: str, hint: str, channels: int | None = None,
                  uniform_size: bool = True, description: str = "") -> PlaceImages:
    """One VPR pass folder (images anywhere below it, positions in their names) as :class:`PlaceImages`.

    Frames are the files' indexes in name order: the layout stores no capture order, and names that begin with a
    zero-padded frame number (as the synthetic route's do) sort in capture order.

    Args:
        folder: the pass folder (``<root>/<split_dir>/database``).
        depth: the rule for images of more than 8 bits per sample.
        what: what belongs there, for messages (``"database images of the test split"``).
        hint: which options move the folder, for messages (``"set root / test_dir"``).
        channels, uniform_size: as :func:`check_pass_headers`.
        description: the dataset's description.

    Raises:
        DataError: when the folder is missing or empty, a name holds no position, or the files differ in size,
            channels or bit depth.
    """
    if not folder.is_dir():
        raise DataError(f"VPR pass folder {folder} does not exist; put the {what} under {folder} "
                        f"(names {VPR_PATTERN}) or {hint}")
    paths = list_images(folder)
    if not paths:
        raise DataError(f"no images ({', '.join(IMAGE_EXTENSIONS)}) under {folder}; put the {what} there "
                        f"(names {VPR_PATTERN}) or {hint}")
    names = [p.relative_to(folder).as_posix() for p in paths]
    positions = []
    for path, name in zip(paths, names):
        pos = parse_vpr_name(name)
        if pos is None:
            raise DataError(f"{path}: no position in the file name {Path(name).name!r}; expected {VPR_PATTERN}")
        positions.append(pos)
    header = check_pass_headers(paths, str(folder), channels, uniform_size)
    return PlaceImages(folder, paths, np.array(positions), np.arange(len(paths)), names, depth, header,
                       description)


def parse_frame_name(name: str) -> int | None:
    """The frame number of a frame-numbered file: the last run of digits in its name without the extension
    (``00042.png`` -> 42, ``Image00042.jpg`` -> 42), or ``None`` when it has none."""
    m = _FRAME_NUMBER.search(Path(name).stem)
    return int(m.group(1)) if m else None


def load_frame_pass(folder: Path, depth: DepthNorm | None, what: str, hint: str, spacing: float = 1.0,
                    channels: int | None = None, uniform_size: bool = True, description: str = "") -> PlaceImages:
    """One folder of frame-numbered images (a frame-aligned sequence: Partitioned Nordland, Alderley) as
    :class:`PlaceImages`, in frame order.

    The frame of an image is the number in its file name (:func:`parse_frame_name`), its position
    ``(frame * spacing, 0)``: the passes of such a dataset are frame-aligned (frame ``i`` of every pass is the same
    place), so distances along the route are counted in frames (times ``spacing``).

    Raises:
        DataError: when the folder is missing or empty, a name holds no number, two files share a frame, or the
            files differ in size, channels or bit depth.
    """
    if not folder.is_dir():
        raise DataError(f"pass folder {folder} does not exist; put the {what} there as frame-numbered files "
                        f"({FRAME_PATTERN}; docs/place_data.md), or {hint}")
    paths = list_images(folder)
    if not paths:
        raise DataError(f"no images ({', '.join(IMAGE_EXTENSIONS)}) under {folder}; put the {what} there "
                        f"(frame-numbered files, {FRAME_PATTERN}) or {hint}")
    frames: dict[int, Path] = {}
    for path in paths:
        frame = parse_frame_name(path.name)
        if frame is None:
            raise DataError(f"{path}: no frame number in the file name {path.name!r}; expected {FRAME_PATTERN}")
        if frame in frames:
            raise DataError(f"{path} and {frames[frame]} both hold frame {frame}; a pass holds each frame once")
        frames[frame] = path
    order = sorted(frames)
    paths = [frames[f] for f in order]
    names = [p.relative_to(folder).as_posix() for p in paths]
    positions = np.stack([np.asarray(order, dtype=np.float64) * spacing, np.zeros(len(order))], axis=1)
    header = check_pass_headers(paths, str(folder), channels, uniform_size)
    return PlaceImages(folder, paths, positions, np.asarray(order, dtype=np.int64), names, depth, header,
                       description)


class VPRFolderSource(DataSource):
    """One pass (``database`` or ``queries``) of a VPR benchmark in its published folder layout, or one pass of a
    frame-aligned sequence (``layout: frames``).

    ``<root>/<train_dir>/<pass_name>/`` is the train split, ``<root>/<test_dir>/<pass_name>/`` the test split
    (a null ``train_dir`` / ``test_dir`` is the root itself). Layouts:

    * ``vpr`` (default): positions come from the file names, fields split by ``@``: field 1 east, field 2 north,
      in metres (Pittsburgh 250k, Tokyo 24/7); ``pass_name`` is ``database`` or ``queries``.
    * ``frames``: frame-numbered files (Partitioned Nordland: ``Dataset_images/test/spring_images_test/``;
      Alderley: ``Partitioned_Alderley/test/FRAMESA/``). ``pass_name`` is the pass folder's name, ``{split}``
      in it replaced by the split (``spring_images_{split}``); an item's ``frame`` is the number in its file
      name and its position ``(frame * frame_spacing, 0)``, so metre thresholds count frames (times
      ``frame_spacing``). Use it with the task's ``frames_aligned: true``.
    """

    @dataclass
    class Config:
        """Options of the VPR folder source.

        Attributes:
            root: the dataset folder (``~`` is expanded).
            pass_name: which pass this domain is: ``database`` (the reference map) or ``queries``; with
                ``layout: frames`` the pass folder's name, ``{split}`` standing for ``train`` / ``test``.
            train_dir: the train split's folder under ``root``; null: ``root`` itself.
            test_dir: the test split's folder under ``root``; null: ``root`` itself.
            depth: how images of more than 8 bits per sample are brought to [0, 1].
            channels: the channel count every image must have (1 grey, 3 colour); null accepts any count the
                whole pass shares.
            uniform_size: require one image size across the pass; false accepts mixed sizes (the recipe must
                then resize).
            layout: ``vpr`` (null: positions in the names) or ``frames`` (frame-numbered files).
            frame_spacing: ``layout: frames`` only: the position units per frame (null: 1, positions in frames).
            label: the pass's name in tables; null: ``pass_name`` (without ``_{split}``).
        """

        root: str = "."
        pass_name: str = "database"
        train_dir: str | None = "train"
        test_dir: str | None = "test"
        depth: DepthNorm = field(default_factory=DepthNorm)
        channels: int | None = bounded(None, min=1, max=4)
        uniform_size: bool = True
        layout: Literal["vpr", "frames"] | None = None
        frame_spacing: float | None = bounded(None, min=0.0, min_exclusive=True)
        label: str | None = None

        def check(self) -> None:
            if self.layout != "frames":
                if self.pass_name not in ("database", "queries"):
                    raise ValueError(f"pass_name {self.pass_name!r} is not accepted; expected 'database' or "
                                     f"'queries' (layout: frames takes the name of any pass folder)")
                if self.frame_spacing is not None:
                    raise ValueError("frame_spacing is for layout: frames (positions in the file names need none)")
            elif not self.pass_name or "/" in self.pass_name.replace("{split}", ""):
                raise ValueError(f"pass_name {self.pass_name!r}: expected the name of one folder (e.g. "
                                 f"spring_images_{{split}} or FRAMESA)")

    description = ("a VPR benchmark pass from a local folder (positions in the file names, @east@north@), or a "
                   "frame-aligned pass of frame-numbered files (layout: frames; Nordland, Alderley)")

    @property
    def short_name(self) -> str:
        """The pass's name in tables."""
        c = self.config
        if c.label:
            return c.label
        return c.pass_name.replace("_{split}", "").replace("{split}", "") or c.pass_name

    def pass_folder(self, split: str) -> Path:
        """The folder of this source's pass in ``split``."""
        sub = self.config.train_dir if split == "train" else self.config.test_dir
        root = Path(self.config.root).expanduser()
        return (root / sub if sub else root) / self.config.pass_name.replace("{split}", split)

    def load(self, split: str) -> PlaceImages:
        check_split(split, "the vpr_folder source")
        c = self.config
        folder = self.pass_folder(split)
        if c.layout == "frames":
            return load_frame_pass(folder, c.depth, f"{split} images of pass {self.short_name!r}",
                                   f"set root / {split}_dir / pass_name",
                                   1.0 if c.frame_spacing is None else c.frame_spacing, c.channels,
                                   c.uniform_size, f"frame-aligned pass {self.short_name!r} ({split}) from "
                                   f"{folder}")
        return load_vpr_pass(folder, c.depth, f"{c.pass_name} images of the {split} split",
                             f"set root / {split}_dir", c.channels, c.uniform_size,
                             f"VPR pass {c.pass_name!r} ({split}) from {folder}")

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """A database pass of 8 flat 16x12 RGB PNGs per split, ``<workdir>/<split>/database/<i>@<east>@<north>@.png``
        (a reference every 10 m)."""
        from .examples import write_png

        for split in ("train", "test"):
            for i in range(8):
                write_png(workdir / split / "database" / f"{i:03d}@{585000 + 10 * i:.2f}@4477000.00@.png",
                          value=20 + 25 * i)
        return {"root": str(workdir)}


# ------------------------------------------------------------------------------------------------ CSV poses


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


class CSVPosesSource(DataSource):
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


class KAISTSource(CSVPosesSource):
    """The KAIST multispectral passes of the MDI paper (Han et al., ICRA 2020, Sec. V-A), as CSV passes.

    ``pass_name: rgb_9am`` is the reference map (RGB captured at 9 AM, 1,332 images in the paper) and
    ``thermal_5am`` the queries (thermal captured at 5 AM, 3,061 images), on the same campus route. The
    sequences and their GPS come from the KAIST multispectral day/night data (``docs/place_data.md`` says how
    to turn them into ``rgb_0900.csv`` / ``thermal_0500.csv``: latitude/longitude to UTM metres). The test pass's
    count is checked against the paper's (``count_check``).
    """

    @dataclass
    class Config:
        """Options of the KAIST source.

        Attributes:
            root: the prepared folder holding the CSVs (``~`` is expanded).
            pass_name: ``rgb_9am`` (reference) or ``thermal_5am`` (queries).
            rgb_csv: the CSV of the 9 AM RGB pass (test split).
            thermal_csv: the CSV of the 5 AM thermal pass (test split).
            train_rgb_csv: the CSV the RGB domain trains on; null: the test pass's images.
            train_thermal_csv: the CSV the thermal domain trains on; null: the test pass's images.
            images_dir: the folder under ``root`` the file names are relative to; null: ``root``.
            depth: how 16-bit thermal files are brought to [0, 1] (8-bit files are divided by 255); the default
                stretches each frame between its 1st and 99th percentile, the usual display of thermal frames.
            count_check: compare the test pass's count with the paper's: ``warn``, ``error`` or ``off``.
            channels: the channel count every image must have; null accepts any count the whole pass shares.
            uniform_size: require one image size across the pass.
        """

        root: str = "~/datasets/kaist_mdi"
        pass_name: Literal["rgb_9am", "thermal_5am"] = "rgb_9am"
        rgb_csv: str = "rgb_0900.csv"
        thermal_csv: str = "thermal_0500.csv"
        train_rgb_csv: str | None = None
        train_thermal_csv: str | None = None
        images_dir: str | None = None
        depth: DepthNorm = field(default_factory=lambda: DepthNorm(rule="percentile"))
        count_check: Literal["warn", "error", "off"] = "warn"
        channels: int | None = bounded(None, min=1, max=4)
        uniform_size: bool = True

    description = ("KAIST multispectral campus passes as in MDI (Han et al., ICRA 2020): RGB at 9 AM as reference "
                   "(1,332 images), thermal at 5 AM as queries (3,061 images), prepared locally as CSV poses")

    @property
    def short_name(self) -> str:
        """The pass's name in tables."""
        return {"rgb_9am": "KAIST RGB 9 AM", "thermal_5am": "KAIST thermal 5 AM"}[self.config.pass_name]

    def _csv_for(self, split: str) -> tuple[str, str]:
        c = self.config
        kind = "rgb" if c.pass_name == "rgb_9am" else "thermal"
        train = getattr(c, f"train_{kind}_csv")
        if split == "train" and train is not None:
            return train, f"train_{kind}_csv"
        return getattr(c, f"{kind}_csv"), f"{kind}_csv"

    def load(self, split: str) -> PlaceImages:
        check_split(split, "the kaist_multispectral source")
        ds = self._load_csv(split, f"KAIST {self.config.pass_name}")
        expected = KAIST_COUNTS[self.config.pass_name]
        csv_name, option = self._csv_for(split)
        if not option.startswith("train") and len(ds) != expected and self.config.count_check != "off":
            msg = (f"{Path(self.config.root).expanduser() / csv_name} lists {len(ds)} images; the MDI paper's "
                   f"{self.config.pass_name} pass has {expected} (count_check: off silences this, error makes it "
                   f"an error)")
            if self.config.count_check == "error":
                raise DataError(msg)
            warnings.warn(msg, stacklevel=2)
        return ds

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """The two prepared CSVs of ``docs/place_data.md`` with 8 rows each (``filename,x,y,frame``):
        ``rgb_0900.csv`` of flat 16x12 RGB PNGs under ``AM09/``, ``thermal_0500.csv`` of 8-bit grey ones under
        ``AM05/``; the count check is off (the paper's passes hold thousands)."""
        from .examples import write_numbered_csv_pass

        write_numbered_csv_pass(workdir, "rgb_0900.csv", "AM09/image/v_V000__I{:05d}.png", frame=True)
        write_numbered_csv_pass(workdir, "thermal_0500.csv", "AM05/image/v_V000__I{:05d}.png", frame=True, mode="L")
        return {"root": str(workdir), "pass_name": "rgb_9am", "count_check": "off"}

