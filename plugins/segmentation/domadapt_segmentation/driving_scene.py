"""The synthetic driving world: a scene's camera, projection and part-id map, the layout both renderings read.

The world (a flat ground, a pinhole camera 1.3-1.6 m above it, the horizon at 36-46% of the height):

* sky and a distant skyline, a two- or four-lane road that may curve, lane markings, sidewalks and verges, and
  along urban roads building facades (with windows) or hedges: all ``unlabeled`` (0), the road too, since MFNet
  has no road class;
* kerbs along one or both road edges (``curve``, 4), speed bumps across the road (``bump``, 8), guardrails with
  posts along one edge (``guardrail``, 6);
* cars in the lanes (rear views ahead, front views oncoming) and parked along the kerbs (``car``, 1), people on the
  sidewalks or crossing (``person``, 2), bicycles and scooters seen from the side, mostly with a rider (the bike is
  ``bike``, 3, its rider ``person``), rows of colour cones (``color_cone``, 7), rows of car stops, the concrete
  wheel stops of parking places (``car_stop``, 5), and unlabeled clutter: street lights, trees, signs.

Objects stand in perspective (the farther, the smaller and the higher in the image), are drawn far to near, and
the mask is what is visible. Most pixels are unlabeled and cars are the most common object class.

:class:`_Layout` draws one scene's geometry: the background (:mod:`.driving_background`) and then the objects
(:mod:`.driving_objects`), from one random stream.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .driving_background import _BG, _FIRST_OBJECT, _BackgroundLayout
from .driving_objects import _ObjectLayout


class _Draws:
    """Scalar draws from a numpy Generator, taken from it in blocks (a scalar Generator call costs microseconds,
    and a scene takes a few hundred)."""

    def __init__(self, rng: np.random.Generator):
        self._rng, self._it = rng, iter(())

    def random(self) -> float:
        try:
            return next(self._it)
        except StopIteration:
            self._it = iter(self._rng.random(256).tolist())
            return next(self._it)

    def uniform(self, lo: float = 0.0, hi: float = 1.0) -> float:
        return lo + (hi - lo) * self.random()

    def integers(self, lo: int, hi: int | None = None) -> int:
        if hi is None:
            lo, hi = 0, lo
        return min(hi - 1, lo + int(self.random() * (hi - lo)))

    def choice(self, a, p=None):
        seq = range(a) if isinstance(a, int) else a
        if p is None:
            return seq[self.integers(len(seq))]
        u, acc = self.random(), 0.0
        for item, pi in zip(seq, p):
            acc += pi
            if u < acc:
                return item
        return seq[-1]


class _Layout(_BackgroundLayout, _ObjectLayout):
    """The geometry of one scene: camera, road, background planes and objects, drawn into a part-id map.

    Every pixel holds a part id; a part has a kind (its material), a class, the object it belongs to, a depth and
    a shading factor. Both renderings look the parts up; the mask is the parts' classes.
    """

    def __init__(self, generator: np.random.Generator, size: tuple[int, int], night: bool,
                 fov: tuple[float, float] | None = None):
        """``fov``: the range of horizontal fields of view (degrees) the lens is drawn from, uniformly; ``None``
        is version v1's lens, a focal length of 0.7-0.8 image widths drawn uniformly (64.0-71.1 degrees)."""
        rng = _Draws(generator)
        H, W = size
        self.H, self.W, self.night = H, W, night
        self.scale = W / 128.0
        if fov is None:
            self.f = W * rng.uniform(0.7, 0.8)
        else:  # the same single draw, so a scene's layout is the same under either lens
            self.f = W / (2.0 * math.tan(math.radians(rng.uniform(*fov)) / 2.0))
        self.cx = W / 2 + rng.uniform(-0.03, 0.03) * W
        self.yh = H * rng.uniform(0.36, 0.46)
        self.cam_h = rng.uniform(1.3, 1.6)
        self.part = np.zeros((H, W), np.uint16)
        self.depth = np.full((H, W), np.inf, np.float32)
        self.shadow = np.ones((H, W), np.float32)  # cast shadows on the ground (daylight only)
        self.kinds: list[str] = [k for k, _ in _BG]
        self.classes: list[int] = [c for _, c in _BG]
        self.objs: list[int] = [-1] * len(_BG)
        self.pdepth: list[float] = [math.inf] * len(_BG)
        self.shade: list[float] = [1.0] * len(_BG)
        self.ytop: list[float] = [math.nan] * len(_BG)
        self.ybot: list[float] = [math.nan] * len(_BG)
        self.objects: list[dict] = []   # per object: its kind and attributes both renderings use
        self.lamps: list[tuple[float, float]] = []  # street lights (X, Z), light sources at night
        self.env = dict(
            urban=rng.random() < 0.6,
            air=rng.uniform(5.0, 22.0) if night else rng.uniform(16.0, 32.0),  # air temperature, deg C
            sun=0.0 if night else rng.uniform(0.25, 1.0),                     # 0 overcast .. 1 full sun
        )
        self._road(rng)
        self._background(rng)
        self._place_objects(rng)

    # ----------------------------------------------------------------------------------- projection helpers

    def xc(self, Z):
        """The road centre's lateral position (metres, right of the camera) at depth ``Z``."""
        return self.x0 + self.curv * np.square(Z)

    def px(self, X, Y, Z):
        """Pixel coordinates (x, y) of world point(s) (X right, Y up from the ground, Z ahead; floats or arrays)."""
        return self.cx + self.f * X / Z, self.yh + self.f * (self.cam_h - Y) / Z

    def new_part(self, kind: str, cls: int, obj: int, depth: float, shade: float = 1.0) -> int:
        self.kinds.append(kind)
        self.classes.append(cls)
        self.objs.append(obj)
        self.pdepth.append(depth)
        self.shade.append(shade)
        self.ytop.append(math.inf)
        self.ybot.append(-math.inf)
        return len(self.kinds) - 1

    def _extent(self, pid: int, y0: float, y1: float) -> None:
        if y0 < self.ytop[pid]:
            self.ytop[pid] = y0
        if y1 > self.ybot[pid]:
            self.ybot[pid] = y1

    def poly(self, pid: int, pts) -> None:
        """Fills the polygon of pixel points ``pts`` (N, 2) with part ``pid``."""
        ai = (np.array(pts, np.float64) * 8.0).round().astype(np.int32)
        x, y, w, h = cv2.boundingRect(ai)
        if not (-8e6 < x and -8e6 < y and x + w < 8e6 and y + h < 8e6):  # points far off (never in a scene)
            return
        self._extent(pid, y / 8.0, (y + h) / 8.0)
        cv2.fillPoly(self.part, [ai], pid, cv2.LINE_8, 3)

    def world_poly(self, pid: int, X, Y, Z) -> None:
        """Fills the polygon of world points (sequences X, Y, Z) with part ``pid``."""
        cx, f, yh, h = self.cx, self.f, self.yh, self.cam_h
        self.poly(pid, [(cx + f * x / z, yh + f * (h - y) / z) for x, y, z in zip(X, Y, Z)])

    def ellipse(self, pid: int, x: float, y: float, ax: float, ay: float, thickness: int = -1,
                start: float = 0, end: float = 360) -> None:
        if not (-1e6 < x < 1e6 and -1e6 < y < 1e6 and 0 <= ax < 1e6 and 0 <= ay < 1e6):
            return
        self._extent(pid, y - ay, y + ay)
        cv2.ellipse(self.part, (round(x * 8), round(y * 8)), (round(ax * 8), round(ay * 8)), 0, start, end, pid,
                    thickness, cv2.LINE_8, 3)

    def line(self, pid: int, p0, p1, width: float) -> None:
        if not all(-1e6 < v < 1e6 for v in (*p0, *p1)):
            return
        self._extent(pid, min(p0[1], p1[1]), max(p0[1], p1[1]))
        cv2.line(self.part, (round(p0[0] * 8), round(p0[1] * 8)), (round(p1[0] * 8), round(p1[1] * 8)), pid,
                 max(1, round(width)), cv2.LINE_8, 3)

    # ------------------------------------------------------------------------------------------ lookups

    def class_table(self) -> np.ndarray:
        return np.array(self.classes, np.uint8)

    def mask(self) -> np.ndarray:
        return self.class_table().take(self.part)

    def depth_map(self) -> np.ndarray:
        """Per-pixel depth in metres: the background's own (the sky's infinite), objects' by their part."""
        pd = np.array(self.pdepth, np.float32)
        pd[:_FIRST_OBJECT] = 0.0
        return np.where(self.part >= _FIRST_OBJECT, pd.take(self.part), self.depth)

    def vertical_shade(self, top: float, bottom: float) -> np.ndarray:
        """Per pixel, ``top`` at its part's top row to ``bottom`` at its bottom row; their mean for parts without
        an extent (the background)."""
        yt = np.array(self.ytop, np.float32)
        yb = np.array(self.ybot, np.float32)
        flat = ~(np.isfinite(yt) & np.isfinite(yb))
        yt[flat], yb[flat] = -1e6, 1e6  # v = 0.5 everywhere
        t, b = yt.take(self.part), yb.take(self.part)
        ys = np.arange(self.H, dtype=np.float32)[:, None] + np.float32(0.5)
        v = np.clip((ys - t) / np.maximum(b - t, np.float32(1.0)), 0.0, 1.0)
        return np.float32(top) + np.float32(bottom - top) * v
