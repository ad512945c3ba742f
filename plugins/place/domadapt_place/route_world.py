"""Version ``v1`` of the synthetic route: a facade strip of scikit-image's photographs along a curving street, its
thermal-like scene at night, the views of a flat facade, the RGB and thermal renderers, and the appearance
conditions (the facade relit, and the conditions' camera that version ``v2`` shares)."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from .route_drive import Poses, RouteDrive
from .route_imaging import _blur, _column, _photos, _resize, _tile_width

THERMAL_COUNTS = (7000, 9500)
# The appearance conditions of the reference poses (``condition``): ``day`` is the database pass itself.
CONDITIONS = ("day", "dusk", "night", "snow")

_HFOV_DEG = 70.0      # horizontal field of view
_FACADE_DISTANCE = 6.0  # metres from the route to the facade
_STRIP_HEIGHT = 12.0  # metres of facade the strip holds, centred on the camera's height
_GROUND = 2.2         # metres below the camera where the pavement begins
_MARGIN = 15.0        # metres of facade before the route's start and after its end


class RouteWorld(RouteDrive):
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
