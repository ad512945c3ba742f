"""The ``vpr_folder`` source: a pass of a VPR benchmark in its published folder layout, or of a frame-aligned
sequence.

With the default layout (Pittsburgh / Tokyo 24/7 style benchmarks) a pass is ``<root>/<split_dir>/database/`` or
``<root>/<split_dir>/queries/`` and each image's position is written in its file name (:func:`parse_vpr_name`).
With ``layout: frames`` (Partitioned Nordland's seasons, Alderley's day and night passes) a pass is a folder of
frame-numbered files (:func:`parse_frame_name`), each at ``(frame * frame_spacing, 0)``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from domadapt.plugin import IMAGE_EXTENSIONS, DataError, DomainDataset, DepthNorm, bounded, check_split, list_images

from .data_pass import PlaceImages, check_pass_headers

__all__ = ["VPRFolderDataset", "parse_vpr_name", "parse_frame_name", "load_vpr_pass", "load_frame_pass",
           "VPR_PATTERN", "FRAME_PATTERN"]

VPR_PATTERN = "<anything>@<east m>@<north m>@<anything>.<ext> (e.g. @0585358.98@4477339.78@.jpg)"
FRAME_PATTERN = "<anything><frame number>.<ext> (e.g. 00001.png, 1.png, Image00001.jpg)"
_FRAME_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def _pass_images(folder: Path, missing: str, what: str, naming: str, hint: str) -> list[Path]:
    """The image files below a pass folder, sorted by path (:func:`domadapt.data.imageio.list_images`).

    Raises:
        DataError: ``missing`` when the folder does not exist; when it holds no image, a line saying to put the
            ``what`` there (``naming``: how their files are named) or ``hint``.
    """
    if not folder.is_dir():
        raise DataError(missing)
    paths = list_images(folder)
    if not paths:
        raise DataError(f"no images ({', '.join(IMAGE_EXTENSIONS)}) under {folder}; put the {what} there "
                        f"({naming}) or {hint}")
    return paths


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
    paths = _pass_images(folder, f"VPR pass folder {folder} does not exist; put the {what} under {folder} "
                                 f"(names {VPR_PATTERN}) or {hint}", what, f"names {VPR_PATTERN}", hint)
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
    paths = _pass_images(folder, f"pass folder {folder} does not exist; put the {what} there as frame-numbered "
                                 f"files ({FRAME_PATTERN}; docs/place_data.md), or {hint}", what,
                         f"frame-numbered files, {FRAME_PATTERN}", hint)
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


class VPRFolderDataset(DomainDataset):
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
