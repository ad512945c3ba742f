"""The route and the drives along it: the camera poses of a traversal (:class:`Poses`), the route's centreline, the
side-looking camera's pixel rays, and the reference and query drives of each split, shared by both worlds."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from .route_imaging import _column

if TYPE_CHECKING:
    from .route_world import RouteWorld
    from .synthetic import SyntheticRouteDataset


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


class RouteDrive:
    """The route's shape, the camera's rays and the drives along the route: the part of a world both versions share.

    A world sets ``length`` (metres) and ``tan_half`` (the tangent of half the horizontal field of view) and calls
    :meth:`_make_route` with its random stream.
    """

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

    # ------------------------------------------------------------------------------------------- the camera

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


def _traversals(config: SyntheticRouteDataset.Config, world: RouteWorld, split_id: int) -> tuple:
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
