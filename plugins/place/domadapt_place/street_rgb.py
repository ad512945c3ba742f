"""The street's RGB renderings (version ``v2``): the daylight reference views through an RGB camera (auto
exposure, vignetting, blur, noise), and the reference poses in the appearance conditions (dusk, night, snow)."""

from __future__ import annotations

import numpy as np
import torch

from .route_drive import Poses
from .route_imaging import _blur
from .street_layout import _FACADE, _H0, _LANE, _SETBACK, _TOP


class StreetRGB:
    """The RGB renderers of a :class:`~domadapt_place.street.StreetWorld`, by day and in the conditions."""

    # ---------------------------------------------------------------------------------------------- by day

    def day_strips(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The facade by day with the sun's shadows (3, H, W) and the reference pass's curb objects (4, H, W)."""
        rgb = self._facade_rgb * (1.0 - 0.45 * np.clip(self._shadow, 0, 1))[..., None]
        f_rgb, _, f_a = self.front["database"]
        front = np.concatenate([f_rgb, f_a[..., None]], -1)
        return (torch.from_numpy(np.clip(rgb, 0, 1).astype(np.float32)).permute(2, 0, 1).contiguous(),
                torch.from_numpy(front.astype(np.float32)).permute(2, 0, 1).contiguous())

    def render_rgb(self, poses: Poses, rng: np.random.Generator) -> np.ndarray:
        """Daylight RGB views of the reference pass: uint8 (N, H, W, 3). Auto exposure (smoothed over frames),
        mild colour changes, vignetting, the optics' blur and noise."""
        facade, front = self.day_strips()
        views = self._compose(poses, (self.height, self.width), self._height(poses), facade, front,
                              lambda x, w: self._ground(x, w)[0])
        return self._rgb_camera(views, rng)

    def _rgb_camera(self, views: torch.Tensor, rng: np.random.Generator) -> np.ndarray:
        n, _, h, w = views.shape
        mean = views.mean(dim=(1, 2, 3)).numpy()
        exposure = np.empty(n)
        level = float(mean[0]) if n else 0.5
        for i in range(n):  # auto exposure towards mid-grey, lagging the scene
            level = 0.6 * level + 0.4 * float(mean[i])
            exposure[i] = np.clip(0.45 / max(level, 1e-3), 0.6, 1.8) ** 0.5
        gain = rng.normal(1.0, 0.03, size=(n, 3, 1, 1)) * exposure[:, None, None, None]
        yy, xx = np.meshgrid(np.linspace(-1, 1, h), np.linspace(-1, 1, w), indexing="ij")
        vig = torch.from_numpy((1 - 0.12 * (xx ** 2 + yy ** 2) / 2).astype(np.float32))
        views = _blur(views, 0.5) * torch.from_numpy(gain.astype(np.float32)) * vig
        views = views + 0.012 * torch.from_numpy(rng.standard_normal(size=tuple(views.shape), dtype=np.float32))
        return views.clamp_(0, 1).mul_(255).round_().to(torch.uint8).permute(0, 2, 3, 1).numpy()

    # --------------------------------------------------------------------------------- appearance conditions

    def render_condition(self, poses: Poses, condition: str, rng: np.random.Generator) -> np.ndarray:
        """The reference poses in ``condition`` (``dusk``, ``night``, ``snow``): uint8 (N, H, W, 3), the reference
        pass's scene (its parked cars) relit, through the conditions' camera (exposure change, noise, snowflakes).
        ``night`` is dark but for the street lamps' pools of light, their heads and some lit windows; ``snow``
        covers the ground, the roofs, the canopies and the cars' roofs and washes the walls out."""
        facade, front, ground = self.condition_scene(condition)
        views = self._compose(poses, (self.height, self.width), self._height(poses), facade, front, ground)
        return self._condition_sensor(views, condition, rng)

    def condition_scene(self, condition: str):
        """The facade (3, H, W), the curb strip (4, H, W) and the ground function of ``condition``."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 7103, ("dusk", "night", "snow").index(
            condition)]))
        y = (self.y_up + _H0)[:, None]                     # metres above the ground, per row
        x = self.x_m[None, :]
        f_rgb, _, f_a = self.front["database"]
        top = np.clip(y / _TOP, 0, 1)[..., None]
        lamps = np.asarray(self.lamps, np.float64)

        def lamp_light(xx, height_or_w, ground: bool):
            """The lamps' light at ``xx`` along the route: on the ground by the distance ``w`` to the curb, on
            the walls and curb objects by the height."""
            if ground:
                d2 = (xx[..., None] - lamps) ** 2 + (height_or_w[..., None] - _SETBACK) ** 2
                return np.exp(-d2 / 3.5 ** 2).sum(-1)
            along = np.exp(-((xx[..., None] - lamps) / 3.5) ** 2).sum(-1)
            return along * np.exp(-((height_or_w - 2.5) / 3.0) ** 2)

        if condition == "dusk":
            # A low sun: a warm cast, darker and more contrasted, the light changing slowly along the street.
            period, phase = rng.uniform(60, 90), rng.uniform(0, 2 * np.pi)
            cast = np.array([1.05, 0.72, 0.46]) * 0.85

            def relight(rgb, xx):
                return rgb ** 1.35 * cast * (0.8 + 0.3 * np.sin(2 * np.pi * xx / period + phase))[..., None]

            along = 0.8 + 0.3 * np.sin(2 * np.pi * x / period + phase)
            facade = self._facade_rgb * (1.0 - 0.2 * np.clip(self._shadow, 0, 1))[..., None]
            facade = facade ** 1.35 * cast * along[..., None]
            sky = (1 - top) * np.array([0.98, 0.58, 0.3]) + top * np.array([0.36, 0.24, 0.52])
            facade = np.where(self.sky_mask[..., None], sky, facade)
            front = f_rgb ** 1.35 * cast * along[..., None]
        elif condition == "night":
            ambient = np.array([0.6, 0.75, 1.2]) * 0.08
            warm = np.array([1.0, 0.78, 0.45]) * 0.95

            def relight(rgb, xx, ww=None):
                light = lamp_light(xx, ww, True)[..., None]
                return rgb * ambient + rgb * light * warm

            light = lamp_light(np.broadcast_to(x, y.shape[:1] + x.shape[1:]), np.broadcast_to(y, y.shape[:1] +
                                                                                              x.shape[1:]), False)
            facade = self._facade_rgb * ambient + self._facade_rgb * light[..., None] * warm
            lum = self._facade_rgb @ np.array([0.299, 0.587, 0.114])
            cell_x = np.floor((self.x_m - self.x0) / 1.5).astype(np.int64)
            cell_y = np.floor((self.y_up + 20.0) / 3.0).astype(np.int64)
            on = rng.random((int(cell_y.max()) + 1, int(cell_x.max()) + 1)) < 0.35
            lit = self.glass_mask & on[cell_y][:, cell_x]
            facade = np.where(lit[..., None], (0.55 + 0.35 * lum[..., None]) * np.array([1.0, 0.82, 0.5]), facade)
            facade = np.where(self.sky_mask[..., None], np.array([0.015, 0.02, 0.045]) + 0.02 * (1 - top), facade)
            front = f_rgb * ambient + f_rgb * light[..., None] * warm
            front = np.where(self.lamp_mask[..., None], np.array([1.0, 0.92, 0.7]), front)
        else:  # snow
            def washed(rgb):
                lum = rgb @ np.array([0.299, 0.587, 0.114])
                return 0.5 * (0.4 * rgb + 0.6 * lum[..., None]) + 0.4

            facade = washed(self._facade_rgb)
            white = 0.9 + 0.05 * self._noise[..., None] * np.array([1.0, 1.0, 1.0])
            facade = np.where(self.roof_mask[..., None], white, facade)
            facade = np.where(self.sky_mask[..., None], 0.78 - 0.06 * top + np.zeros(3), facade)
            front = washed(f_rgb)
            settled = (self.leaves_mask & (self._noise > -0.2)) | self.car_top_mask
            front = np.where(settled[..., None], white, front)

        def ground(xx: torch.Tensor, ww: torch.Tensor) -> torch.Tensor:
            rgb = self._ground(xx, ww)[0].numpy().transpose(*range(1, xx.ndim + 1), 0)
            xn, wn = xx.numpy(), ww.numpy()
            if condition == "dusk":
                rgb = relight(rgb, xn)
            elif condition == "night":
                rgb = relight(rgb, xn, wn)
            else:  # covered, but for the wheel tracks in the driving lanes
                lane = wn > _FACADE - _LANE / 2
                tracks = lane & (np.abs(np.remainder(wn - (_FACADE - _LANE / 2), _LANE) - _LANE / 2) > 0.5) & (
                    np.abs(np.remainder(wn - (_FACADE - _LANE / 2), _LANE) - _LANE / 2) < 1.0)
                rgb = np.where(tracks[..., None], 0.45 * rgb + 0.35, 0.88 + 0.04 * (rgb - 0.4))
            out = torch.from_numpy(np.clip(rgb, 0, 1).astype(np.float32))
            return out.permute(-1, *range(xx.ndim))

        def strip(a):
            return torch.from_numpy(np.clip(a, 0, 1).astype(np.float32)).permute(2, 0, 1).contiguous()

        front4 = torch.cat([strip(front), torch.from_numpy(f_a.astype(np.float32))[None]])
        return strip(facade), front4, ground
