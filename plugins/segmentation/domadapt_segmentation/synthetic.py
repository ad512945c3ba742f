"""Synthetic driving scenes: a stand-in for the MFNet dataset that runs offline, not real sensor data.

Each scene is a perspective road view from a car's roof, labelled with MFNet's nine classes
(:data:`~domadapt_segmentation.data.CLASS_NAMES`) and rendered twice from the same geometry: as an RGB photograph
and as a thermal-like image, by day or by night. Nothing is written to disk; a scene is rendered on access from
``(seed, split, index)`` with numpy and OpenCV, so the same options always give the same images.

Where its parts are:

* the world and its layout: :mod:`.driving_scene` (the camera and the part-id map), :mod:`.driving_background`
  (sky, road, kerbs, bumps, facades, guardrails) and :mod:`.driving_objects` (cars, people, bikes, cones, car
  stops, clutter);
* the renderings: :mod:`.driving_rgb` (by day and by night) and :mod:`.driving_thermal` (temperatures and the
  microbolometer), sharing the pixel helpers of :mod:`.driving_image`;
* here: which scenes are by night, :func:`render_scene` and the source, :class:`SyntheticDrivingDataset`.

The two renderings share every edge and shape but not their intensities (a black car is dark in RGB and bright
in thermal, the bright sky is the darkest thing in thermal), so a segmenter trained on RGB does poorly on raw
thermal frames. ``rgbt`` stacks both, R, G, B then thermal, like an MFNet PNG.

Splits: ``train`` and ``val`` mix day and night scenes (a scene is by night with probability 0.48, as about half
of MFNet is), ``test`` alternates day (even indexes) and night (odd indexes); ``test_day`` and ``test_night`` are
those two halves of ``test``, the very same scenes. Scenes of different splits never coincide: each is seeded from
``(seed, split, index)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import torch
from torch.utils.data import Dataset

from domadapt.plugin import DomainDataset, bounded, check_split

from .data import CLASS_NAMES, NUM_CLASSES, SPLITS, Modality, check_modality
from .driving_rgb import render_rgb
from .driving_scene import _Layout
from .driving_thermal import ThermalWorld, render_thermal

__all__ = ["SyntheticDrivingDataset", "SyntheticDrivingScenes", "Scene", "render_scene", "render_mask",
           "scene_is_night", "DESCRIPTION", "NIGHT_SHARE"]

Version = Literal["v1", "v2", "v3", "v4"]
VERSIONS: tuple[str, ...] = get_args(Version)
V1_FOV = (64.0, 71.1)  # version v1's horizontal fields of view, degrees: a focal length of 0.8-0.7 image widths
V2_FOV = (40.0, 46.0)  # version v2's (and v3's), drawn uniformly
V3_SENSOR_SCALE = 0.5  # version v3's (and v4's) thermal sensor: half the image's pixels a side (MFNet: 320 x 240)
V4_WORLD = ThermalWorld()  # version v4's crossover, clutter, haze and sensor noise (driving_thermal.ThermalWorld)
_WORLD_OPTIONS = ("crossover", "clutter", "haze", "sensor_noise")  # v4's options, ThermalWorld's fields in order
DESCRIPTION = "synthetic driving scenes (a stand-in for the MFNet dataset, not real sensor data)"
NIGHT_SHARE = 0.48  # the share of night scenes in train / val (MFNet: 749 of 1,569)

_SPLIT_CODES = {"train": 1, "val": 2, "test": 3}


def scene_is_night(seed: int, split: str, index: int) -> bool:
    """Whether scene ``index`` of ``split`` (``train``, ``val`` or ``test``) is by night."""
    if split == "test":
        return index % 2 == 1
    return bool(np.random.default_rng([seed, _SPLIT_CODES[split], index, 9]).random() < NIGHT_SHARE)


@dataclass
class Scene:
    """One rendered scene: ``rgb`` (3, H, W) and ``thermal`` (1, H, W) float32 in [0, 1] (``None`` when not
    rendered), ``mask`` (H, W) uint8 class ids, and whether it is by night."""

    mask: np.ndarray
    night: bool
    rgb: np.ndarray | None = None
    thermal: np.ndarray | None = None


def _rngs(seed: int, split: str, index: int):
    base = [int(seed), _SPLIT_CODES[split], int(index)]
    return (np.random.default_rng(base + [0]), np.random.default_rng(base + [1]), np.random.default_rng(base + [2]))


def _world_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """Version v4's own stream for its thermal additions (so the streams v1-v3 read are unchanged)."""
    return np.random.default_rng([int(seed), _SPLIT_CODES[split], int(index), 3])


def render_scene(seed: int, split: str, index: int, size: tuple[int, int] = (96, 128), rgb: bool = True,
                 thermal: bool = True, fov: tuple[float, float] | None = None, sensor_scale: float = 1.0,
                 world: ThermalWorld | None = None) -> Scene:
    """Scene ``index`` of ``split`` (``train``, ``val`` or ``test``), rendered at ``size`` (height, width).

    The layout, the RGB rendering and the thermal rendering each have their own random stream seeded from
    ``(seed, split, index)``, so a scene's RGB image is the same whether its thermal image is rendered or not.
    ``fov``: the lens's range of horizontal fields of view in degrees (``None``: version v1's lens).
    ``sensor_scale``: the thermal sensor's pixels a side as a share of the image's (1: versions v1 and v2).
    ``world``: version v4's thermal additions (``None``: versions v1-v3).
    """
    night = scene_is_night(seed, split, index)
    r_layout, r_rgb, r_thermal = _rngs(seed, split, index)
    L = _Layout(r_layout, size, night, fov)
    return Scene(mask=L.mask(), night=night,
                 rgb=render_rgb(L, r_rgb).transpose(2, 0, 1) if rgb else None,
                 thermal=render_thermal(L, r_thermal, sensor_scale, world,
                                        _world_rng(seed, split, index) if world is not None else None)[None]
                 if thermal else None)


def render_mask(seed: int, split: str, index: int, size: tuple[int, int] = (96, 128),
                fov: tuple[float, float] | None = None) -> np.ndarray:
    """Only the label map (H, W) uint8 of a scene: its layout, without rendering."""
    r_layout, _, _ = _rngs(seed, split, index)
    return _Layout(r_layout, size, scene_is_night(seed, split, index), fov).mask()


# -------------------------------------------------------------------------------------------- the source


class SyntheticDrivingScenes(Dataset):
    """One split of the synthetic driving scenes (a stand-in for MFNet), rendered on access.

    Attributes:
        seed, size, modality: the source's options.
        split: the split's name.
        base_split: the split the scenes are drawn from (``test`` for ``test_day`` / ``test_night``).
        indexes: the scenes' indexes in ``base_split``.
        description: what this split is.
    """

    def __init__(self, seed: int, split: str, count: int, size: tuple[int, int], modality: str = "rgb",
                 description: str = "", fov: tuple[float, float] | None = None, sensor_scale: float = 1.0,
                 world: ThermalWorld | None = None):
        """``count`` is the number of scenes of the split the scenes come from (``test`` for ``test_day`` and
        ``test_night``: its even, respectively odd, indexes). ``fov``, ``sensor_scale``, ``world``: the lens, the
        thermal sensor and version v4's thermal additions (see :func:`render_scene`)."""
        self.seed, self.split, self.size, self.modality = int(seed), split, tuple(size), check_modality(modality)
        self.fov = None if fov is None else (float(fov[0]), float(fov[1]))
        self.sensor_scale = float(sensor_scale)
        self.world = world
        if split in ("test_day", "test_night"):
            self.base_split = "test"
            self.indexes = list(range(0 if split == "test_day" else 1, int(count), 2))
        else:
            self.base_split = split
            self.indexes = list(range(int(count)))
        self.description = description

    def __len__(self) -> int:
        return len(self.indexes)

    def _index(self, i: int) -> int:
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} scenes")
        return self.indexes[i]

    def is_night(self, i: int) -> bool:
        return scene_is_night(self.seed, self.base_split, self._index(i))

    def name(self, i: int) -> str:
        """The scene's name: ``<split>_<index>`` and ``D`` (day) or ``N`` (night), as MFNet's names end; the
        scenes of ``test_day`` / ``test_night`` keep their ``test`` names."""
        return f"{self.base_split}_{self._index(i):05d}{'N' if self.is_night(i) else 'D'}"

    def scene(self, i: int) -> Scene:
        """Item ``i`` rendered both ways (RGB and thermal) with its mask."""
        return render_scene(self.seed, self.base_split, self._index(i), self.size, fov=self.fov,
                            sensor_scale=self.sensor_scale, world=self.world)

    def target(self, i: int) -> torch.Tensor:
        """The mask of item ``i`` (int64, (H, W)) from the layout alone, without rendering."""
        mask = render_mask(self.seed, self.base_split, self._index(i), self.size, self.fov)
        return torch.from_numpy(mask.astype(np.int64))

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        m = self.modality
        sc = render_scene(self.seed, self.base_split, self._index(i), self.size, rgb=m != "thermal",
                          thermal=m != "rgb", fov=self.fov, sensor_scale=self.sensor_scale, world=self.world)
        image = sc.thermal if m == "thermal" else sc.rgb if m == "rgb" else np.concatenate([sc.rgb, sc.thermal])
        return torch.from_numpy(np.ascontiguousarray(image, np.float32)), torch.from_numpy(sc.mask.astype(np.int64))


class SyntheticDrivingDataset(DomainDataset):
    """Synthetic driving scenes with MFNet's nine classes: a stand-in for the MFNet dataset, not real data.

    Every scene is rendered as an RGB image and as a thermal-like image from the same geometry, by day or by
    night; ``modality`` picks ``rgb`` (3 channels), ``thermal`` (1) or ``rgbt`` (4: RGB then thermal, like an
    MFNet PNG). Deterministic by ``seed``; nothing is written to disk.
    """

    @dataclass
    class Config:
        """Options of the synthetic driving scenes.

        Attributes:
            modality: ``rgb`` (3 channels), ``thermal`` (1 channel) or ``rgbt`` (RGB then thermal, 4 channels).
            seed: seeds every scene (with its split and index).
            size: [height, width] in pixels, each at least 32.
            train: scenes in the train split (day and night mixed).
            val: scenes in the val split (day and night mixed).
            test: scenes in the test split: even indexes by day, odd by night (``test_day`` / ``test_night``).
            version: ``v1`` (the default here: the scenes docs/results.md's v1 tables were measured on, a wide
                lens of 64-71 degrees); ``v4``, calibrated on the rows without a learner and frozen (the default
                of recipes/segmentation_embedded.yaml; docs/segmentation_data.md): v3 with a thermal world closer
                to real thermal images, scenes near thermal crossover, unlabeled warm and cool patches, the air's
                attenuation and a noisier sensor (``crossover``, ``clutter``, ``haze``, ``sensor_noise``), its RGB
                images and masks v2's; ``v2`` and ``v3``, candidates that failed the calibration, used by no
                recipe: v2, the same layouts seen through a thermal camera's usual lens, the field of view drawn
                from ``fov``; v3, v2 with a thermal sensor of fewer pixels than the image (``sensor_scale``).
            fov: ``[low, high]`` horizontal field of view in degrees, drawn uniformly per scene (versions ``v2``
                to ``v4``; default ``[40, 46]``).
            sensor_scale: the thermal sensor's pixels a side as a share of the image's (versions ``v3`` and
                ``v4``; default 0.5, as MFNet's 320 x 240 thermal camera in its 640 x 480 frames).
            crossover: version ``v4``: ``[low, high]``, the share of objects' temperature difference from the air
                that a scene shows (default ``[0.35, 1.0]``; each object draws a further 0.75-1.25).
            clutter: version ``v4``: ``[low, high]`` unlabeled warm or cool patches per scene on the ground and
                the facades (default ``[4, 12]``).
            haze: version ``v4``: ``[low, high]`` metres, the air's attenuation length (default ``[40, 200]``).
            sensor_noise: version ``v4``: ``[low, high]``, the sensor's noise as a share of the grey range
                (default ``[0.02, 0.045]``; v1-v3: 0.01-0.02).
        """

        modality: Modality = "rgb"
        seed: int = bounded(0, min=0)
        size: list[int] = field(default_factory=lambda: [96, 128])
        train: int = bounded(240, min=1, max=1_000_000)
        val: int = bounded(40, min=1, max=1_000_000)
        test: int = bounded(120, min=2, max=1_000_000)
        version: Version = "v1"
        fov: list[float] | None = None
        sensor_scale: float | None = None
        crossover: list[float] | None = None
        clutter: list[int] | None = None
        haze: list[float] | None = None
        sensor_noise: list[float] | None = None

        def check(self) -> None:
            check_modality(self.modality)
            if self.version not in VERSIONS:
                raise ValueError(f"version {self.version!r} is not one of {', '.join(VERSIONS)}")
            if self.fov is not None:
                if self.version == "v1":
                    raise ValueError(f"fov {self.fov!r} applies to versions v2, v3 and v4 only (v1's lens is fixed: "
                                     f"{V1_FOV[0]:.0f}-{V1_FOV[1]:.0f} degrees); drop fov or set version: v2")
                if len(self.fov) != 2 or not 5.0 <= self.fov[0] <= self.fov[1] <= 150.0:
                    raise ValueError(f"fov {self.fov!r} must be [low, high] degrees with 5 <= low <= high <= 150")
            if self.sensor_scale is not None:
                if self.version not in ("v3", "v4"):
                    raise ValueError(f"sensor_scale {self.sensor_scale!r} applies to versions v3 and v4 only (the "
                                     f"thermal sensor of {self.version} has the image's pixels); drop it or set "
                                     f"version: v3")
                if not 0.1 <= self.sensor_scale <= 1.0:
                    raise ValueError(f"sensor_scale {self.sensor_scale!r} must be between 0.1 and 1")
            bounds = {"crossover": (0.0, 1.0), "clutter": (0, 100), "haze": (1.0, 1e6), "sensor_noise": (0.0, 0.2)}
            for name in _WORLD_OPTIONS:
                value = getattr(self, name)
                if value is None:
                    continue
                if self.version != "v4":
                    raise ValueError(f"{name} {value!r} applies to version v4 only; drop it or set version: v4")
                lo, hi = bounds[name]
                if (not isinstance(value, (list, tuple)) or len(value) != 2
                        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
                        or not lo <= value[0] <= value[1] <= hi
                        or (name == "clutter" and not all(float(v).is_integer() for v in value))):
                    kind = "whole numbers" if name == "clutter" else "numbers"
                    raise ValueError(f"{name} {value!r} must be [low, high], {kind} with {lo:g} <= low <= high "
                                     f"<= {hi:g}")
            if len(self.size) != 2 or min(self.size) < 32 or max(self.size) > 4096:
                raise ValueError(f"size {self.size!r} must be [height, width], each at least 32 (and at most 4096)")
            if self.seed < 0:
                raise ValueError(f"seed {self.seed} must be at least 0")
            for name, low in (("train", 1), ("val", 1), ("test", 2)):
                if getattr(self, name) < low:
                    raise ValueError(f"{name} {getattr(self, name)} must be at least {low}")

        def lens(self) -> tuple[float, float] | None:
            """The range of fields of view the scenes' lens is drawn from (``None``: version v1's lens)."""
            if self.version == "v1":
                return None
            return tuple(self.fov) if self.fov is not None else V2_FOV

        def sensor(self) -> float:
            """The thermal sensor's pixels a side as a share of the image's (1 but for versions v3 and v4)."""
            if self.version not in ("v3", "v4"):
                return 1.0
            return float(self.sensor_scale) if self.sensor_scale is not None else V3_SENSOR_SCALE

        def world(self) -> ThermalWorld | None:
            """Version v4's thermal additions with this config's ranges (``None`` for v1-v3)."""
            if self.version != "v4":
                return None
            given = {name: getattr(self, name) for name in _WORLD_OPTIONS}
            fields = dict(zip(_WORLD_OPTIONS, ("contrast", "clutter", "haze", "noise")))
            return ThermalWorld(**{fields[k]: (int(v[0]), int(v[1])) if k == "clutter" else (float(v[0]), float(v[1]))
                                   for k, v in given.items() if v is not None})

    description = DESCRIPTION
    num_classes = NUM_CLASSES
    class_names = CLASS_NAMES
    splits = SPLITS

    @property
    def short_name(self) -> str:
        """The source's name in tables."""
        return {"rgb": "synthetic RGB", "thermal": "synthetic thermal",
                "rgbt": "synthetic RGB-T"}[self.config.modality]

    def load(self, split: str) -> SyntheticDrivingScenes:
        """The scenes of ``split``, rendered on access.

        Raises:
            ValueError: for a split not in :attr:`splits`, or a bad option (naming it).
        """
        check_split(split, "the synthetic_driving source", self.splits)
        c = self.config
        c.check()
        base = "test" if split.startswith("test") else split
        h, w = c.size
        ds = SyntheticDrivingScenes(c.seed, split, getattr(c, base), (h, w), c.modality, fov=c.lens(),
                                    sensor_scale=c.sensor(), world=c.world())
        lens = (f"a {V1_FOV[0]:.0f}-{V1_FOV[1]:.0f} degree lens" if ds.fov is None
                else f"a {ds.fov[0]:g}-{ds.fov[1]:g} degree lens")
        if ds.sensor_scale != 1.0:
            lens += f", a thermal sensor of {ds.sensor_scale:g} the image's pixels a side"
        if ds.world is not None:
            tw = ds.world
            lens += (f", crossover {tw.contrast[0]:g}-{tw.contrast[1]:g}, clutter {tw.clutter[0]}-{tw.clutter[1]}, "
                     f"haze {tw.haze[0]:g}-{tw.haze[1]:g} m, sensor noise {tw.noise[0]:g}-{tw.noise[1]:g}")
        ds.description = (f"{DESCRIPTION}: {split}, {len(ds)} scenes of {h}x{w} px (height x width), {c.modality}, "
                          f"seed {c.seed}, version {c.version} ({lens})")
        return ds

    def check(self, split: str) -> SyntheticDrivingScenes:
        """Validates the options and ``split`` (renders its first scene); nothing to read from disk.

        Raises:
            ValueError: for a split not in :attr:`splits`, or a bad option.
        """
        ds = self.load(split)
        if len(ds):
            ds[0]
        return ds

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """32x32 scenes, 4 train, 2 val and 4 test (2 by day, 2 by night); nothing is written."""
        return {"size": [32, 32], "train": 4, "val": 2, "test": 4}

