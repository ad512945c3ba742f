"""The street's thermal rendering (version ``v2``): the night scene's temperatures seen by a thermal sensor of
``thermal_scale`` of the image size (supersampling, the optics' blur, automatic gain lagging over frames,
vignetting, a fixed column pattern, noise), written as 16-bit counts."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from .route_drive import Poses
from .route_imaging import _blur
from .route_world import THERMAL_COUNTS


class StreetThermal:
    """The thermal sensor and renderer of a :class:`~domadapt_place.street.StreetWorld`."""

    def _sensor_size(self) -> tuple[int, int]:
        s = self.options.thermal_scale
        return max(8, int(round(self.height * s))), max(8, int(round(self.width * s)))

    def _vignette(self) -> np.ndarray:
        h, w = self._sensor_size()
        yy, xx = np.meshgrid(np.linspace(-1, 1, h), np.linspace(-1, 1, w), indexing="ij")
        return (-(xx ** 2 + yy ** 2) / 2).astype(np.float32)

    def render_thermal(self, poses: Poses, rng: np.random.Generator) -> np.ndarray:
        """Thermal views of the query pass as 16-bit counts (N, H, W) in ``THERMAL_COUNTS``: the night scene at
        the sensor's resolution (2x supersampled), the optics' blur, automatic gain lagging over frames,
        vignetting, column pattern and noise, then brought to the image size."""
        f_rgb, f_t, f_a = self.front["queries"]
        facade = torch.from_numpy(self._facade_temp.astype(np.float32))[None]
        front = torch.from_numpy(np.stack([f_t, f_a]).astype(np.float32))
        sh, sw = self._sensor_size()
        views = self._compose(poses, (2 * sh, 2 * sw), self._height(poses), facade, front,
                              lambda x, w: self._ground(x, w)[1][None])
        views = _blur(F.avg_pool2d(views, 2), 0.7)[:, 0]
        n = len(poses)
        flat = views.reshape(n, -1)
        lo_f = torch.quantile(flat, 0.01, dim=1).numpy() if n else np.zeros(0)
        hi_f = torch.quantile(flat, 0.99, dim=1).numpy() if n else np.zeros(0)
        lag = self.options.agc_lag
        lo, hi = (float(lo_f[0]), float(hi_f[0])) if n else (0.0, 1.0)
        out = torch.empty_like(views)
        for i in range(n):  # automatic gain: each frame's range, smoothed over the frames before it
            lo, hi = lag * lo + (1 - lag) * float(lo_f[i]), lag * hi + (1 - lag) * float(hi_f[i])
            out[i] = 0.1 + 0.8 * (views[i] - lo) / max(hi - lo, 1e-3)
        noise = torch.from_numpy(rng.standard_normal(size=(n, sh, sw), dtype=np.float32))
        out = out + 0.1 * torch.from_numpy(self.vignette) + torch.from_numpy(self.column_pattern) + 0.015 * noise
        out = F.interpolate(out[:, None], size=(self.height, self.width), mode="bilinear", align_corners=False)[:, 0]
        lo_c, hi_c = THERMAL_COUNTS
        return (lo_c + (hi_c - lo_c) * out).round_().clamp_(lo_c, hi_c).to(torch.int32).numpy().astype(np.uint16)
