"""The objects of a synthetic driving scene: their placement along the road and their drawing, far to near.

Cars in the lanes (rear views ahead, front views oncoming) and parked along the kerbs, people on the sidewalks or
crossing, bicycles and scooters seen from the side (mostly with a rider), rows of colour cones, rows of car stops,
and unlabeled clutter (street lights, trees, signs). Each object is a set of parts (body, windows, wheels, lights,
clothes, skin...) drawn into the layout's part map; the car paints and clothes colours here are the objects'
attributes both renderings read.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from .driving_background import _CLS

if TYPE_CHECKING:
    from .driving_scene import _Draws

# Car paints: (RGB albedo, darkness in [0, 1]); darker paints heat more in the sun.
_PAINTS = [((0.86, 0.86, 0.85), 0.05), ((0.62, 0.63, 0.65), 0.35), ((0.35, 0.36, 0.38), 0.6),
           ((0.06, 0.06, 0.07), 1.0), ((0.6, 0.08, 0.07), 0.7), ((0.1, 0.18, 0.45), 0.8),
           ((0.12, 0.25, 0.18), 0.8), ((0.75, 0.7, 0.55), 0.25), ((0.9, 0.9, 0.92), 0.0)]
_PAINT_P = np.array([0.26, 0.18, 0.12, 0.14, 0.07, 0.08, 0.03, 0.04, 0.08])
_CLOTHES = [(0.08, 0.08, 0.1), (0.2, 0.22, 0.3), (0.45, 0.45, 0.48), (0.8, 0.8, 0.78), (0.55, 0.15, 0.12),
            (0.15, 0.25, 0.5), (0.5, 0.42, 0.3), (0.25, 0.35, 0.2), (0.7, 0.6, 0.2)]


class _ObjectLayout:
    """The objects part of :class:`~domadapt_segmentation.driving_scene._Layout`: placing the objects and
    drawing each into the layout's part map, with its parts and cast shadow."""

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
