"""One pass of a route as a dataset, and the check every pass gets when it is loaded.

A place recognition source's :meth:`load` returns a :class:`PlaceImages`: the pass's image files, read on access,
with a position, a frame and a name per image. :func:`check_pass_headers` reads the files' headers only
(:func:`domadapt.data.imageio.image_header`) and requires one size, channel count and bit depth across the pass.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from domadapt.plugin import DataError, DepthNorm, ImageHeader, image_header, read_image

__all__ = ["PlaceImages", "check_pass_headers"]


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
