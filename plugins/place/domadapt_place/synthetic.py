"""A synthetic multispectral route: a stand-in made from scikit-image's photographs, not KAIST.

The offline stand-in for the MDI experiment (Han et al., ICRA 2020): a reference map captured along a route in
RGB by daylight, queries captured later by a thermal camera on the same route. It is generated deterministically
from a seed, written in the VPR folder layout (``<root>/<split>/database/`` and ``<root>/<split>/queries/``,
positions in the file names as ``<frame>@<east>@<north>@.png``) and read back by the same loader as
:class:`~domadapt_place.data.VPRFolderSource`.

The world:

* The route is a gently curving street of ``route_length`` metres in a local east/north frame (origin at its
  start, heading east), lined on one side by a facade: a strip texture with structure at several scales,
  buildings 6-24 m long (each a crop of one of scikit-image's colour photographs at its own scale and tint, with
  a roofline against the sky), rows of windows 2-4 m apart, a pavement band of scikit-image's gravel texture,
  and the photographs' own detail.
* A side-looking camera drives along the route. Each frame has pose jitter: lateral offset (the distance to the
  facade, hence the scale), yaw (a perspective shift along the facade), zoom and a small roll. A view is the
  perspective projection of the facade plane, sampled with ``grid_sample`` for a whole batch of poses at once.
* ``database`` (the reference pass) is RGB by day: mild per-frame colour and brightness changes, 8-bit PNG.
* ``queries`` is thermal-like, at another time: the scene's grey levels are a non-monotonic function of the
  RGB scene (a smooth random curve of luminance plus a material term from the colour channels and a temperature
  per building; cold sky, cold or warm glass), with hot objects (cars and people at fixed places along the route)
  that appear in this pass only, then the sensor: half resolution, blur, per-frame drift, Gaussian noise and a
  fixed column pattern. Written as 16-bit PNG counts in 7,000-9,500 (:data:`THERMAL_COUNTS`), read with
  :func:`thermal_depth` (the source's default ``depth``).
* ``condition`` (``day``, ``dusk``, ``night``, ``snow``): the reference poses of each split in an appearance
  condition, frame-aligned with ``database`` (the same file names; ``day`` is the database pass itself), for FDN's
  protocol of several appearances of one route (Nordland's seasons). The facade is relit per condition (colour cast,
  brightness and contrast, street lamps and lit windows at night, a white pavement and grey sky in snow) and every
  frame gets an exposure change and sensor noise (snowflakes in ``snow``). Written on first use under
  ``<root>/conditions/<condition>/``; the route itself, its random streams and its cache name do not change.
* Query poses are drawn along the route independently of the reference poses (another spacing, offset, lane and
  jitter), so no query has a reference's pose. ``train`` and ``test`` are two traversals of the same route (the
  robot drove it twice): each split has its own reference and query passes.

With the defaults (400 m, references every 1.33 m, queries every 1.0 m, 96x128 px) each split holds 300
reference and 400 query images; generating the route takes a few seconds on two CPU cores (measured in
``docs/place_data.md``). The route is written into a temporary folder and renamed into place, so an interrupted
generation never leaves a half route; a folder holds ``params.json`` (what generated it) and ``README.txt``.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import math
import os
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from domadapt.plugin import DataError, DataSource, DepthNorm, bounded, check_split

from .data import PlaceImages, load_vpr_pass

__all__ = ["SyntheticRouteSource", "RouteWorld", "Poses", "THERMAL_COUNTS", "CONDITIONS", "thermal_depth",
           "route_params", "generate_route", "ensure_route", "ensure_condition", "generate_condition",
           "DESCRIPTION"]

DESCRIPTION = "synthetic multispectral route (a stand-in made from scikit-image's photographs, not KAIST)"
THERMAL_COUNTS = (7000, 9500)
# Bump when the generator's output changes, so cached routes of an older generator are not reused.
GENERATOR_VERSION = 1
# The appearance conditions of the reference poses (``condition``): ``day`` is the database pass itself.
CONDITIONS = ("day", "dusk", "night", "snow")
# Bump when a condition's rendering changes (only the conditions' folders are made again, never the route).
CONDITION_VERSION = 1
# The generator version of ``version: v2`` routes (domadapt_place.street); bump when its output changes.
STREET_VERSION = 1
# The options only ``version: v2`` reads (a v1 route's parameters leave them out).
_V2_OPTIONS = ("design_pool", "query_lane", "query_height", "query_yaw", "thermal_scale", "agc_lag")

_PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "stereo_motorcycle", "immunohistochemistry",
           "hubble_deep_field", "retina")
_HFOV_DEG = 70.0      # horizontal field of view
_FACADE_DISTANCE = 6.0  # metres from the route to the facade
_STRIP_HEIGHT = 12.0  # metres of facade the strip holds, centred on the camera's height
_GROUND = 2.2         # metres below the camera where the pavement begins
_MARGIN = 15.0        # metres of facade before the route's start and after its end
_PASS_MODALITY = {"database": "rgb", "queries": "thermal"}


def thermal_depth() -> DepthNorm:
    """The depth rule of the thermal pass: the fixed count range it is written in (7,000-9,500)."""
    return DepthNorm(rule="fixed", low=float(THERMAL_COUNTS[0]), high=float(THERMAL_COUNTS[1]))


@functools.lru_cache(maxsize=1)
def _photos() -> tuple[np.ndarray, ...]:
    """scikit-image's colour photographs as float32 (H, W, 3) in [0, 1], and its gravel texture (H, W)."""
    import skimage.data

    out = []
    for name in _PHOTOS:
        img = getattr(skimage.data, name)()
        img = img[0] if isinstance(img, tuple) else img  # stereo_motorcycle: (left, right, disparity)
        out.append(np.asarray(img[..., :3], dtype=np.float32) / 255.0)
    out.append(np.asarray(skimage.data.gravel(), dtype=np.float32) / 255.0)
    return tuple(out)


def _resize(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """(H, W[, C]) float image resized to (h, w[, C]) with antialiasing."""
    t = torch.from_numpy(np.ascontiguousarray(img))
    t = t.permute(2, 0, 1)[None] if t.ndim == 3 else t[None, None]
    t = F.interpolate(t, size=(h, w), mode="bilinear", antialias=True, align_corners=False)[0]
    return (t.permute(1, 2, 0) if img.ndim == 3 else t[0]).numpy()


def _tile_width(img: np.ndarray, w: int) -> np.ndarray:
    """``img`` repeated with alternate horizontal flips (seamless) until it is at least ``w`` wide."""
    parts, total, flip = [], 0, False
    while total < w:
        parts.append(img[:, ::-1] if flip else img)
        total += img.shape[1]
        flip = not flip
    return np.concatenate(parts, axis=1)


def _blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (N, C, H, W), reflecting at the borders."""
    r = max(1, int(math.ceil(2.5 * sigma)))
    k = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=x.dtype) / sigma) ** 2)
    k = k / k.sum()
    c = x.shape[1]
    x = F.conv2d(F.pad(x, (r, r, 0, 0), mode="reflect"), k.view(1, 1, 1, -1).repeat(c, 1, 1, 1), groups=c)
    return F.conv2d(F.pad(x, (0, 0, r, r), mode="reflect"), k.view(1, 1, -1, 1).repeat(c, 1, 1, 1), groups=c)


def _column(x) -> torch.Tensor:
    """Per-pose values as a float32 (N, 1, 1) tensor, to broadcast over a view's pixels."""
    return torch.as_tensor(np.asarray(x, dtype=np.float32))[:, None, None]


@dataclass
class Poses:
    """Camera poses of one traversal.

    Attributes:
        s: arc length along the route, metres.
        lateral: offset from the route away from the facade, metres.
        yaw: degrees (positive looks further along the route).
        zoom: focal length relative to the nominal one.
        roll: degrees.
        east, north: the camera's position in metres (rounded to 1 cm: what the file names say).
        height: metres above the nominal camera height (version ``v2``; ``None`` in ``v1``).
    """

    s: np.ndarray
    lateral: np.ndarray
    yaw: np.ndarray
    zoom: np.ndarray
    roll: np.ndarray
    east: np.ndarray
    north: np.ndarray
    height: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.s)


class RouteWorld:
    """The route, its facade strip (RGB by day, and the thermal scene at night) and the camera model.

    Args:
        seed: the world's seed (the route's shape, the facade, the hot objects, the thermal sensor).
        route_length: metres.
        image_size: (height, width) of a view in pixels; the strip's resolution follows it (about one strip
            pixel per view pixel at the nominal distance).
    """

    def __init__(self, seed: int, route_length: float, image_size: tuple[int, int]):
        self.seed = seed
        self.length = float(route_length)
        self.height, self.width = image_size
        self.tan_half = math.tan(math.radians(_HFOV_DEG) / 2)
        self.ppm = self.width / (2 * self.tan_half * _FACADE_DISTANCE)  # strip pixels per metre
        self.x0 = -_MARGIN
        self.strip_w = int(math.ceil((self.length + 2 * _MARGIN) * self.ppm))
        self.strip_h = int(math.ceil(_STRIP_HEIGHT * self.ppm))
        rng = np.random.default_rng(np.random.SeedSequence([seed, 7001]))
        self._make_route(rng)
        self.rgb, self.thermal = self._make_strips(rng)
        # The thermal camera's fixed column pattern: the same sensor for every query frame.
        self.column_pattern = rng.normal(0.0, 0.012, size=self.width).astype(np.float32)

    # -------------------------------------------------------------------------------------------- the route

    def _make_route(self, rng: np.random.Generator) -> None:
        # Heading: two slow sinusoids (bends every 100-250 m, at most ~30 degrees off east).
        step = 0.25
        self._s_grid = np.arange(0.0, self.length + step, step)
        amp = rng.uniform(0.15, 0.3, size=2)
        period = rng.uniform(100.0, 250.0, size=2)
        phase = rng.uniform(0, 2 * np.pi, size=2)
        heading = sum(a * np.sin(2 * np.pi * self._s_grid / p + ph) for a, p, ph in zip(amp, period, phase))
        heading = heading - heading[0]
        self._heading = heading
        de, dn = np.cos(heading) * step, np.sin(heading) * step
        self._east = np.concatenate([[0.0], np.cumsum((de[1:] + de[:-1]) / 2)])
        self._north = np.concatenate([[0.0], np.cumsum((dn[1:] + dn[:-1]) / 2)])

    def position(self, s: np.ndarray, lateral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """East and north (metres) of the camera at arc length ``s``, ``lateral`` metres off the route.

        The facade lies on the route's left; a positive offset moves the camera to the right, away from it.
        """
        e = np.interp(s, self._s_grid, self._east)
        n = np.interp(s, self._s_grid, self._north)
        h = np.interp(s, self._s_grid, self._heading)
        return e + lateral * np.sin(h), n - lateral * np.cos(h)

    # ------------------------------------------------------------------------------------------- the facade

    def _cols(self, x_from: float, x_to: float) -> slice:
        lo = int(np.clip(math.floor((x_from - self.x0) * self.ppm), 0, self.strip_w))
        hi = int(np.clip(math.ceil((x_to - self.x0) * self.ppm), 0, self.strip_w))
        return slice(lo, hi)

    def _make_strips(self, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """The facade by day (3, H, W) and its thermal scene at night (1, H, W), both in [0, 1]."""
        *photos, gravel = _photos()
        H, W, ppm = self.strip_h, self.strip_w, self.ppm
        # Every photograph brought once to the largest height a building uses (resizing the originals, up to
        # 1411 px, for every building would dominate the world's cost).
        photos = [_resize(p, int(2.2 * H), max(8, int(p.shape[1] * 2.2 * H / p.shape[0]))) for p in photos]
        y_up = _STRIP_HEIGHT / 2 - (np.arange(H) + 0.5) / ppm          # metres above the camera, per row
        x_m = self.x0 + (np.arange(W) + 0.5) / ppm                       # metres along the route, per column
        acc = np.zeros((H, W, 3), np.float32)
        weight = np.zeros((1, W, 1), np.float32)
        heat = np.zeros((H, W), np.float32)      # temperature terms that do not come from the colours
        heat_w = np.zeros((1, W), np.float32)
        sky = np.zeros((H, W), bool)
        glass = np.zeros((H, W), np.float32)
        fade = 0.6  # metres of cross-fade between buildings
        x = self.x0
        while x < self.x0 + W / ppm:
            length = rng.uniform(6.0, 24.0)
            cols = self._cols(x - fade, x + length + fade)
            n = cols.stop - cols.start
            photo = photos[rng.integers(len(photos))]
            scale = rng.uniform(1.0, 2.2) * H / photo.shape[0]
            ph, pw = max(H, int(photo.shape[0] * scale)), max(8, int(photo.shape[1] * scale))
            tex = _tile_width(_resize(photo, ph, pw), n + pw)
            oy, ox = rng.integers(0, ph - H + 1), rng.integers(0, tex.shape[1] - n + 1)
            tex = tex[oy:oy + H, ox:ox + n].copy()
            tex *= rng.uniform(0.75, 1.25, size=3).astype(np.float32)  # the building's paint
            # Windows: a grid 2-4 m by 2.5-3.5 m, glass dark and bluish.
            roof = rng.uniform(1.5, 5.0)
            xl = x_m[cols] - x
            if rng.random() < 0.75:
                px, py = rng.uniform(2.0, 4.0), rng.uniform(2.5, 3.5)
                fx, fy = rng.uniform(0.35, 0.6), rng.uniform(0.35, 0.55)
                win = ((np.mod(xl - rng.uniform(0, px), px) < fx * px)[None, :]
                       & (np.mod(y_up + _GROUND - 0.8, py) < fy * py)[:, None]
                       & (y_up > -_GROUND + 0.8)[:, None] & (y_up < roof - 0.4)[:, None])
                tint = np.array([0.18, 0.22, 0.3], np.float32) * rng.uniform(0.6, 1.6)
                tex[win] = 0.3 * tex[win] + 0.7 * tint
                glass[:, cols] = np.where(win, rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.0), glass[:, cols])
            above = (y_up > roof)[:, None] & np.ones((1, n), bool)
            sky[:, cols] |= above
            ramp = np.clip(np.minimum(xl + fade, length + fade - xl) / (2 * fade), 0, 1).astype(np.float32)
            acc[:, cols] += tex * ramp[None, :, None]
            weight[:, cols] += ramp[None, :, None]
            heat[:, cols] += rng.normal(0.0, 0.12) * ramp[None, :]  # the building's own temperature
            heat_w[:, cols] += ramp[None, :]
            x += length
        rgb = acc / np.maximum(weight, 1e-6)
        heat = heat / np.maximum(heat_w, 1e-6)
        # Sky above the roofline: a pale blue gradient.
        sky_rgb = np.stack([np.full(H, 0.62), np.full(H, 0.74), np.full(H, 0.9)], 1) - 0.04 * y_up[:, None] / 6
        rgb = np.where(sky[..., None], sky_rgb[:, None, :].astype(np.float32), rgb)
        # Pavement: grey-brown gravel, 2 strip pixels per gravel pixel row band.
        ground = y_up < -_GROUND
        gh = int(ground.sum())
        if gh:
            g = _tile_width(_resize(gravel, 2 * gh, 2 * gh), W)[:gh, :W]
            rgb[ground] = (0.25 + 0.5 * g)[..., None] * np.array([0.95, 0.9, 0.82], np.float32)
        # Large scale: slow light changes along the street (trees' shade, street width).
        rgb *= (1.0 + 0.15 * np.sin(2 * np.pi * x_m / rng.uniform(30, 50) + rng.uniform(0, 6.3)))[None, :, None]
        rgb = np.clip(rgb, 0.0, 1.0).astype(np.float32)
        thermal = self._thermal_scene(rng, rgb, heat, glass, sky, ground, x_m, y_up)
        # Kept for the appearance conditions (they draw nothing from ``rng``, so the passes above do not move).
        self.sky_mask, self.glass_mask = sky, glass != 0
        return (torch.from_numpy(rgb).permute(2, 0, 1).contiguous(),
                torch.from_numpy(thermal)[None].contiguous())

    def _thermal_scene(self, rng, rgb, heat, glass, sky, ground, x_m, y_up) -> np.ndarray:
        """The thermal scene (H, W) in [0, 1]: a non-monotonic function of the RGB scene, plus hot objects."""
        lum = 0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]
        # A smooth random curve of luminance with a full period over [0, 1]: never monotonic.
        k = np.arange(1, 4)
        amp = np.array([1.0, 0.45, 0.2]) * rng.uniform(0.7, 1.0, size=3)
        phase = rng.uniform(0, 2 * np.pi, size=3)
        curve = sum(a * np.sin(2 * np.pi * kk * lum + p) for a, kk, p in zip(amp, k, phase))
        material = rng.normal(0, 0.6) * (rgb[..., 0] - rgb[..., 2]) + rng.normal(0, 0.6) * (
            rgb[..., 1] - 0.5 * (rgb[..., 0] + rgb[..., 2]))
        t = 0.35 * curve + material + 1.6 * heat - 0.35 * glass
        t = np.where(ground[:, None], t + 0.25, t)
        lo, hi = np.percentile(t[~sky], [1, 99])
        t = 0.08 + 0.6 * np.clip((t - lo) / max(hi - lo, 1e-6), 0, 1)
        t = np.where(sky, 0.02 + 0.02 * (y_up[:, None] / 6), t)  # a clear night sky is the coldest thing seen
        t = _blur(torch.from_numpy(t.astype(np.float32))[None, None], 1.0)[0, 0].numpy()
        # Hot objects at fixed places (about one per 9 m): parked cars still warm, and people.
        for _ in range(max(1, int(self.length / 9))):
            xc = rng.uniform(0, self.length)
            yy = (y_up + _GROUND)[:, None]  # metres above the ground
            cols = self._cols(xc - 2.5, xc + 2.5)
            xx = x_m[cols][None, :] - xc
            if rng.random() < 0.55:  # a car: a warm body 4.2 x 1.4 m, its engine end hotter, warm wheels
                body = (np.abs(xx) < 2.1) & (yy > 0.25) & (yy < 1.4 - 0.25 * (np.abs(xx) > 1.2))
                hot = 0.55 + 0.3 * np.clip(xx * rng.choice([-1, 1]) / 2.1, 0, 1)
                wheels = np.exp(-(((np.abs(xx) - 1.35) / 0.3) ** 2 + ((yy - 0.3) / 0.3) ** 2))
                obj = np.maximum(np.where(body, hot, 0.0), 0.9 * wheels)
            else:  # a person: a warm blob 0.5 x 1.75 m
                obj = 0.85 * np.exp(-((xx / 0.25) ** 2 + ((yy - 0.9) / 0.85) ** 2) ** 2)
            t[:, cols] = np.maximum(t[:, cols], obj)
        return np.clip(t, 0.0, 1.0).astype(np.float32)

    # -------------------------------------------------------------------------------------------- the views

    def _ray_tangents(self, poses: Poses, h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The ray tangents (a to the right, b down) of every pixel of ``h`` x ``w`` views of ``poses``, after
        each pose's zoom and roll: two (N, h, w) tensors."""
        t = self.tan_half
        u = (2 * (torch.arange(w, dtype=torch.float32) + 0.5) / w - 1) * t
        v = (2 * (torch.arange(h, dtype=torch.float32) + 0.5) / h - 1) * t * h / w
        a0, b0 = u[None, None, :], v[None, :, None]
        roll, zoom = torch.deg2rad(_column(poses.roll)), _column(poses.zoom)
        cr, sr = torch.cos(roll) / zoom, torch.sin(roll) / zoom
        return a0 * cr - b0 * sr, a0 * sr + b0 * cr

    def _grid(self, poses: Poses) -> torch.Tensor:
        """Sampling grid (1, N*H, W, 2) of the views of ``poses`` on the strip (``grid_sample`` coordinates)."""
        H, W = self.height, self.width
        a, b = self._ray_tangents(poses, H, W)
        col = _column
        yaw, dist = torch.deg2rad(col(poses.yaw)), _FACADE_DISTANCE + col(poses.lateral)
        # The ray (a, b, 1) turned by the yaw about the vertical, cut with the facade plane at ``dist``.
        cy, sy = torch.cos(yaw), torch.sin(yaw)
        depth = dist / (cy - a * sy)  # the ray's length factor to the plane
        scale_x, scale_y = 2 * self.ppm / self.strip_w, 2 * self.ppm / self.strip_h
        grid = torch.empty(len(poses), H, W, 2)
        # x along the facade = s + depth * (a cos(yaw) + sin(yaw)); y below the camera = depth * b.
        grid[..., 0] = (col(poses.s) - self.x0 + depth * (a * cy + sy)) * scale_x - 1
        grid[..., 1] = (depth * b + _STRIP_HEIGHT / 2) * scale_y - 1
        return grid.reshape(1, -1, W, 2)

    def sample(self, strip: torch.Tensor, poses: Poses, batch: int = 128) -> torch.Tensor:
        """The views of ``poses`` on ``strip`` (C, Hs, Ws): float32 (N, C, H, W)."""
        out = []
        for i in range(0, len(poses), batch):
            sub = Poses(*(getattr(poses, f)[i:i + batch] for f in Poses.__dataclass_fields__
                          if getattr(poses, f) is not None))
            v = F.grid_sample(strip[None], self._grid(sub), mode="bilinear", padding_mode="border",
                              align_corners=False)
            out.append(v[0].reshape(strip.shape[0], len(sub), self.height, self.width).transpose(0, 1))
        return torch.cat(out) if out else torch.zeros(0, strip.shape[0], self.height, self.width)

    def render_rgb(self, poses: Poses, rng: np.random.Generator) -> np.ndarray:
        """Daylight RGB views: uint8 (N, H, W, 3), mild per-frame colour, brightness and gamma changes."""
        views = self.sample(self.rgb, poses)
        n = len(poses)
        gain = rng.normal(1.0, 0.04, size=(n, 3, 1, 1)) * rng.normal(1.0, 0.08, size=(n, 1, 1, 1))
        gamma = np.exp(rng.normal(0.0, 0.08, size=(n, 1, 1, 1)))
        noise = torch.from_numpy(rng.standard_normal(size=tuple(views.shape), dtype=np.float32))
        views = (views * torch.from_numpy(gain.astype(np.float32))).clamp_(0, 1)
        views = views.pow_(torch.from_numpy(gamma.astype(np.float32))).add_(noise, alpha=0.01)
        return views.clamp_(0, 1).mul_(255).round_().to(torch.uint8).permute(0, 2, 3, 1).numpy()

    def render_thermal(self, poses: Poses, rng: np.random.Generator) -> np.ndarray:
        """Thermal views as 16-bit counts (N, H, W) in :data:`THERMAL_COUNTS`: the thermal scene seen by a
        sensor of half the resolution, blurred, drifting per frame, with Gaussian and fixed column noise."""
        views = self.sample(self.thermal, poses)
        h, w = self.height, self.width
        # Half resolution, the optics' blur at that resolution, then back up (bilinear: blurs once more).
        low = _blur(F.interpolate(views, size=(max(2, h // 2), max(2, w // 2)), mode="area"), 0.6)
        views = F.interpolate(low, size=(h, w), mode="bilinear", align_corners=False)[:, 0]
        n = len(poses)
        drift = torch.from_numpy(rng.normal(0, 0.02, size=(n, 1, 1)).astype(np.float32))
        noise = torch.from_numpy(rng.standard_normal(size=(n, h, w), dtype=np.float32))
        views = views + drift + 0.015 * noise + torch.from_numpy(self.column_pattern)
        lo, hi = THERMAL_COUNTS
        return (lo + (hi - lo) * views).round_().clamp_(lo, hi).to(torch.int32).numpy().astype(np.uint16)

    # --------------------------------------------------------------------------------- appearance conditions

    def condition_strip(self, condition: str) -> torch.Tensor:
        """The facade by day (3, H, W) relit for ``condition`` (``dusk``, ``night``, ``snow``; ``day`` is the
        facade itself), in [0, 1]. Deterministic from the world's seed and the condition; nothing is drawn from
        the world's own random stream."""
        if condition == "day":
            return self.rgb
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 7002, CONDITIONS.index(condition)]))
        rgb = self.rgb.permute(1, 2, 0).numpy().astype(np.float64)
        H, W, ppm = self.strip_h, self.strip_w, self.ppm
        y_up = _STRIP_HEIGHT / 2 - (np.arange(H) + 0.5) / ppm
        x_m = self.x0 + (np.arange(W) + 0.5) / ppm
        top = ((y_up - y_up.min()) / (y_up.max() - y_up.min()))[:, None, None]  # 0 at the bottom row, 1 at the top
        sky = self.sky_mask[..., None]
        ground = (y_up < -_GROUND)[:, None, None]
        lum = (rgb @ np.array([0.299, 0.587, 0.114]))[..., None]
        if condition == "dusk":
            # A low sun: warm cast, darker and more contrasted, light changing slowly along the street; the sky an
            # orange-to-violet gradient.
            along = 0.8 + 0.3 * np.sin(2 * np.pi * x_m / rng.uniform(60, 90) + rng.uniform(0, 2 * np.pi))
            out = rgb ** 1.35 * np.array([1.05, 0.72, 0.46]) * 0.85 * along[None, :, None]
            sky_col = (1 - top) * np.array([0.98, 0.58, 0.3]) + top * np.array([0.36, 0.24, 0.52])
            out = np.where(sky, sky_col, out)
        elif condition == "night":
            # Dim blue ambient light, pools of warm light under street lamps every 14-22 m, some windows lit, a
            # black sky.
            out = 0.08 * rgb * np.array([0.6, 0.75, 1.2])
            lamps = np.cumsum(rng.uniform(14.0, 22.0, size=int((W / ppm) // 14) + 2)) + self.x0 - rng.uniform(0, 14)
            light = np.zeros(W)
            for xl in lamps:
                light += np.exp(-(((x_m - xl) / 3.5) ** 2))
            pool = light[None, :, None] * np.exp(-(((y_up + 0.5) / 3.0) ** 2))[:, None, None]
            out = out + 0.95 * rgb * pool * np.array([1.0, 0.78, 0.45])
            cell_x = np.floor((x_m - self.x0) / 1.5).astype(np.int64)
            cell_y = np.floor((y_up + _GROUND + 10.0) / 3.0).astype(np.int64)
            on = rng.random((int(cell_y.max()) + 1, int(cell_x.max()) + 1)) < 0.35
            lit = (self.glass_mask & on[cell_y][:, cell_x])[..., None]
            out = np.where(lit, (0.55 + 0.35 * lum) * np.array([1.0, 0.82, 0.5]), out)
            out = np.where(sky, np.array([0.015, 0.02, 0.045]) + 0.02 * (1 - top), out)
        elif condition == "snow":
            # Overcast and snowed in: colours washed out, low contrast and bright, a white pavement with a trace
            # of its texture, a flat grey sky.
            out = 0.4 * rgb + 0.6 * lum
            out = 0.5 * out + 0.5 * 0.8
            out = np.where(ground, 0.86 + 0.12 * (lum - 0.5) + np.array([0.0, 0.01, 0.03]), out)
            out = np.where(sky, 0.78 - 0.06 * top + np.zeros(3), out)
        else:  # pragma: no cover - the config accepts only CONDITIONS
            raise ValueError(f"unknown condition {condition!r}")
        out = np.clip(out, 0.0, 1.0).astype(np.float32)
        return torch.from_numpy(out).permute(2, 0, 1).contiguous()

    def render_condition(self, poses: Poses, condition: str, rng: np.random.Generator) -> np.ndarray:
        """Views of ``poses`` in ``condition``: uint8 (N, H, W, 3). Per frame: a small exposure change and the
        sensor's noise (strong at night); falling snowflakes in ``snow``."""
        return self._condition_sensor(self.sample(self.condition_strip(condition), poses), condition, rng)

    def _condition_sensor(self, views: torch.Tensor, condition: str, rng: np.random.Generator) -> np.ndarray:
        """The camera of the appearance conditions on views (N, 3, H, W) in [0, 1]: uint8 (N, H, W, 3)."""
        n, h, w = views.shape[0], self.height, self.width
        gain = torch.from_numpy(rng.normal(1.0, 0.05, size=(n, 1, 1, 1)).astype(np.float32))
        sigma = {"day": 0.01, "dusk": 0.015, "night": 0.035, "snow": 0.01}[condition]
        noise = torch.from_numpy(rng.standard_normal(size=(n, 3, h, w), dtype=np.float32))
        views = (views * gain).add_(noise, alpha=sigma)
        if condition == "snow":
            flakes = torch.from_numpy((rng.random(size=(n, 1, h, w)) < 0.004).astype(np.float32))
            flakes = _blur(flakes, 0.7) * 6.0
            views = views + flakes.clamp_(0, 1) * (0.97 - views)
        return views.clamp_(0, 1).mul_(255).round_().to(torch.uint8).permute(0, 2, 3, 1).numpy()

    # ------------------------------------------------------------------------------------------------ poses

    def traversal(self, spacing: float, rng: np.random.Generator, lateral: float, yaw: float, zoom: float,
                  roll: float, lane: float = 0.0) -> Poses:
        """A drive along the route: one frame every ``spacing`` metres (from a random start, with +-25%
        jitter), each with uniform pose jitter of the given magnitudes about the ``lane`` offset."""
        n = max(1, int(self.length // spacing))
        s = rng.uniform(0, spacing) + spacing * np.arange(n) + rng.uniform(-0.25, 0.25, n) * spacing
        s = np.clip(s, 0.0, self.length)
        lat = lane + rng.uniform(-lateral, lateral, n)
        return self._poses(s, lat, rng.uniform(-yaw, yaw, n), np.exp(rng.uniform(-zoom, zoom, n)),
                           rng.uniform(-roll, roll, n))

    def _poses(self, s, lat, yaw, zoom, roll) -> Poses:
        east, north = self.position(s, lat)
        return Poses(s, lat, yaw, zoom, roll, np.round(east, 2), np.round(north, 2))


def _apart(q: Poses, ref: Poses, world: RouteWorld) -> Poses:
    """``q`` with any frame closer than 5 cm (along the route) to a reference frame moved 10 cm on: no query
    shares a reference's pose."""
    s = q.s.copy()
    near = np.min(np.abs(s[:, None] - ref.s[None, :]), axis=1) < 0.05
    s[near] = np.where(s[near] + 0.1 <= world.length, s[near] + 0.1, s[near] - 0.1)
    return world._poses(s, q.lateral, q.yaw, q.zoom, q.roll)


# -------------------------------------------------------------------------------------------- the source


class SyntheticRouteSource(DataSource):
    """One pass of the synthetic multispectral route (a stand-in made from scikit-image's photographs, not KAIST).

    ``pass_name: database`` is the RGB reference map, ``queries`` the thermal queries; both splits are
    traversals of the same route (``train`` the first drive, ``test`` the evaluated one). The route is generated
    on first use under ``root`` and reused while its parameters match.
    """

    @dataclass
    class Config:
        """Options of the synthetic route.

        Attributes:
            root: where the route is written; null: ``~/.cache/domadapt/synthetic_route/<hash of the generation
                options>`` (``$XDG_CACHE_HOME`` is honoured).
            pass_name: ``database`` (RGB reference) or ``queries`` (thermal).
            seed: seeds the world and every traversal.
            route_length: metres of route.
            ref_spacing: metres between reference frames (so ``route_length / ref_spacing`` frames per split).
            query_spacing: metres between query frames.
            image_size: [height, width] of the views in pixels.
            lateral_jitter: the largest lateral offset of a frame, metres.
            yaw_jitter: the largest yaw, degrees.
            zoom_jitter: the largest log-zoom (0.08: focal length within about +-8%).
            roll_jitter: the largest roll, degrees.
            depth: how the 16-bit thermal counts are brought to [0, 1]; default the written range 7,000-9,500.
            condition: null (the pass as ``pass_name`` says), or the reference poses (``pass_name: database``)
                in an appearance condition: ``day`` (the database pass itself), ``dusk``, ``night`` or ``snow``
                (RGB renderings of the same poses, frame-aligned with the database pass: the same file names,
                positions and frames). Written under ``<root>/conditions/<condition>/`` on first use.
            version: which world: ``v2`` (the default: :mod:`domadapt_place.street`, terraces of repeated house
                designs, curb objects and a ground plane, two drives in different lanes, thermal from materials
                and a sensor model; calibrated on the raw baselines, docs/place_data.md) or ``v1`` (the route
                of the tables measured before it: a facade of scikit-image's photographs; the options below do
                not apply to it).
            design_pool: ``v2``: how many house designs the whole route's terraces draw from (fewer: more places
                look alike).
            query_lane: ``v2``: metres the query drive's other lane lies further from the facade than the
                reference's lane; the query drive changes between the two every 40-120 m.
            query_height: ``v2``: metres the query camera is mounted above the reference camera.
            query_yaw: ``v2``: degrees the query camera is turned along the route against the reference camera.
            thermal_scale: ``v2``: the thermal sensor's resolution as a fraction of ``image_size``.
            agc_lag: ``v2``: how much of the thermal camera's gain carries over from one frame to the next.
        """

        root: str | None = None
        pass_name: Literal["database", "queries"] = "database"
        seed: int = 0
        route_length: float = bounded(400.0, min=10.0, max=20000.0)
        ref_spacing: float = bounded(1.33, min=0.05)
        query_spacing: float = bounded(1.0, min=0.05)
        image_size: list[int] = field(default_factory=lambda: [96, 128])
        lateral_jitter: float = bounded(0.6, min=0.0, max=3.0)
        yaw_jitter: float = bounded(8.0, min=0.0, max=20.0)
        zoom_jitter: float = bounded(0.08, min=0.0, max=0.5)
        roll_jitter: float = bounded(2.0, min=0.0, max=15.0)
        depth: DepthNorm = field(default_factory=thermal_depth)
        condition: Literal["day", "dusk", "night", "snow"] | None = None
        version: Literal["v1", "v2"] = "v2"
        design_pool: int = bounded(4, min=1, max=64)
        query_lane: float = bounded(3.2, min=-3.0, max=8.0)
        query_height: float = bounded(0.3, min=-1.0, max=1.5)
        query_yaw: float = bounded(6.0, min=-20.0, max=20.0)
        thermal_scale: float = bounded(0.35, min=0.1, max=1.0)
        agc_lag: float = bounded(0.7, min=0.0, max=0.99)

        def check(self) -> None:
            if self.condition is not None and self.pass_name != "database":
                raise ValueError(f"condition {self.condition!r} renders the reference poses in another appearance, "
                                 f"so it needs pass_name: database (got {self.pass_name!r}); the thermal-like "
                                 f"queries take no condition")
            if len(self.image_size) != 2 or min(self.image_size) < 8:
                raise ValueError(f"image_size {self.image_size!r} must be [height, width], each at least 8")
            for name in ("ref_spacing", "query_spacing"):
                if getattr(self, name) > self.route_length / 2:
                    raise ValueError(f"{name} {getattr(self, name)} must be at most half the route_length "
                                     f"{self.route_length}")

    description = (DESCRIPTION + ": an RGB reference pass by day and a thermal-like 16-bit query pass at night "
                   "along one synthetic street, positions in metres; the reference poses also at dusk, at night "
                   "and in snow (condition)")

    @property
    def short_name(self) -> str:
        """The pass's name in tables: which rendering of the synthetic route it is."""
        if self.config.condition is not None:
            return f"route {self.config.condition}"
        return "route RGB" if self.config.pass_name == "database" else "route thermal-like"

    def route_root(self) -> Path:
        """The folder of the route these options generate."""
        return route_root(self.config)

    def load(self, split: str) -> PlaceImages:
        check_split(split, "the synthetic_route source")
        c = self.config
        root = ensure_route(c)
        if c.condition not in (None, "day"):
            folder = ensure_condition(c) / split
            return load_vpr_pass(folder, c.depth, f"{c.condition} images of the {split} split",
                                 f"delete {folder.parent} to render it again", description=(
                                     f"{DESCRIPTION}: the reference poses at {c.condition}, {split} traversal"))
        folder = root / split / c.pass_name
        modality = "RGB reference" if c.pass_name == "database" else "thermal-like 16-bit queries"
        return load_vpr_pass(folder, c.depth, f"{c.pass_name} images of the {split} split",
                             f"delete {root} to generate it again", description=(
                                 f"{DESCRIPTION}: {c.pass_name} pass ({modality}), {split} traversal"))

    @classmethod
    def conformance_example(cls, workdir: Path) -> dict[str, Any]:
        """A 12 m route of 32x32 views (12 frames per split and pass), generated under ``<workdir>/route`` here
        (about a second: the world's photographs), so that a load only reads its VPR folders."""
        options = {"root": str(workdir / "route"), "route_length": 12.0, "ref_spacing": 1.0, "query_spacing": 1.0,
                   "image_size": [32, 32]}
        ensure_route(cls.Config(**options))
        return options


def route_params(config: SyntheticRouteSource.Config) -> dict:
    """The options that decide the route's content (everything but where it goes and how it is read)."""
    d = asdict(config)
    for key in ("root", "pass_name", "depth", "condition"):  # a condition is rendered beside the route
        d.pop(key)
    if config.version == "v1":  # exactly the parameters v1 routes were written with, so their caches stay valid
        for key in _V2_OPTIONS + ("version",):
            d.pop(key)
        d["generator_version"] = GENERATOR_VERSION
    else:
        d["generator_version"] = STREET_VERSION
    return d


def _world(config: SyntheticRouteSource.Config) -> RouteWorld:
    """The world of ``config.version``."""
    c = config
    if c.version == "v1":
        return RouteWorld(c.seed, c.route_length, tuple(c.image_size))
    from .street import StreetOptions, StreetWorld  # street builds on this module's camera and poses

    return StreetWorld(c.seed, c.route_length, tuple(c.image_size),
                       StreetOptions(**{k: getattr(c, k) for k in _V2_OPTIONS}))


def _lane_changes(length: float, offset: float, rng: np.random.Generator):
    """The query drive's lane along the route: stretches of 40-120 m alternately in the reference's lane and
    ``offset`` metres further out, changing lanes over 15 m; a function of the arc length."""
    edges, lanes, s, lane = [0.0], [], 0.0, float(rng.random() < 0.5)
    while s < length:
        lanes.append(lane)
        s += rng.uniform(40.0, 120.0)
        edges.append(s)
        lane = 1.0 - lane
    knots_s, knots_v = [], []
    for (a, b), v in zip(zip(edges[:-1], edges[1:]), lanes):
        knots_s += [a + 7.5, b - 7.5]
        knots_v += [v, v]
    return lambda arc: offset * np.interp(arc, knots_s, knots_v)


def _traversals(config: SyntheticRouteSource.Config, world: RouteWorld, split_id: int) -> tuple:
    """The reference and query drives of one split and their random streams (the renderers draw on from them)."""
    c = config
    jitter = dict(lateral=c.lateral_jitter, yaw=c.yaw_jitter, zoom=c.zoom_jitter, roll=c.roll_jitter)
    rng_ref = np.random.default_rng(np.random.SeedSequence([c.seed, split_id, 0]))
    rng_q = np.random.default_rng(np.random.SeedSequence([c.seed, split_id, 1]))
    ref = world.traversal(c.ref_spacing, rng_ref, **jitter)
    if c.version == "v1":
        # The queries drive in another lane (offset by half the lateral jitter) at their own spacing.
        q = _apart(world.traversal(c.query_spacing, rng_q, lane=0.5 * c.lateral_jitter, **jitter), ref, world)
        return ref, q, rng_ref, rng_q
    q = world.traversal(c.query_spacing, rng_q, **jitter)
    lane = _lane_changes(world.length, c.query_lane, np.random.default_rng(np.random.SeedSequence(
        [c.seed, split_id, 3])))
    q = _apart(world._poses(q.s, q.lateral + lane(q.s), q.yaw, q.zoom, q.roll), ref, world)
    ref.height = np.zeros(len(ref))
    q.yaw = q.yaw + c.query_yaw
    q.height = np.full(len(q), c.query_height)
    return ref, q, rng_ref, rng_q


def route_root(config: SyntheticRouteSource.Config) -> Path:
    """``config.root``, or the cache folder named by the hash of :func:`route_params`."""
    if config.root is not None:
        return Path(config.root).expanduser()
    digest = hashlib.sha256(json.dumps(route_params(config), sort_keys=True).encode()).hexdigest()[:12]
    cache = Path(os.environ.get("XDG_CACHE_HOME") or "~/.cache").expanduser()
    return cache / "domadapt" / "synthetic_route" / digest


def _write_whole(folder: Path, generate) -> None:
    """``generate(tmp)`` into a temporary sibling of ``folder``, then renamed to it: a folder is there whole or not
    at all. When another process finished the same folder first, theirs is kept (the caller checks it)."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.partial-", dir=folder.parent))
    try:
        generate(tmp)
        try:
            os.rename(tmp, folder)
        except OSError:
            if not folder.exists():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def ensure_route(config: SyntheticRouteSource.Config) -> Path:
    """The route's folder, generated first when it is absent.

    Raises:
        DataError: when the folder exists but holds another route (other parameters) or something else.
    """
    root = route_root(config)
    params = route_params(config)
    if not root.exists():
        _write_whole(root, lambda tmp: generate_route(config, tmp))
    found = root / "params.json"
    if not found.is_file():
        raise DataError(f"{root} exists but holds no synthetic route (no params.json); delete it or set another "
                        f"root")
    try:
        written = json.loads(found.read_text())
    except (OSError, ValueError) as exc:
        raise DataError(f"{found} cannot be read ({exc}); delete {root} to generate the route again") from None
    if written != params:
        diff = sorted(k for k in set(params) | set(written) if params.get(k) != written.get(k))
        k = diff[0]
        raise DataError(f"{found}: the route there was generated with {k}={written.get(k)!r}, these options ask "
                        f"{k}={params.get(k)!r}; delete {root} or set another root")
    return root


def generate_route(config: SyntheticRouteSource.Config, out: Path) -> dict[str, int]:
    """Writes the route of ``config`` under ``out`` (both splits, both passes, ``params.json``, ``README.txt``).

    Returns:
        The number of images per ``<split>/<pass>``.
    """
    c = config
    world = _world(c)
    counts = {}
    for split_id, split in enumerate(("train", "test")):
        ref, q, rng_ref, rng_q = _traversals(c, world, split_id)
        for name, poses, images in (("database", ref, world.render_rgb(ref, rng_ref)),
                                    ("queries", q, world.render_thermal(q, rng_q))):
            _write_pass(out / split / name, poses, images)
            counts[f"{split}/{name}"] = len(poses)
    (out / "params.json").write_text(json.dumps(route_params(c), sort_keys=True, indent=1) + "\n")
    (out / "README.txt").write_text(_readme(c, counts))
    return counts


def pass_file_names(poses: Poses) -> list[str]:
    """The VPR file names of a pass: ``<frame>@<east>@<north>@.png`` (metres, 1 cm)."""
    return [f"{i:05d}@{e:.2f}@{n:.2f}@.png" for i, (e, n) in enumerate(zip(poses.east, poses.north))]


def _write_pass(folder: Path, poses: Poses, images: np.ndarray) -> None:
    folder.mkdir(parents=True)
    names = pass_file_names(poses)

    def save(i: int) -> None:
        Image.fromarray(images[i]).save(folder / names[i], compress_level=1)

    # Pillow's PNG encoder releases the GIL: two threads halve the time on two cores.
    with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
        list(pool.map(save, range(len(names))))
    with open(folder / "poses.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        height = poses.height is not None
        w.writerow(["filename", "x", "y", "frame", "s_m", "lateral_m", "yaw_deg", "zoom", "roll_deg"]
                   + (["height_m"] if height else []))
        for i, name in enumerate(names):
            w.writerow([name, f"{poses.east[i]:.2f}", f"{poses.north[i]:.2f}", i, f"{poses.s[i]:.6f}",
                        f"{poses.lateral[i]:.6f}", f"{poses.yaw[i]:.6f}", f"{poses.zoom[i]:.6f}",
                        f"{poses.roll[i]:.6f}"] + ([f"{poses.height[i]:.6f}"] if height else []))


def _readme(c: SyntheticRouteSource.Config, counts: dict[str, int]) -> str:
    lo, hi = THERMAL_COUNTS
    if c.version == "v1":
        head = [
            f"{DESCRIPTION[0].upper()}{DESCRIPTION[1:]}.",
            "",
            "Generated by domadapt_place.synthetic (the synthetic_route data source). This is NOT real sensor data:",
            "a facade strip assembled from scikit-image's sample photographs along a synthetic curving street,",
            "viewed by a simulated side-looking camera with pose jitter.",
            "",
            "  <split>/database/  RGB by day, 8-bit PNG (the reference map)",
            f"  <split>/queries/   thermal-like at night, 16-bit PNG counts {lo}-{hi}: grey levels a non-monotonic",
            "                     function of the scene, hot objects (cars, people) only here, half resolution,",
            "                     blur, drift, Gaussian and fixed column noise"]
        pose_fields, extra = "lateral offset, yaw, zoom, roll", ""
    else:
        head = [
            f"{DESCRIPTION[0].upper()}{DESCRIPTION[1:]}, version v2 (the street).",
            "",
            "Generated by domadapt_place.street (the synthetic_route data source, version: v2). This is NOT real",
            "sensor data: a rendered street of terraces of repeated house designs, shops, offices and gardens, with",
            "trees, lamp posts and parked cars at the curb and a road with markings, seen by a side-looking camera.",
            "",
            "  <split>/database/  RGB by day (sun shadows), 8-bit PNG (the reference map): the lane by the facade",
            f"  <split>/queries/   thermal after sunset, 16-bit PNG counts {lo}-{hi}: temperatures from materials,",
            f"                     a sensor at {c.thermal_scale:g} of the size with blur, automatic gain, vignetting",
            "                     and column noise; another drive (lanes changing, camera higher and turned),",
            "                     other parked cars and people"]
        pose_fields = "lateral offset, yaw, zoom, roll, height"
        extra = (f", {c.design_pool} house designs, query lane +{c.query_lane:g} m, camera +{c.query_height:g} m "
                 f"and {c.query_yaw:g} deg")
    lines = head + [
        "  file names         <frame>@<east m>@<north m>@.png, a local east/north frame (origin: the route's start)",
        f"  poses.csv          every frame's full pose (arc length, {pose_fields})",
        "  train / test       two traversals of the same route (the same street driven twice)",
        "",
        f"seed {c.seed}, route {c.route_length:g} m, reference every {c.ref_spacing:g} m, query every "
        f"{c.query_spacing:g} m, images {c.image_size[0]}x{c.image_size[1]} px (height x width){extra}",
        "images: " + ", ".join(f"{k} {v}" for k, v in counts.items()),
        f"read the queries with DepthNorm(rule='fixed', low={lo}, high={hi}).",
        "",
    ]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------- appearance conditions


def condition_params(config: SyntheticRouteSource.Config) -> dict:
    """What decides a condition's images: the route's parameters, the condition and its renderer's version."""
    return {**route_params(config), "condition": config.condition, "condition_version": CONDITION_VERSION}


def ensure_condition(config: SyntheticRouteSource.Config) -> Path:
    """The folder of ``config.condition`` (``<route root>/conditions/<condition>``, holding ``train/`` and
    ``test/``), rendered first when it is absent; the route itself is generated first if needed.

    Raises:
        DataError: when the folder exists but was rendered with other parameters.
    """
    root = ensure_route(config)
    folder = root / "conditions" / str(config.condition)
    params = condition_params(config)
    if not folder.exists():
        _write_whole(folder, lambda tmp: generate_condition(config, tmp))
    found = folder / "params.json"
    try:
        written = json.loads(found.read_text())
    except (OSError, ValueError) as exc:
        raise DataError(f"{found} cannot be read ({exc}); delete {folder} to render the condition again") from None
    if written != params:
        k = sorted(k for k in set(params) | set(written) if params.get(k) != written.get(k))[0]
        raise DataError(f"{found}: the condition there was rendered with {k}={written.get(k)!r}, these options ask "
                        f"{k}={params.get(k)!r}; delete {folder} to render it again")
    return folder


def generate_condition(config: SyntheticRouteSource.Config, out: Path) -> dict[str, int]:
    """Writes the reference poses of both splits in ``config.condition`` under ``out/<split>/`` (the database
    pass's file names, so positions and frames are the database's), with ``params.json``.

    Returns:
        The number of images per split.
    """
    c = config
    world = _world(c)
    counts = {}
    for split_id, split in enumerate(("train", "test")):
        # The database pass's poses: the same streams, drawn in the same order, as generate_route draws them.
        ref = _traversals(c, world, split_id)[0]
        rng = np.random.default_rng(np.random.SeedSequence([c.seed, split_id, 2, CONDITIONS.index(c.condition)]))
        _write_pass(out / split, ref, world.render_condition(ref, c.condition, rng))
        counts[split] = len(ref)
    (out / "params.json").write_text(json.dumps(condition_params(c), sort_keys=True, indent=1) + "\n")
    return counts
