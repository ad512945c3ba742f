"""Synthetic driving scenes: a stand-in for the MFNet dataset that runs offline, not real sensor data.

Each scene is a perspective road view from a car's roof, labelled with MFNet's nine classes
(:data:`~domadapt_segmentation.data.CLASS_NAMES`) and rendered twice from the same geometry: as an RGB photograph
and as a thermal-like image, by day or by night. Nothing is written to disk; a scene is rendered on access from
``(seed, split, index)`` with numpy and OpenCV, so the same options always give the same images.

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

Renderings:

* RGB by day: a sky gradient with clouds, each object's own random colour, texture noise, shading from above,
  cast shadows, haze with distance, mild sensor noise. By night: a dark sky, low ambient light, pools of street
  light, the car's own headlight beam, glowing head- and tail-lights, lit windows, a raised gain with strong sensor
  noise; unlit objects are hard to see.
* Thermal (one channel): a temperature per material and object — people among the warmest (skin at 30-35 deg C),
  moving cars warm with hot wheels, engine and exhaust, parked cars near the air's temperature, a cold sky, the
  road hot in the sun by day and warmer than the air at night, kerbs, cones, guardrails and bumps close to their
  surroundings (weak contrast); then a microbolometer: blur, automatic gain over the frame's range (half linear,
  half a coarse histogram equalisation), noise, a fixed column pattern and vignetting.

The two renderings share every edge and shape but not their intensities (a black car is dark in RGB and bright
in thermal, the bright sky is the darkest thing in thermal), so a segmenter trained on RGB does poorly on raw
thermal frames. ``rgbt`` stacks both, R, G, B then thermal, like an MFNet PNG.

Splits: ``train`` and ``val`` mix day and night scenes (a scene is by night with probability 0.48, as about half
of MFNet is), ``test`` alternates day (even indexes) and night (odd indexes); ``test_day`` and ``test_night`` are
those two halves of ``test``, the very same scenes. Scenes of different splits never coincide: each is seeded from
``(seed, split, index)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from statistics import NormalDist
from typing import Any, Literal, get_args

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from domadapt.plugin import DataSource, bounded, check_split

from .data import CLASS_NAMES, NUM_CLASSES, SPLITS, Modality, check_modality

__all__ = ["SyntheticDrivingSource", "SyntheticDrivingScenes", "Scene", "render_scene", "render_mask",
           "scene_is_night", "DESCRIPTION", "NIGHT_SHARE"]

Version = Literal["v1", "v2"]
VERSIONS: tuple[str, ...] = get_args(Version)
V1_FOV = (64.0, 71.1)  # version v1's horizontal fields of view, degrees: a focal length of 0.8-0.7 image widths
V2_FOV = (40.0, 46.0)  # version v2's, drawn uniformly
DESCRIPTION = "synthetic driving scenes (a stand-in for the MFNet dataset, not real sensor data)"
NIGHT_SHARE = 0.48  # the share of night scenes in train / val (MFNet: 749 of 1,569)

_SPLIT_CODES = {"train": 1, "val": 2, "test": 3}
_CLS = {name: i for i, name in enumerate(CLASS_NAMES)}

# Background parts: fixed ids; object parts follow from _FIRST_OBJECT on.
SKY, SKYLINE, VERGE, SIDEWALK, ROAD, MARKING, CURB, BUMP, BUMP_STRIPE, WALL, WINDOW, WINDOW_LIT, HEDGE, \
    GUARDRAIL, POST = range(15)
_FIRST_OBJECT = 16
_BG = [  # (kind, class) per background part id
    ("sky", 0), ("skyline", 0), ("verge", 0), ("sidewalk", 0), ("road", 0), ("marking", 0), ("curb", _CLS["curve"]),
    ("bump", _CLS["bump"]), ("bump_stripe", _CLS["bump"]), ("wall", 0), ("window", 0), ("window_lit", 0),
    ("hedge", 0), ("guardrail", _CLS["guardrail"]), ("post", _CLS["guardrail"]), ("unused", 0)]
_GROUND_PARTS = (VERGE, SIDEWALK, ROAD, MARKING, CURB, BUMP, BUMP_STRIPE)

# Car paints: (RGB albedo, darkness in [0, 1]); darker paints heat more in the sun.
_PAINTS = [((0.86, 0.86, 0.85), 0.05), ((0.62, 0.63, 0.65), 0.35), ((0.35, 0.36, 0.38), 0.6),
           ((0.06, 0.06, 0.07), 1.0), ((0.6, 0.08, 0.07), 0.7), ((0.1, 0.18, 0.45), 0.8),
           ((0.12, 0.25, 0.18), 0.8), ((0.75, 0.7, 0.55), 0.25), ((0.9, 0.9, 0.92), 0.0)]
_PAINT_P = np.array([0.26, 0.18, 0.12, 0.14, 0.07, 0.08, 0.03, 0.04, 0.08])
_CLOTHES = [(0.08, 0.08, 0.1), (0.2, 0.22, 0.3), (0.45, 0.45, 0.48), (0.8, 0.8, 0.78), (0.55, 0.15, 0.12),
            (0.15, 0.25, 0.5), (0.5, 0.42, 0.3), (0.25, 0.35, 0.2), (0.7, 0.6, 0.2)]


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


# ------------------------------------------------------------------------------------------------ layout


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


class _Layout:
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

    # ------------------------------------------------------------------------------------------ the road

    def _road(self, rng: _Draws) -> None:
        four = rng.random() < 0.2
        self.wr = rng.uniform(5.6, 7.0) if four else rng.uniform(2.8, 3.8)   # half the road's width
        lane = self.wr / (4 if four else 2)
        # The camera drives in the left lane (or a left lane: traffic keeps left, as in Japan).
        self.x0 = (lane if not four else 3 * lane) * rng.choice([1.0, 1.0, 1.0, 0.6]) + rng.uniform(-0.4, 0.4)
        self.curv = rng.choice([0.0, rng.uniform(-0.004, 0.004)])
        self.four = four
        self.curb = [rng.random() < 0.85, rng.random() < 0.85]             # left, right
        self.cw = rng.uniform(0.15, 0.32)                                    # kerb width
        self.sw = [rng.uniform(1.2, 4.0), rng.uniform(1.2, 4.0)]             # sidewalk widths
        self.guard = -1
        if rng.random() < 0.3:
            self.guard = int(rng.integers(2))
            self.guard_range = (rng.uniform(2.5, 8.0), rng.uniform(18.0, 60.0))
            self.guard_off = rng.uniform(0.25, 0.6)
            self.guard_top = rng.uniform(0.65, 0.85)
        self.bump = (rng.uniform(4.5, 13.0), rng.uniform(0.7, 1.4), rng.uniform(0.5, 1.0)) \
            if rng.random() < 0.2 else None
        self.parking = int(rng.integers(2)) if rng.random() < 0.28 else -1
        if self.parking >= 0:
            self.sw[self.parking] = max(self.sw[self.parking], rng.uniform(4.0, 6.0))
        self.dash = (rng.uniform(4.0, 8.0), rng.uniform(0.08, 0.15))        # centre line period, half width

    def _background(self, rng: _Draws) -> None:
        H, W, f, yh = self.H, self.W, self.f, self.yh
        ys = np.arange(H, dtype=np.float64) + 0.5
        xs = np.arange(W, dtype=np.float64) + 0.5
        part, depth = self.part, self.depth
        # Skyline: blocks of distant buildings and trees standing on the horizon.
        hsky = np.zeros(W)
        for _ in range(int(rng.integers(4, 12))):
            x0 = rng.uniform(-0.1, 1.0) * W
            w = rng.uniform(0.04, 0.3) * W
            h = rng.uniform(0.01, 0.12 if self.env["urban"] else 0.05) * H
            sel = (xs >= x0) & (xs < x0 + w)
            hsky[sel] = np.maximum(hsky[sel], h)
        rs = int(min(H, max(0, math.ceil(yh - 0.5))))  # rows whose centre is above the horizon
        part[:rs] = SKY
        skyline = ys[:rs, None] >= yh - hsky[None, :]
        part[:rs][skyline] = SKYLINE
        depth[:rs][skyline] = 300.0
        # The ground below the horizon: bands between curves along the road, drawn as polygons, outermost first.
        r0 = rs
        part[r0:] = VERGE
        Zrow = np.minimum(f * self.cam_h / np.maximum(ys[r0:] - yh, 1e-3), 500.0)
        depth[r0:] = Zrow[:, None]
        self._ground = (r0, Zrow[:, None].astype(np.float32))  # first ground row, depth per ground row
        if r0 >= H:
            return
        ye = np.arange(r0, H + 1, dtype=np.float64)  # pixel row edges
        ye[0] = max(ye[0], yh + 0.25)
        Ze = np.minimum(f * self.cam_h / (ye - yh), 500.0)
        xce = self.xc(Ze)
        wr, cl, cr = self.wr, self.cw if self.curb[0] else 0.0, self.cw if self.curb[1] else 0.0
        period, hw = self.dash
        # Road-relative laterals of every band edge: sidewalks' outer edges, kerbs' outer edges, the road's edges,
        # the edge lines' and the centre line's edges; their image columns on every row edge at once.
        offsets = np.array([-(wr + cl + self.sw[0]), wr + cr + self.sw[1], -(wr + cl), wr + cr, -wr, wr,
                            -(wr - 0.35) - 0.7 * hw, -(wr - 0.35) + 0.7 * hw, wr - 0.35 - 0.7 * hw,
                            wr - 0.35 + 0.7 * hw, -hw, hw])
        cols = np.clip(self.cx + f * (xce[None, :] + offsets[:, None]) / Ze[None, :], -8.0 * W, 9.0 * W)
        n = len(ye)

        def band(pid, i, j, first=0):
            if n - first < 2:
                return
            pts = np.empty((2 * (n - first), 2))
            pts[:n - first, 0], pts[n - first:, 0] = cols[i, first:], cols[j, first:][::-1]
            pts[:n - first, 1], pts[n - first:, 1] = ye[first:], ye[first:][::-1]
            self.poly(pid, pts)

        def quads(pid, d0, d1, z0, z1):
            """Ground quads between road-relative laterals d0..d1 and depths z0..z1 (arrays: one quad each)."""
            d0, d1, z0, z1 = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, np.float64)) for v in (d0, d1, z0, z1)))
            X = np.stack([self.xc(z0) + d0, self.xc(z0) + d1, self.xc(z1) + d1, self.xc(z1) + d0], 1)
            Zq = np.stack([z0, z0, z1, z1], 1)
            x, y = self.px(X, 0.0, Zq)
            a = np.stack([x, y], 2) * 8.0
            if not len(a) or not np.abs(a).max() < 8e6:
                return
            cv2.fillPoly(self.part, list(a.round().astype(np.int32)), pid, cv2.LINE_8, 3)

        # The sidewalks meet the verge at their outer edges; where one side has a kerb, the kerb lies between.
        band(SIDEWALK, 0, 1)
        band(CURB, 2, 3)
        band(ROAD, 4, 5)
        near = Ze < 70.0
        if near.sum() >= 2:
            first = int(np.argmax(near))
            band(MARKING, 6, 7, first)  # edge lines
            band(MARKING, 8, 9, first)
            if self.four:
                band(MARKING, 10, 11, first)  # a solid centre line, dashed lane lines
                dashed = (-wr / 2, wr / 2)
            else:
                dashed = (0.0,)
            z = np.arange(period * math.floor(Ze[-1] / period), 50.0, period)
            for d in dashed:
                quads(MARKING, d - 0.8 * hw, d + 0.8 * hw, np.maximum(z, Ze[-1]), z + 0.45 * period)
        if self.bump is not None:
            zb, db, stripe = self.bump
            quads(BUMP, -wr, wr, zb, zb + db)
            d = np.arange(-wr + stripe * 0.5, wr, 2 * stripe)
            quads(BUMP_STRIPE, d, np.minimum(d + stripe, wr), zb, zb + db)
        for pid in (SIDEWALK, CURB, ROAD, MARKING, BUMP, BUMP_STRIPE):
            self.ytop[pid] = self.ybot[pid] = math.nan
        # Facades and hedges beside urban roads, in blocks along the road; otherwise open verges.
        for s, sign in enumerate((-1.0, 1.0)):
            off = sign * (self.wr + (self.cw if self.curb[s] else 0.0) + self.sw[s])
            if self.env["urban"] and rng.random() < 0.85:
                self._facade(rng, s, off, xs, ys)
        if self.guard >= 0:
            self._guardrail(rng, xs, ys)

    def _plane_hits(self, xs: np.ndarray, off: float) -> np.ndarray:
        """Per image column, the depth at which its ray meets the vertical surface ``X = xc(Z) + off``."""
        k = (xs - self.cx) / self.f
        a = self.x0 + off
        with np.errstate(divide="ignore", invalid="ignore"):
            if abs(self.curv) < 1e-9:
                Z = a / k
            else:
                disc = np.sqrt(k * k - 4 * self.curv * a)
                r1, r2 = (k - disc) / (2 * self.curv), (k + disc) / (2 * self.curv)
                r1 = np.where(r1 > 0, r1, np.inf)
                r2 = np.where(r2 > 0, r2, np.inf)
                Z = np.minimum(r1, r2)
        Z = np.where(np.isfinite(Z) & (Z > 0), Z, np.inf)
        return Z

    def _facade(self, rng, s: int, off: float, xs, ys) -> None:
        """Building facades (with windows, some lit at night) and hedges in blocks along one side of the road."""
        f, yh = self.f, self.yh
        bounds, heights, hedges, params = [0.0], [], [], []
        while bounds[-1] < 200.0:
            bounds.append(bounds[-1] + rng.uniform(8.0, 30.0))
            kind = rng.choice(4, p=[0.4, 0.25, 0.2, 0.15])  # building, building, hedge, gap
            hedges.append(kind == 2)
            heights.append((rng.uniform(3.5, 20.0), rng.uniform(3.5, 20.0), rng.uniform(0.8, 2.4), 0.0)[kind])
            params.append((rng.uniform(2.0, 4.0), rng.uniform(2.8, 3.6), rng.uniform(0.1, 0.45)))
        Z = self._plane_hits(xs, off)
        valid = np.isfinite(Z) & (Z > 1.0) & (Z < bounds[-1])
        if not valid.any():
            return
        idx = np.clip(np.searchsorted(bounds, np.where(valid, Z, 0.0)) - 1, 0, len(heights) - 1)
        hw = np.where(valid, np.array(heights)[idx], 0.0)
        cols = np.flatnonzero(hw > 0)
        if not len(cols):
            return
        c0, c1 = cols[0], cols[-1] + 1
        Zs, hw, idx = Z[c0:c1], hw[c0:c1], idx[c0:c1]
        Zs = np.where(hw > 0, Zs, 1.0)
        top = yh + f * (self.cam_h - hw) / Zs
        bottom = np.where(hw > 0, yh + f * self.cam_h / Zs, -1.0)
        r0 = int(max(0, math.floor(top.min())))
        r1 = int(min(self.H, math.ceil(bottom.max()) + 1))
        if r1 <= r0:
            return
        yb = ys[r0:r1, None]
        mask = (yb >= top[None, :]) & (yb < bottom[None, :])
        hedge = np.array(hedges)[idx][None, :]
        Y = self.cam_h - (yb - yh) * Zs[None, :] / f
        par = np.array(params)[idx]
        u = Zs[None, :] / par[None, :, 0]
        v = (Y - 0.9) / par[None, :, 1]
        fv = v - np.floor(v)
        win = (u - np.floor(u) < 0.5) & (fv > 0.3) & (fv < 0.78) & (Y > 1.4) & (Y < hw[None, :] - 0.6) & ~hedge
        out = np.where(hedge, HEDGE, WALL).astype(np.uint16)
        out = np.where(win, WINDOW, out)
        if self.night:
            cell = (np.floor(u).astype(np.int64) * 73856093) ^ (np.floor(v).astype(np.int64) * 19349663) \
                ^ (s * 83492791)
            out = np.where(win & (np.mod(cell, 997) < par[None, :, 2] * 997), WINDOW_LIT, out)
        sub = self.part[r0:r1, c0:c1]
        sub[mask] = out[mask]
        dsub = self.depth[r0:r1, c0:c1]
        dsub[mask] = np.broadcast_to(Zs[None, :], mask.shape)[mask]

    def _guardrail(self, rng, xs, ys) -> None:
        s = self.guard
        sign = -1.0 if s == 0 else 1.0
        off = sign * (self.wr + (self.cw if self.curb[s] else 0.0) + self.guard_off)
        z0, z1 = self.guard_range
        Z = self._plane_hits(xs, off)
        valid = np.isfinite(Z) & (Z >= z0) & (Z <= z1)
        if valid.any():
            Zs = np.where(valid, Z, 1.0)
            top = self.yh + self.f * (self.cam_h - self.guard_top) / Zs
            bottom = self.yh + self.f * (self.cam_h - self.guard_top + 0.32) / Zs
            mask = (ys[:, None] >= top[None, :]) & (ys[:, None] < bottom[None, :]) & valid[None, :]
            self.part[mask] = GUARDRAIL
            self.depth[mask] = np.broadcast_to(Zs[None, :], mask.shape)[mask]
        zp = z0
        step = rng.uniform(2.0, 4.0)
        while zp <= z1:
            X = self.xc(zp) + off
            x0, yb = self.px(X - 0.06, 0.0, zp)
            x1, yt = self.px(X + 0.06, self.guard_top - 0.32, zp)
            w = max(x1 - x0, 0.7)
            self.poly(POST, [(x0, yt), (x0 + w, yt), (x0 + w, yb), (x0, yb)])
            zp += step
        self.ytop[POST] = self.ybot[POST] = math.nan

    # --------------------------------------------------------------------------------------- the objects

    def _place_objects(self, rng: _Draws) -> None:
        items: list[tuple[float, object, tuple]] = []   # (depth, draw function, arguments)
        wr, four = self.wr, self.four
        lane = wr / (4 if four else 2)
        # Lanes: (road-relative centre, facing us?).
        lanes = [(-lane, False), (lane, True)] if not four else \
            [(-3 * lane, False), (-lane, False), (lane, True), (3 * lane, True)]
        occupied: list[tuple[float, float, float]] = []  # (lateral, z from, z to)

        def free(r, z0, z1):
            return all(abs(r - r2) > 1.9 or z1 + 1.5 < a or z0 > b + 1.5 for r2, a, b in occupied)

        n_cars = int(rng.choice([0, 1, 2, 3, 4, 5, 6, 7], p=[0.05, 0.12, 0.2, 0.22, 0.17, 0.12, 0.08, 0.04]))
        for _ in range(n_cars):
            for _try in range(6):
                if rng.random() < 0.3:  # parked along a kerb
                    s = int(rng.integers(2))
                    r = (-1 if s == 0 else 1) * (wr - rng.uniform(0.95, 1.2))
                    facing, moving = s == 1, rng.random() < 0.1
                else:
                    r, facing = lanes[int(rng.integers(len(lanes)))]
                    r += rng.uniform(-0.3, 0.3)
                    moving = rng.random() < 0.9
                z0 = rng.uniform(5.5, 45.0) if rng.random() < 0.75 else rng.uniform(45.0, 90.0)
                length = rng.uniform(3.4, 4.9)
                if free(r, z0, z0 + length):
                    occupied.append((r, z0, z0 + length))
                    items.append((z0, self._car, (rng, r, z0, length, facing, moving)))
                    break
        # Cones: a row along a road edge or closing a lane.
        if rng.random() < 0.3:
            s = -1 if rng.random() < 0.5 else 1
            r = s * (wr - rng.uniform(0.25, 1.5))
            z = rng.uniform(4.0, 20.0)
            step = rng.uniform(1.2, 3.0)
            dr = rng.choice([0.0, 0.0, -s * rng.uniform(0.15, 0.5)])
            for _ in range(int(rng.integers(2, 8))):
                if free(r, z, z + 0.4):
                    items.append((z, self._cone, (rng, r, z)))
                z += step
                r += dr
        # Car stops: a row along a parking place beside the road.
        if self.parking >= 0:
            s = self.parking
            sign = -1 if s == 0 else 1
            r = sign * (wr + (self.cw if self.curb[s] else 0) + rng.uniform(0.8, self.sw[s] - 1.0))
            z = rng.uniform(3.5, 10.0)
            step = rng.uniform(2.4, 3.0)
            for _ in range(int(rng.integers(2, 6))):
                items.append((z, self._car_stop, (rng, r, z)))
                if rng.random() < 0.35:  # a car parked behind its stop
                    items.append((z + 0.5, self._car, (rng, r, z + 0.5, rng.uniform(3.6, 4.7), True, False)))
                z += step
        # People: on the sidewalks (not behind a guardrail), some crossing.
        for _ in range(int(rng.choice([0, 1, 2, 3, 4, 5, 6], p=[0.3, 0.22, 0.18, 0.12, 0.08, 0.06, 0.04]))):
            z = rng.uniform(4.0, 35.0)
            if rng.random() < 0.15:
                r = rng.uniform(-wr, wr)
            else:
                s = int(rng.integers(2))
                if s == self.guard:
                    s = 1 - s
                sign = -1 if s == 0 else 1
                r = sign * (wr + (self.cw if self.curb[s] else 0) + rng.uniform(0.3, max(0.4, self.sw[s] - 0.3)))
            if free(r, z, z + 0.3):
                occupied.append((r, z, z + 0.3))
                items.append((z, self._person, (rng, r, z)))
        # Bikes (bicycles, scooters), mostly ridden.
        for _ in range(int(rng.choice([0, 1, 2, 3], p=[0.55, 0.28, 0.12, 0.05]))):
            z = rng.uniform(4.0, 30.0)
            s = int(rng.integers(2))
            if s == self.guard:
                s = 1 - s
            sign = -1 if s == 0 else 1
            r = sign * (wr - rng.uniform(0.5, 1.0)) if rng.random() < 0.5 else \
                sign * (wr + (self.cw if self.curb[s] else 0) + rng.uniform(0.5, max(0.6, self.sw[s] - 0.5)))
            if free(r, z, z + 0.5):
                occupied.append((r, z, z + 0.5))
                items.append((z, self._bike, (rng, r, z)))
        # Clutter: street lights, trees and signs along the sidewalks.
        for s, sign in enumerate((-1.0, 1.0)):
            if s == self.guard and rng.random() < 0.5:
                continue
            z = rng.uniform(3.0, 20.0)
            kind_p = [0.5, 0.3, 0.2] if self.env["urban"] else [0.3, 0.6, 0.1]
            while z < 80.0:
                kind = rng.choice(["light", "tree", "sign"], p=kind_p)
                base = self.wr + (self.cw if self.curb[s] else 0.0)
                r = sign * (base + rng.uniform(0.3, 0.8) if kind != "tree" else base + rng.uniform(0.6, 2.0))
                items.append((z, self._clutter, (rng, kind, r, z, sign)))
                z += rng.uniform(10.0, 30.0)
        items.sort(key=lambda t: -t[0])
        for _z, fn, args in items:
            fn(*args)

    def _obj(self, kind: str, **attrs) -> int:
        self.objects.append(dict(kind=kind, **attrs))
        return len(self.objects) - 1

    def _shadow(self, X0, X1, z0, z1, strength) -> None:
        """A cast shadow on the ground, the quad X0..X1 by z0..z1 (daylight only)."""
        if self.night:
            return
        pts = [self.px(X, 0.0, z) for X, z in ((X0, z0), (X1, z0), (X1, z1), (X0, z1))]
        cv2.fillPoly(self.shadow, [(np.array(pts) * 8.0).round().astype(np.int32)], float(strength), cv2.LINE_8, 3)

    def _car(self, rng, r, z0, length, facing, moving) -> None:
        car = _CLS["car"]
        shape = rng.choice(["sedan", "hatch", "van", "truck"], p=[0.5, 0.27, 0.17, 0.06])
        w = rng.uniform(1.6, 1.85) if shape != "truck" else rng.uniform(1.9, 2.3)
        hb = rng.uniform(0.85, 1.05)
        ht = {"sedan": rng.uniform(1.38, 1.5), "hatch": rng.uniform(1.5, 1.7), "van": rng.uniform(1.8, 2.0),
              "truck": rng.uniform(2.5, 3.2)}[shape]
        if shape == "truck":
            length = max(length, rng.uniform(5.5, 8.0))
        z1 = z0 + length
        X0, X1 = self.xc(z0) + r, self.xc(z1) + r
        xl0, xr0, xl1, xr1 = X0 - w / 2, X0 + w / 2, X1 - w / 2, X1 + w / 2
        o = self._obj("car", paint=int(rng.choice(len(_PAINTS), p=_PAINT_P)), moving=bool(moving),
                      facing=bool(facing), lights=bool(moving and (self.night or rng.random() < 0.15)))
        self._shadow(xl0 - 0.1, xr0 + 0.1, z0 - 0.3, z1 - 0.3, rng.uniform(0.35, 0.5))
        body = self.new_part("car_body", car, o, z0)
        side = self.new_part("car_body", car, o, z0, shade=0.78)
        glass = self.new_part("car_window", car, o, z0)
        tyre = self.new_part("car_wheel", car, o, z0)
        # The visible side face (the one facing the camera's line of sight), drawn first: it is farther.
        sx0, sx1 = (xr0, xr1) if xr0 < 0 else (xl0, xl1) if xl0 > 0 else (None, None)
        if sx0 is not None:
            self.world_poly(side, [sx0, sx1, sx1, sx0], [0.3, 0.3, hb, hb], [z0, z1, z1, z0])
            inset = -0.12 if sx0 > 0 else 0.12
            if shape == "truck":
                self.world_poly(side, [sx0, sx1, sx1, sx0], [hb, hb, ht, ht], [z0, z1, z1, z0])
                cab = z1 - 0.3 if facing else z0 + 0.3
                self.world_poly(glass, [sx0] * 4, [hb + 0.1, hb + 0.1, hb + 0.7, hb + 0.7],
                                [cab - 0.05, cab + 0.05, cab + 0.05, cab - 0.05])
            else:
                za, zb = z0 + (0.5 if shape == "van" else 0.9), z1 - (0.4 if shape == "van" else 0.8)
                self.world_poly(glass, [sx0 + inset, sx1 + inset, sx1 + inset, sx0 + inset],
                                [hb, hb, ht, ht], [za, zb, zb - 0.4, za + 0.5])
            for zw in (z0 + 0.75, z1 - 0.8):
                xw, yw = self.px(sx0 + (sx1 - sx0) * (zw - z0) / length, 0.34, zw)
                xa, _ = self.px(sx0, 0.34, zw - 0.34)
                xb, _ = self.px(sx0, 0.34, zw + 0.34)
                self.ellipse(tyre, xw, yw, max(abs(xb - xa) / 2, 0.5), self.f * 0.34 / zw)
        # The rear (or front) face.
        xa, yb = self.px(xl0, 0.3, z0)
        xb, yt = self.px(xr0, hb, z0)
        self.poly(body, [(xa, yt), (xb, yt), (xb, yb), (xa, yb)])
        s = self.f / z0  # pixels per metre at the face
        if shape == "truck":
            ya = self.px(0, ht, z0)[1]
            self.poly(body, [(xa, ya), (xb, ya), (xb, yt), (xa, yt)])
            if facing:
                self.poly(glass, [(xa + 0.15 * s, ya + 0.15 * s), (xb - 0.15 * s, ya + 0.15 * s),
                                  (xb - 0.15 * s, yt - 0.05 * s), (xa + 0.15 * s, yt - 0.05 * s)])
        else:
            zc = z0 + (0.15 if shape == "van" else 0.5)
            ca, ct = self.px(xl0 + 0.1, ht, zc)
            cb, _ = self.px(xr0 - 0.1, ht, zc)
            self.poly(body, [(xa + 0.05 * s, yt + 1), (xb - 0.05 * s, yt + 1), (cb, ct), (ca, ct)])
            wa, wt = self.px(xl0 + 0.22, ht - 0.06, zc)
            wb, _ = self.px(xr0 - 0.22, ht - 0.06, zc)
            wy = yt - 0.07 * s
            self.poly(glass, [(xa + 0.16 * s, wy), (xb - 0.16 * s, wy), (wb, wt), (wa, wt)])
        # Wheels under the face, lights, plate, exhaust or grille.
        y0 = self.px(0, 0.0, z0)[1]
        for xw0, xw1 in ((xl0 + 0.08, xl0 + 0.33), (xr0 - 0.33, xr0 - 0.08)):
            a, _ = self.px(xw0, 0, z0)
            b, _ = self.px(xw1, 0, z0)
            self.poly(tyre, [(a, yb - 1), (b, yb - 1), (b, y0), (a, y0)])
        lamp = self.new_part("car_light_front" if facing else "car_light_rear", car, o, z0)
        ly0, ly1 = (0.6, 0.74) if facing else (0.72, 0.86)
        for xx0, xx1 in ((xl0 + 0.06, xl0 + 0.34), (xr0 - 0.34, xr0 - 0.06)):
            a, t = self.px(xx0, ly1, z0)
            b, bt = self.px(xx1, ly0, z0)
            self.poly(lamp, [(a, t), (b, t), (b, bt), (a, bt)])
        plate = self.new_part("plate", car, o, z0)
        a, t = self.px(X0 - 0.17, 0.58, z0)
        b, bt = self.px(X0 + 0.17, 0.42, z0)
        self.poly(plate, [(a, t), (b, t), (b, bt), (a, bt)])
        if facing:
            grille = self.new_part("grille", car, o, z0)
            a, t = self.px(X0 - 0.45, 0.74, z0)
            b, bt = self.px(X0 + 0.45, 0.62, z0)
            self.poly(grille, [(a, t), (b, t), (b, bt), (a, bt)])
        else:
            ex = self.new_part("exhaust", car, o, z0)
            xe, ye = self.px(xl0 + 0.45, 0.3, z0)
            self.ellipse(ex, xe, ye, max(0.07 * s, 0.5), max(0.05 * s, 0.5))

    def _person(self, rng, r, z) -> None:
        person = _CLS["person"]
        h = rng.uniform(1.5, 1.9) if rng.random() > 0.1 else rng.uniform(1.05, 1.4)
        X = self.xc(z) + r
        o = self._obj("person", top=int(rng.integers(len(_CLOTHES))), bottom=int(rng.integers(len(_CLOTHES))))
        self._shadow(X - 0.25, X + 0.25, z - 0.1, z + 0.4, 0.55)
        top = self.new_part("clothes_top", person, o, z)
        bottom = self.new_part("clothes_bottom", person, o, z)
        skin = self.new_part("skin", person, o, z)
        hair = self.new_part("hair", person, o, z)
        s = self.f / z
        xc, yf = self.px(X, 0.0, z)
        k = h / 1.75
        view = rng.choice([1.0, 1.0, 0.62])  # front/back, or from the side
        stride = rng.uniform(-0.18, 0.18) * k * s
        hip, shoulder = yf - 0.5 * h * s, yf - 0.82 * h * s
        lw = 0.13 * k * s
        for sgn in (-1, 1):
            xh = xc + sgn * 0.08 * k * s * view
            self.poly(bottom, [(xh - lw / 2, hip), (xh + lw / 2, hip), (xh + sgn * stride + lw / 2, yf),
                               (xh + sgn * stride - lw / 2, yf)])
        ws, wh = 0.22 * k * s * view, 0.18 * k * s * view
        self.poly(top, [(xc - wh, hip + 0.04 * h * s), (xc + wh, hip + 0.04 * h * s), (xc + ws, shoulder),
                        (xc - ws, shoulder)])
        aw = 0.09 * k * s
        for sgn in (-1, 1):
            xa = xc + sgn * (ws - aw / 3)
            swing = -sgn * stride * 0.5
            self.poly(top, [(xa - aw / 2, shoulder), (xa + aw / 2, shoulder),
                            (xa + aw / 2 + swing + sgn * 0.02 * s, yf - 0.45 * h * s),
                            (xa - aw / 2 + swing + sgn * 0.02 * s, yf - 0.45 * h * s)])
        hy, hr = yf - 0.91 * h * s, 0.115 * k * s
        self.ellipse(skin, xc, hy, hr * 0.8, hr)
        self.ellipse(hair, xc, hy - 0.25 * hr, hr * 0.85, hr * 0.8, start=180, end=360)

    def _rider(self, rng, X, z, seat, bar, pedal, cf) -> None:
        person = _CLS["person"]
        o = self._obj("person", top=int(rng.integers(len(_CLOTHES))), bottom=int(rng.integers(len(_CLOTHES))))
        top = self.new_part("clothes_top", person, o, z - 0.05)
        bottom = self.new_part("clothes_bottom", person, o, z - 0.05)
        skin = self.new_part("skin", person, o, z - 0.05)
        hair = self.new_part("hair", person, o, z - 0.05)
        s = self.f / z
        sx, sy = self.px(X + seat[0] * cf, seat[1], z)
        px_, py_ = self.px(X + pedal[0] * cf, pedal[1], z)
        bx, by = self.px(X + bar[0] * cf, bar[1], z)
        shx, shy = self.px(X + (seat[0] + 0.2) * cf, seat[1] + 0.58, z)
        self.line(bottom, (sx, sy), (px_, py_), 0.14 * s)
        self.line(top, (sx, sy - 0.05 * s), (shx, shy), 0.3 * s)
        self.line(top, (shx, shy), (bx, by), 0.08 * s)
        hx, hy = shx + 0.05 * cf * s, shy - 0.17 * s
        self.ellipse(skin, hx, hy, 0.09 * s, 0.115 * s)
        self.ellipse(hair, hx, hy - 0.03 * s, 0.095 * s, 0.09 * s, start=180, end=360)

    def _bike(self, rng, r, z) -> None:
        bike = _CLS["bike"]
        X = self.xc(z) + r
        scooter = rng.random() < 0.3
        ridden = rng.random() < (0.85 if scooter else 0.7)
        o = self._obj("bike", scooter=bool(scooter), moving=bool(ridden and rng.random() < 0.8),
                      colour=int(rng.integers(len(_CLOTHES))))
        frame = self.new_part("bike_body" if scooter else "bike_frame", bike, o, z)
        tyre = self.new_part("bike_tyre", bike, o, z)
        s = self.f / z
        cf = rng.uniform(0.55, 1.0) * rng.choice([-1.0, 1.0])  # side view, foreshortened, facing left/right
        rw = rng.uniform(0.22, 0.28) if scooter else rng.uniform(0.31, 0.35)
        half = (0.62 if scooter else 0.53)
        hubs = [self.px(X - half * cf, rw, z), self.px(X + half * cf, rw, z)]
        thick = max(1.0, (0.07 if not scooter else 0.1) * s)
        for hx, hy in hubs:
            self.ellipse(tyre, hx, hy, abs(rw * cf * s), rw * s, thickness=int(round(thick)))
        seat = (-0.2, 0.95 if not scooter else 0.78)
        bar = (0.4 if not scooter else 0.5, 1.05 if not scooter else 1.05)
        pedal = (0.0, 0.3)
        if scooter:
            pts = [(X + a * cf, b) for a, b in ((-0.7, 0.3), (0.45, 0.28), (0.5, 0.95), (0.38, 1.0),
                                                 (0.28, 0.45), (-0.05, 0.5), (-0.3, 0.78), (-0.7, 0.7))]
            self.world_poly(frame, [p[0] for p in pts], [p[1] for p in pts], [z] * len(pts))
        else:
            joints = {k: self.px(X + a * cf, b, z) for k, (a, b) in
                      dict(rear=(-half, rw), front=(half, rw), pedal=pedal, seat=seat, bar=bar,
                           head=(0.36, 0.85)).items()}
            for a, b in (("rear", "pedal"), ("pedal", "seat"), ("seat", "rear"), ("seat", "head"),
                         ("pedal", "head"), ("head", "front"), ("head", "bar")):
                self.line(frame, joints[a], joints[b], max(1.0, 0.045 * s))
        if ridden:
            self._rider(rng, X, z, seat, bar, pedal, cf)

    def _cone(self, rng, r, z) -> None:
        cone = _CLS["color_cone"]
        o = self._obj("cone")
        body = self.new_part("cone", cone, o, z)
        stripe = self.new_part("cone_stripe", cone, o, z)
        base = self.new_part("cone_base", cone, o, z)
        h = rng.uniform(0.5, 0.75)
        X = self.xc(z) + r
        s = self.f / z
        xc, yf = self.px(X, 0.0, z)
        self.poly(base, [(xc - 0.21 * s, yf - 0.05 * s), (xc + 0.21 * s, yf - 0.05 * s), (xc + 0.23 * s, yf),
                         (xc - 0.23 * s, yf)])

        def band(pid, y0, y1):
            wa, wb = 0.15 - 0.12 * y0 / h, 0.15 - 0.12 * y1 / h
            self.poly(pid, [(xc - wb * s, yf - y1 * s), (xc + wb * s, yf - y1 * s), (xc + wa * s, yf - y0 * s),
                            (xc - wa * s, yf - y0 * s)])

        band(body, 0.05, h)
        band(stripe, 0.45 * h, 0.62 * h)
        if rng.random() < 0.5:
            band(stripe, 0.72 * h, 0.82 * h)

    def _car_stop(self, rng, r, z) -> None:
        cls = _CLS["car_stop"]
        o = self._obj("car_stop", painted=bool(rng.random() < 0.35))
        front = self.new_part("car_stop", cls, o, z)
        top = self.new_part("car_stop", cls, o, z, shade=1.15)
        h, w, d = rng.uniform(0.12, 0.18), rng.uniform(1.4, 1.8), 0.16
        X = self.xc(z) + r
        self.world_poly(top, [X - w / 2, X + w / 2, X + w / 2, X - w / 2], [h] * 4, [z, z, z + d, z + d])
        self.world_poly(front, [X - w / 2, X + w / 2, X + w / 2, X - w / 2], [0, 0, h, h], [z] * 4)

    def _clutter(self, rng, kind, r, z, sign) -> None:
        X = self.xc(z) + r
        s = self.f / z
        xc, yf = self.px(X, 0.0, z)
        o = self._obj(kind)
        if kind == "tree":
            trunk = self.new_part("trunk", 0, o, z)
            leaves = self.new_part("foliage", 0, o, z)
            th, rr = rng.uniform(1.8, 3.5), rng.uniform(1.0, 2.4)
            self.poly(trunk, [(xc - 0.13 * s, yf - th * s), (xc + 0.13 * s, yf - th * s), (xc + 0.16 * s, yf),
                              (xc - 0.16 * s, yf)])
            self.ellipse(leaves, xc, yf - (th + rr * 0.8) * s, rr * s, rr * 0.9 * s)
        else:
            pole = self.new_part("pole", 0, o, z)
            ph = rng.uniform(6.0, 8.5) if kind == "light" else rng.uniform(2.2, 3.0)
            pw = 0.09 if kind == "light" else 0.05
            self.poly(pole, [(xc - pw * s, yf - ph * s), (xc + pw * s, yf - ph * s), (xc + pw * s, yf),
                             (xc - pw * s, yf)])
            if kind == "light":
                arm = -sign * rng.uniform(1.0, 2.0)
                lamp = self.new_part("lamp", 0, o, z)
                xa, ya = self.px(X + arm, ph, z)
                self.line(pole, (xc, yf - ph * s), (xa, ya), max(1.0, 0.07 * s))
                self.ellipse(lamp, xa, ya + 0.05 * s, 0.25 * s, 0.1 * s)
                self.lamps.append((X + arm, z))
            else:
                plate = self.new_part("sign", 0, o, z)
                if rng.random() < 0.5:
                    self.ellipse(plate, xc, yf - ph * s, 0.3 * s, 0.3 * s)
                else:
                    self.poly(plate, [(xc - 0.3 * s, yf - (ph + 0.3) * s), (xc + 0.3 * s, yf - (ph + 0.3) * s),
                                      (xc + 0.3 * s, yf - (ph - 0.3) * s), (xc - 0.3 * s, yf - (ph - 0.3) * s)])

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


# ------------------------------------------------------------------------------------------- appearance


# Standard normal quantiles of the 256 byte values: a byte drawn uniformly maps to a (256-level) Gaussian draw,
# several times cheaper than drawing Gaussians.
_GAUSS = np.array([NormalDist().inv_cdf((k + 0.5) / 256) for k in range(256)], np.float32).reshape(1, 256)


def _noise(rng: np.random.Generator, shape) -> np.ndarray:
    """Gaussian noise of unit standard deviation (256 levels), float32, of ``shape`` (2-D, or 3-D with up to 4
    channels)."""
    n = int(np.prod(shape))
    u8 = np.frombuffer(rng.bytes(n), np.uint8).reshape(shape if len(shape) == 2 or shape[-1] > 1 else shape[:2])
    return cv2.LUT(u8, _GAUSS).reshape(shape)


def _smooth_noise(rng: np.random.Generator, H: int, W: int, cell: int) -> np.ndarray:
    """Zero-mean noise of structure ``cell`` pixels (a small random field resized up), float32."""
    small = _noise(rng, (max(2, H // cell + 2), max(2, W // cell + 2)))
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0.05:
        return img
    k = max(3, 2 * int(math.ceil(2.5 * sigma)) + 1)
    return cv2.GaussianBlur(img, (k, k), sigma, borderType=cv2.BORDER_REFLECT)


def _to_8bit(img: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """``img`` clipped to [0, 1], raised to ``gamma`` and quantised to 8 bits (as a PNG stores it), float32."""
    u8 = np.clip(img * np.float32(255.0) + np.float32(0.5), 0.0, 255.0).astype(np.uint8)
    lut = (np.round(255.0 * (np.arange(256) / 255.0) ** gamma) / 255.0).astype(np.float32)
    return cv2.LUT(u8, lut.reshape(1, 256))


# RGB of object parts by kind: (albedo, or None for the object's own colour; jitter; texture strength).
_RGB_KINDS = {
    "car_body": (None, 0.0, 0.04), "car_window": ((0.12, 0.14, 0.17), 0.2, 0.1),
    "car_wheel": ((0.05, 0.05, 0.05), 0.1, 0.05), "bike_tyre": ((0.05, 0.05, 0.05), 0.1, 0.05),
    "car_light_rear": ((0.65, 0.08, 0.06), 0.05, 0.05), "car_light_front": ((0.85, 0.85, 0.8), 0.05, 0.05),
    "plate": ((0.85, 0.85, 0.8), 0.05, 0.05), "grille": ((0.08, 0.08, 0.09), 0.1, 0.08),
    "exhaust": ((0.08, 0.08, 0.09), 0.1, 0.08), "clothes_top": (None, 0.0, 0.1), "clothes_bottom": (None, 0.0, 0.1),
    "skin": (None, 0.0, 0.04), "hair": (None, 0.0, 0.08), "bike_frame": (None, 0.0, 0.08),
    "bike_body": (None, 0.0, 0.05), "cone": ((0.95, 0.32, 0.06), 0.08, 0.05),
    "cone_stripe": ((0.92, 0.92, 0.9), 0.03, 0.05), "cone_base": ((0.12, 0.12, 0.12), 0.1, 0.08),
    "car_stop": (None, 0.0, 0.15), "trunk": ((0.28, 0.2, 0.14), 0.2, 0.2), "foliage": ((0.16, 0.3, 0.1), 0.3, 0.5),
    "pole": ((0.5, 0.5, 0.52), 0.2, 0.08), "lamp": ((0.75, 0.75, 0.7), 0.05, 0.05), "sign": (None, 0.0, 0.08)}
# Lights by night: (colour, strength low, high); car lights only when the car's lights are on.
_EMIT_KINDS = {"car_light_rear": ((1.0, 0.12, 0.08), 0.7, 1.2), "car_light_front": ((1.0, 0.95, 0.8), 1.5, 2.5),
               "lamp": ((1.0, 0.85, 0.55), 1.5, 2.5)}
_SKIN = (0.8, 0.6, 0.48)
_HAIR = ((0.06, 0.05, 0.04), (0.25, 0.18, 0.1), (0.5, 0.5, 0.5))
_SIGNS = ((0.1, 0.25, 0.7), (0.8, 0.1, 0.1), (0.9, 0.9, 0.9))


def _rgb_tables(L: _Layout, rng: np.random.Generator):
    """Per part: albedo (P, 3), emission (P, 3) and texture strength (P,)."""
    night = L.night
    P = len(L.kinds)
    base = np.zeros((P, 3), np.float64)
    amp = np.zeros(P)
    tex = np.zeros(P, np.float32)
    emit = np.zeros((P, 3), np.float32)
    u = rng.random(16)
    walk = ((0.58, 0.56, 0.53), (0.62, 0.45, 0.4), (0.5, 0.5, 0.5))[int(u[0] * 3)]
    verge = ((0.28, 0.36, 0.18), (0.4, 0.36, 0.25), (0.22, 0.3, 0.15))[int(u[1] * 3)]
    wall = ((0.7, 0.66, 0.58), (0.55, 0.55, 0.56), (0.6, 0.38, 0.3), (0.82, 0.8, 0.76),
            (0.4, 0.42, 0.45))[int(u[2] * 5)]
    yellow_bump = u[3] < 0.6
    road = 0.33 * (0.7 + 0.55 * u[4])
    bg = {SKY: ((0.6, 0.7, 0.85), 0.0, 0.0), SKYLINE: ((0.5, 0.54, 0.6), 0.15, 0.1), VERGE: (verge, 0.15, 0.35),
          SIDEWALK: (walk, 0.1, 0.15), ROAD: ((road, road, road * 1.06), 0.08, 0.12),
          MARKING: ((0.85, 0.85, 0.82), 0.08, 0.06), CURB: ((0.72, 0.72, 0.7), 0.1, 0.12),
          BUMP: ((0.8, 0.68, 0.15) if yellow_bump else (0.2, 0.2, 0.2), 0.1, 0.08),
          BUMP_STRIPE: ((0.1, 0.1, 0.1) if yellow_bump else (0.9, 0.9, 0.88), 0.05, 0.05),
          WALL: (wall, 0.15, 0.15), WINDOW: ((0.16, 0.2, 0.26), 0.2, 0.1), WINDOW_LIT: ((0.2, 0.18, 0.12), 0.0, 0.05),
          HEDGE: ((0.14, 0.28, 0.1), 0.2, 0.45), GUARDRAIL: ((0.72, 0.74, 0.76), 0.08, 0.06),
          POST: ((0.55, 0.56, 0.58), 0.1, 0.05)}
    for pid, (c, a, t) in bg.items():
        base[pid], amp[pid], tex[pid] = c, a, t
    if night:
        emit[WINDOW_LIT] = np.array((1.0, 0.8, 0.5)) * (0.35 + 0.35 * u[5])
    uo = rng.random((max(1, len(L.objects)), 4))
    colours = {}
    for i, ob in enumerate(L.objects):
        k = ob["kind"]
        if k == "car":
            colours[i] = _PAINTS[ob["paint"]][0]
        elif k == "person":
            skin = tuple(c * (0.45 + 0.6 * uo[i, 0]) for c in _SKIN)
            colours[i] = (_CLOTHES[ob["top"]], _CLOTHES[ob["bottom"]], skin, _HAIR[int(uo[i, 1] * 3)])
        elif k == "bike":
            colours[i] = _CLOTHES[ob["colour"]]
        elif k == "car_stop":
            colours[i] = (0.85, 0.72, 0.15) if ob["painted"] else (0.6, 0.6, 0.58)
        elif k == "sign":
            colours[i] = _SIGNS[int(uo[i, 2] * 3)]
    which = {"clothes_top": 0, "clothes_bottom": 1, "skin": 2, "hair": 3}
    up = rng.random((P, 2))
    for pid in range(_FIRST_OBJECT, P):
        kind, o = L.kinds[pid], L.objs[pid]
        c, a, t = _RGB_KINDS[kind]
        if c is None:
            c, a = colours[o], 0.1 if kind != "skin" else 0.03
            if kind in which:
                c = c[which[kind]]
        base[pid], amp[pid], tex[pid] = c, a, t
        if kind == "car_window" and not night:
            base[pid] += 0.2 * up[pid, 0]  # the sky's reflection
        elif kind == "plate" and up[pid, 0] < 0.3:
            base[pid] = (0.85, 0.78, 0.2)
        if kind in _EMIT_KINDS and (L.objects[o].get("lights") if kind != "lamp" else night):
            colour, lo, hi = _EMIT_KINDS[kind]
            emit[pid] = np.array(colour) * (lo + (hi - lo) * up[pid, 1])
    jitter = 1.0 + amp[:, None] * (2.0 * rng.random((P, 3)) - 1.0)
    alb = (np.clip(base * jitter, 0.0, 1.0) * np.array(L.shade)[:, None]).astype(np.float32)
    return alb, emit, tex


def render_rgb(L: _Layout, rng: np.random.Generator) -> np.ndarray:
    """The RGB rendering (H, W, 3) float32 in [0, 1]."""
    H, W = L.H, L.W
    alb, emit, tex = _rgb_tables(L, rng)
    part = L.part
    rs = int(min(H, math.ceil(L.yh)))          # rows that may hold sky
    ys = np.arange(rs, dtype=np.float32)[:, None, None] + np.float32(0.5)
    t = np.clip((L.yh - ys) / max(L.yh, 1.0), 0.0, 1.0)  # 0 at the horizon, 1 at the top
    sky = part[:rs] == SKY
    depth = L.depth_map()
    texture = np.float32(0.6) * _smooth_noise(rng, H, W, 6) + np.float32(0.4) * _noise(rng, (H, W))
    lum = np.float32(1.0) + tex.take(part) * texture
    if not L.night:
        light = lum * L.vertical_shade(1.1 * rng.uniform(0.85, 1.1), 0.72 * rng.uniform(0.85, 1.1))
        light = np.where(part < _FIRST_OBJECT, light * L.shadow, light)
        img = alb.take(part, axis=0) * light[..., None]
        horizon = np.clip(np.array((0.78, 0.83, 0.9)) * rng.uniform(0.9, 1.1, 3), 0, 1).astype(np.float32)
        zenith = np.array((0.62, 0.64, 0.68)) if L.env["sun"] < 0.45 else np.clip(
            np.array((0.3, 0.5, 0.85)) * rng.uniform(0.85, 1.15, 3), 0, 1)
        clouds = np.clip(_smooth_noise(rng, rs, W, 10) * np.float32(rng.uniform(0.1, 0.3)), 0.0, None)
        sky_rgb = horizon + (zenith.astype(np.float32) - horizon) * t + clouds[..., None]
        np.copyto(img[:rs], sky_rgb, where=sky[..., None])
        haze = np.float32(1.0) - np.exp(depth * np.float32(-1.0 / rng.uniform(150.0, 400.0)))
        haze[:rs][sky] = 0.0
        img += (horizon - img) * haze[..., None]
        img = _blur(img, 0.45 * L.scale)
        img *= np.float32(rng.uniform(0.9, 1.1))
        img += _noise(rng, (H, W, 3)) * np.float32(0.012)
        gamma = rng.uniform(0.9, 1.1)
    else:
        Zc = np.where(np.isfinite(depth), depth, np.float32(1e3))
        Zc[:rs][sky] = 1e3
        X = (np.arange(W, dtype=np.float32)[None, :] + np.float32(0.5 - L.cx)) * Zc * np.float32(1.0 / L.f)
        # Ambient light, the car's own low beam (a cone ahead, fading with distance) and pools of street light.
        beam = np.exp(-np.square(X / (np.float32(0.35) * Zc + np.float32(0.8)))) / (
            np.float32(1.0) + np.square(Zc * np.float32(1 / 14.0)))
        beam[Zc < 2.0] = 0.0
        light = np.float32(rng.uniform(0.02, 0.06)) + np.float32(rng.uniform(0.4, 0.8)) * beam
        for lx, lz in L.lamps:
            d2 = np.square(X - np.float32(lx)) + np.square(Zc - np.float32(lz))
            light += np.float32(rng.uniform(0.3, 0.7)) * np.exp(d2 * np.float32(-0.5 / rng.uniform(3.0, 5.5) ** 2))
        img = alb.take(part, axis=0) * (lum * light)[..., None]
        glow = (np.array((0.12, 0.09, 0.06)) * rng.uniform(0.3, 1.0)).astype(np.float32)  # city glow
        sky_rgb = np.array((0.015, 0.02, 0.035), np.float32) * (1 - t) + glow * np.exp(-6 * t)
        np.copyto(img[:rs], sky_rgb, where=sky[..., None])
        e = emit.take(part, axis=0)
        img += e + np.float32(0.5) * _blur(e, 1.2 * L.scale) + np.float32(0.8) * _blur(e, 4.0 * L.scale)
        img = _blur(img, 0.6 * L.scale)
        img *= np.float32(rng.uniform(1.0, 1.6))
        img += _noise(rng, (H, W, 1)) * np.float32(rng.uniform(0.03, 0.06)) + _noise(rng, (H, W, 3)) * np.float32(0.015)
        gamma = rng.uniform(0.75, 0.9)
    return _to_8bit(img, gamma)


def _temperatures(L: _Layout, rng: np.random.Generator):
    """Per part: temperature in deg C (P,) and texture strength (P,), and the sky's temperatures."""
    air, sun, night = L.env["air"], L.env["sun"], L.night
    rng = _Draws(rng)
    P = len(L.kinds)
    temp = np.full(P, air, np.float32)
    tex = np.zeros(P, np.float32)
    road = air + (sun * rng.uniform(6.0, 14.0) if not night else rng.uniform(2.0, 7.0))
    walk = air + (sun * rng.uniform(4.0, 9.0) if not night else rng.uniform(1.0, 4.0))
    bg = {SKYLINE: (air - rng.uniform(2.0, 6.0), 0.8), VERGE: (air + (sun * 3 if not night else -3) +
                                                                rng.uniform(-1.5, 1.5), 0.8),
          SIDEWALK: (walk, 0.35), ROAD: (road, 0.35), MARKING: (road - (sun * 5 if not night else 1.5), 0.3),
          CURB: (air + (sun * rng.uniform(4, 9) if not night else rng.uniform(0.5, 3.0)), 0.4),
          BUMP: (road - (sun * rng.uniform(1, 4) if not night else rng.uniform(0.5, 2.0)), 0.3),
          BUMP_STRIPE: (road - (sun * rng.uniform(2, 5) if not night else rng.uniform(1.0, 2.5)), 0.3),
          WALL: (air + (sun * rng.uniform(0, 8) if not night else rng.uniform(0.5, 4.0)), 0.5),
          WINDOW: (air - rng.uniform(3.0, 8.0), 0.5), WINDOW_LIT: (air + rng.uniform(1.0, 4.0), 0.3),
          HEDGE: (air - (rng.uniform(0, 2) if not night else rng.uniform(2, 4)), 0.8),
          GUARDRAIL: (air - rng.uniform(1.5, 4.0) + sun * 3, 0.2), POST: (air - rng.uniform(0.5, 3.0) + sun * 2, 0.2)}
    for pid, (c, t) in bg.items():
        temp[pid], tex[pid] = c, t
    sky = (air - rng.uniform(25.0, 40.0), air - rng.uniform(6.0, 12.0))  # zenith, horizon
    temp[SKY] = sky[1]
    obj_t = {}
    for i, ob in enumerate(L.objects):
        k = ob["kind"]
        if k == "car":
            dark = _PAINTS[ob["paint"]][1]
            body = air + sun * (3.0 + 9.0 * dark) * rng.uniform(0.7, 1.2) - (rng.uniform(0.0, 2.0) if night else 0)
            if ob["moving"]:
                body += rng.uniform(5.0, 12.0)  # the engine's and the exhaust's heat through the body
            obj_t[i] = body
        elif k == "person":
            skin = min(35.5, 30.0 + 0.15 * air + rng.uniform(-0.8, 0.8))
            obj_t[i] = (skin, rng.uniform(2.5, 7.0))
        elif k == "bike":
            obj_t[i] = air + (rng.uniform(6.0, 14.0) if ob["scooter"] and ob["moving"] else 0.0)
    for pid in range(_FIRST_OBJECT, P):
        kind, o = L.kinds[pid], L.objs[pid]
        ob = L.objects[o]
        t, x = air, 0.3
        if kind == "car_body":
            t, x = obj_t[o] + (rng.uniform(-1.5, 0.5) if L.shade[pid] < 1 else 0.0), 0.6
        elif kind == "car_window":
            t = air - rng.uniform(2.0, 7.0) + (rng.uniform(0, 3) if ob["moving"] else 0)
        elif kind == "car_wheel":
            t = air + (rng.uniform(10.0, 22.0) if ob["moving"] else sun * 5 + rng.uniform(0, 2))
        elif kind in ("car_light_rear", "car_light_front"):
            t = obj_t[o] + (rng.uniform(5.0, 15.0) if ob["lights"] else 0.0)
        elif kind == "plate":
            t = obj_t[o] - rng.uniform(0.5, 3.0)
        elif kind == "grille":
            t = obj_t[o] + (rng.uniform(15.0, 30.0) if ob["moving"] else rng.uniform(0, 2))
        elif kind == "exhaust":
            t = obj_t[o] + (rng.uniform(25.0, 50.0) if ob["moving"] else 0.0)
        elif kind == "skin":
            t, x = obj_t[o][0], 0.3
        elif kind == "clothes_top":
            t, x = obj_t[o][0] - obj_t[o][1] + sun * rng.uniform(0, 3), 0.5
        elif kind == "clothes_bottom":
            t, x = obj_t[o][0] - obj_t[o][1] - rng.uniform(0.5, 2.5) + sun * rng.uniform(0, 3), 0.5
        elif kind == "hair":
            t = obj_t[o][0] - rng.uniform(3.0, 7.0)
        elif kind == "bike_frame":
            t = air - rng.uniform(0.0, 2.0) + sun * 2
        elif kind == "bike_body":
            t = obj_t[o] + sun * 3
        elif kind == "bike_tyre":
            t = air + sun * 4 + (rng.uniform(1, 4) if ob["moving"] else 0)
        elif kind in ("cone", "cone_base"):
            t = air + sun * rng.uniform(1.0, 5.0) + rng.uniform(-1.0, 1.0)
        elif kind == "cone_stripe":
            t = air + sun * rng.uniform(0.0, 3.0) - rng.uniform(0.0, 1.5)
        elif kind == "car_stop":
            t = air + (sun * rng.uniform(3.0, 8.0) if not night else rng.uniform(0.5, 2.5)) + (L.shade[pid] - 1) * 4
        elif kind == "trunk":
            t = air + sun * 2 + rng.uniform(-1, 1)
        elif kind == "foliage":
            t, x = air - rng.uniform(0.0, 3.0), 1.2
        elif kind in ("pole", "sign"):
            t = air - rng.uniform(1.0, 4.0) + sun * 2
        elif kind == "lamp":
            t = air + (rng.uniform(15.0, 35.0) if night else 0.0)
        temp[pid], tex[pid] = t, x
    return temp, tex, sky


def render_thermal(L: _Layout, rng: np.random.Generator) -> np.ndarray:
    """The thermal rendering (H, W) float32 in [0, 1]: temperatures seen by a microbolometer with automatic gain."""
    H, W = L.H, L.W
    temp, tex, (t_zenith, t_horizon) = _temperatures(L, rng)
    part = L.part
    texture = np.float32(0.7) * _smooth_noise(rng, H, W, 7) + np.float32(0.3) * _noise(rng, (H, W))
    T = temp.take(part) + tex.take(part) * texture
    # The sky: cold overhead, warmer towards the horizon (a longer path through the air).
    rs = int(min(H, math.ceil(L.yh)))
    ys = np.arange(rs, dtype=np.float32)[:, None] + np.float32(0.5)
    t = np.sqrt(np.clip((L.yh - ys) / max(L.yh, 1.0), 0.0, 1.0))
    sky = part[:rs] == SKY
    T[:rs][sky] = np.broadcast_to(np.float32(t_horizon) + np.float32(t_zenith - t_horizon) * t, (rs, W))[sky]
    # The ground: emissivity falls at grazing angles, so the far ground looks cooler; cast shadows cool it by day.
    r0, Zg = L._ground
    is_ground = np.zeros(len(temp), np.float32)
    is_ground[list(_GROUND_PARTS)] = 1.0
    ground = is_ground.take(part[r0:])
    cool = ((1.0 - np.exp(-Zg / 60.0)) * ((temp[ROAD] - t_horizon) * 0.35)).astype(np.float32)
    if not L.night:
        cool = cool + (np.float32(1.0) - L.shadow[r0:]) * np.float32(L.env["sun"] * rng.uniform(8.0, 14.0))
    T[r0:] -= ground * cool
    T = _blur(T, rng.uniform(0.8, 1.1) * L.scale)
    # Automatic gain as a camera's display does it: half a linear map of the frame's range, half a coarse
    # histogram equalisation (through the frame's quartiles), so large areas spread over the grey levels.
    sample = T[::2, ::2].ravel()  # percentiles of every fourth pixel (nearest rank)
    ranks = (np.array([0.01, 0.25, 0.5, 0.75, 0.997]) * (sample.size - 1)).round().astype(np.intp)
    q = np.partition(sample, ranks)[ranks].astype(np.float64)
    lo, hi = q[0] - rng.uniform(0.0, 2.0), q[4] + rng.uniform(1.0, 4.0)
    hi = max(hi, lo + 8.0)
    knots = [lo]
    for k in (q[1], q[2], q[3], hi):  # knots at least an eighth of the range apart: no stretching of flat areas
        knots.append(max(k, knots[-1] + (hi - lo) / 8))
    # The display curve as a table over the range (1,024 steps, finer than the 8-bit output).
    span = knots[-1] - lo
    grid = np.linspace(lo, knots[-1], 1024)
    curve = 0.55 * np.interp(grid, knots, (0.05, 0.275, 0.5, 0.725, 0.95)) + 0.4 * (grid - lo) / span + 0.0225
    idx = np.clip((T - np.float32(lo)) * np.float32(1023 / span) + np.float32(0.5), 0, 1023).astype(np.intp)
    img = curve.astype(np.float32).take(idx)
    img += _noise(rng, (H, W)) * np.float32(rng.uniform(0.01, 0.02))
    img += _noise(rng, (1, W)) * np.float32(0.008)  # the fixed column pattern
    xs = (np.arange(W, dtype=np.float32) + np.float32(0.5)) / np.float32(W) - np.float32(0.5)
    yv = (np.arange(H, dtype=np.float32) + np.float32(0.5)) / np.float32(H) - np.float32(0.5)
    img += np.float32(0.04) * (np.float32(0.25) - (xs[None, :] ** 2 + yv[:, None] ** 2))  # vignetting
    return _to_8bit(img)


def _rngs(seed: int, split: str, index: int):
    base = [int(seed), _SPLIT_CODES[split], int(index)]
    return (np.random.default_rng(base + [0]), np.random.default_rng(base + [1]), np.random.default_rng(base + [2]))


def render_scene(seed: int, split: str, index: int, size: tuple[int, int] = (96, 128), rgb: bool = True,
                 thermal: bool = True, fov: tuple[float, float] | None = None) -> Scene:
    """Scene ``index`` of ``split`` (``train``, ``val`` or ``test``), rendered at ``size`` (height, width).

    The layout, the RGB rendering and the thermal rendering each have their own random stream seeded from
    ``(seed, split, index)``, so a scene's RGB image is the same whether its thermal image is rendered or not.
    ``fov``: the lens's range of horizontal fields of view in degrees (``None``: version v1's lens).
    """
    night = scene_is_night(seed, split, index)
    r_layout, r_rgb, r_thermal = _rngs(seed, split, index)
    L = _Layout(r_layout, size, night, fov)
    return Scene(mask=L.mask(), night=night,
                 rgb=render_rgb(L, r_rgb).transpose(2, 0, 1) if rgb else None,
                 thermal=render_thermal(L, r_thermal)[None] if thermal else None)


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
                 description: str = "", fov: tuple[float, float] | None = None):
        """``count`` is the number of scenes of the split the scenes come from (``test`` for ``test_day`` and
        ``test_night``: its even, respectively odd, indexes). ``fov``: the lens (see :func:`render_scene`)."""
        self.seed, self.split, self.size, self.modality = int(seed), split, tuple(size), check_modality(modality)
        self.fov = None if fov is None else (float(fov[0]), float(fov[1]))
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
        return render_scene(self.seed, self.base_split, self._index(i), self.size, fov=self.fov)

    def target(self, i: int) -> torch.Tensor:
        """The mask of item ``i`` (int64, (H, W)) from the layout alone, without rendering."""
        mask = render_mask(self.seed, self.base_split, self._index(i), self.size, self.fov)
        return torch.from_numpy(mask.astype(np.int64))

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        m = self.modality
        sc = render_scene(self.seed, self.base_split, self._index(i), self.size, rgb=m != "thermal",
                          thermal=m != "rgb", fov=self.fov)
        image = sc.thermal if m == "thermal" else sc.rgb if m == "rgb" else np.concatenate([sc.rgb, sc.thermal])
        return torch.from_numpy(np.ascontiguousarray(image, np.float32)), torch.from_numpy(sc.mask.astype(np.int64))


class SyntheticDrivingSource(DataSource):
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
            version: ``v1`` (the default: the scenes every table of docs/results.md was measured on, a wide lens
                of 64-71 degrees) or ``v2``, a candidate in calibration and not yet frozen (the same layouts seen
                through a thermal camera's usual lens, the field of view drawn from ``fov``; no learner has run on
                it; docs/segmentation_data.md).
            fov: ``[low, high]`` horizontal field of view in degrees, drawn uniformly per scene (version ``v2``
                only; default ``[40, 46]``).
        """

        modality: Modality = "rgb"
        seed: int = bounded(0, min=0)
        size: list[int] = field(default_factory=lambda: [96, 128])
        train: int = bounded(240, min=1, max=1_000_000)
        val: int = bounded(40, min=1, max=1_000_000)
        test: int = bounded(120, min=2, max=1_000_000)
        version: Version = "v1"
        fov: list[float] | None = None

        def check(self) -> None:
            check_modality(self.modality)
            if self.version not in VERSIONS:
                raise ValueError(f"version {self.version!r} is not one of {', '.join(VERSIONS)}")
            if self.fov is not None:
                if self.version == "v1":
                    raise ValueError(f"fov {self.fov!r} applies to version v2 only (v1's lens is fixed: "
                                     f"{V1_FOV[0]:.0f}-{V1_FOV[1]:.0f} degrees); drop fov or set version: v2")
                if len(self.fov) != 2 or not 5.0 <= self.fov[0] <= self.fov[1] <= 150.0:
                    raise ValueError(f"fov {self.fov!r} must be [low, high] degrees with 5 <= low <= high <= 150")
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
        ds = SyntheticDrivingScenes(c.seed, split, getattr(c, base), (h, w), c.modality, fov=c.lens())
        lens = (f"a {V1_FOV[0]:.0f}-{V1_FOV[1]:.0f} degree lens" if ds.fov is None
                else f"a {ds.fov[0]:g}-{ds.fov[1]:g} degree lens")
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

