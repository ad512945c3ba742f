"""The street's camera (version ``v2``): where each pixel's ray meets the facade, the curb plane and the ground,
and the views composed from the three, for cameras pitched up ``_PITCH`` degrees at their own heights."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from .route_drive import Poses
from .route_imaging import _column
from .street_layout import _FACADE, _H0, _PITCH, _SETBACK, _TOP


class StreetCamera:
    """The views of a :class:`~domadapt_place.street.StreetWorld`: ray geometry and composition of the planes."""

    # ---------------------------------------------------------------------------------------- the views

    def _hits(self, poses: Poses, size: tuple[int, int], height: np.ndarray):
        """Per-pixel ray geometry of ``poses`` at ``size``: where each ray meets the facade, the curb plane and
        the ground, as ``grid_sample`` coordinates on the strips and metres on the ground."""
        a, b = self._ray_tangents(poses, *size)
        col = _column
        yaw, dist = torch.deg2rad(col(poses.yaw)), _FACADE + col(poses.lateral)
        p = math.radians(_PITCH)  # pitched up: the ray (a, b, 1) turned about the horizontal axis
        down, fwd = b * math.cos(p) - math.sin(p), b * math.sin(p) + math.cos(p)
        cy, sy = torch.cos(yaw), torch.sin(yaw)
        dx, dz = a * cy + fwd * sy, fwd * cy - a * sy           # along the route, towards the facade
        dz = dz.clamp_min(1e-3)
        cam = col(height)                                       # metres above the nominal height
        s = col(poses.s)
        planes = {}
        for name, d in (("facade", dist), ("curb", dist - _SETBACK)):
            k = d / dz
            gx = (s + k * dx - self.x0) * (2 * self.ppm / self.strip_w) - 1
            gy = ((_TOP - _H0) - (cam - k * down)) * (2 * self.ppm / self.strip_h) - 1
            planes[name] = torch.stack([gx, gy], -1)
        k_g = torch.where(down > 1e-4, (_H0 + cam) / down.clamp_min(1e-4), torch.full_like(down, 1e6))
        ground_x = s + k_g * dx
        ground_w = dist - k_g * dz                              # metres out from the facade
        on_ground = (down > 1e-4) & (k_g * dz < dist)
        return planes, ground_x, ground_w, on_ground

    def _compose(self, poses: Poses, size, height, facade: torch.Tensor, front: torch.Tensor,
                 ground, batch: int = 64) -> torch.Tensor:
        """Views (N, C, h, w) of the facade strip (C, H, W) behind the curb strip (C + 1 with alpha), over the
        ground: ``ground(x, w)`` gives (C, ...) at ``x`` metres along and ``w`` metres out from the facade."""
        out = []
        for i in range(0, len(poses), batch):
            sub = Poses(*(getattr(poses, f)[i:i + batch] for f in ("s", "lateral", "yaw", "zoom", "roll", "east",
                                                                     "north")))
            planes, gx, gw, on_ground = self._hits(sub, size, height[i:i + batch])
            n, h, w = gx.shape

            def look(strip, grid):
                v = F.grid_sample(strip[None], grid.reshape(1, -1, w, 2), mode="bilinear", padding_mode="border",
                                  align_corners=False)
                return v[0].reshape(strip.shape[0], n, h, w).transpose(0, 1)

            back = look(facade, planes["facade"])
            g = ground(gx, gw).transpose(0, 1)
            back = torch.where(on_ground[:, None], g, back)
            f = look(front, planes["curb"])
            alpha = f[:, -1:]
            out.append(f[:, :-1] * alpha + back * (1 - alpha))
        c = facade.shape[0]
        return torch.cat(out) if out else torch.zeros(0, c, *size)

    def _height(self, poses: Poses) -> np.ndarray:
        height = getattr(poses, "height", None)
        return np.zeros(len(poses)) if height is None else height
