"""The background of a synthetic driving scene: its fixed part ids and their layout.

The background parts (sky, distant skyline, verge, sidewalk, road, lane markings, kerbs, speed bumps and their
stripes, facades, windows, hedges, guardrails and their posts) have fixed ids, each with its kind and class;
:class:`_BackgroundLayout` lays them out: the road (lanes, a possible curve, kerbs, sidewalks, a guardrail, a speed
bump, a parking place), the ground bands along it, the sky and skyline above the horizon, and the building facades
and hedges beside urban roads.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .data import CLASS_NAMES

if TYPE_CHECKING:
    from .driving_scene import _Draws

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


class _BackgroundLayout:
    """The background part of :class:`~domadapt_segmentation.driving_scene._Layout`: the road and its
    surroundings, drawn into the layout's part-id and depth maps."""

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
