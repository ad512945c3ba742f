"""Version ``v2`` of the synthetic route ("street"): a stand-in with the properties of real cross-sensor passes.

Version ``v1`` (:class:`~domadapt_place.synthetic.RouteWorld`) lines a street with crops of scikit-image's
photographs: every few metres look unlike every other, both passes see nearly the same view and the thermal-like
image is a function of the RGB texture, so raw descriptors find it far easier than KAIST. This world is built
from what real streets and real cross-sensor passes have instead:

* **Repeated structure.** The facade is a row of blocks: terraces of several identical houses (a house design
  drawn from a small pool that the whole route shares, ``design_pool``), shops, offices and gardens. In front of
  it stand trees and lamp posts at regular spacing and parked cars of a few models; the road has lane markings
  and parking bays, the pavement slabs. A house differs from its neighbours only in its door, its curtains and
  perhaps a painted sign or poster (scikit-image's photographs: painted detail).
* **Three depths.** The facade plane, the curb objects' plane ``_SETBACK`` metres in front of it, and the ground
  plane (road, parking strip, curb, pavement): views from two lanes see the layers shift against each other.
* **Two drives.** The reference pass drives the lane nearest the facade at the nominal camera height; the query
  pass drives ``query_lane`` metres further out, its camera ``query_height`` metres higher and turned
  ``query_yaw`` degrees, at its own speed (``query_spacing``). Both have per-frame jitter.
* **Two times of day.** The RGB reference is captured by day, with sun shadows of eaves and trees on the facade;
  the thermal queries after sunset. Parked cars and people change between the passes.
* **Thermal from materials, not from the RGB image.** Each surface has a night-time temperature from its
  material: the sky coldest, glass reflecting it (cold, with warmer frames), vegetation and roofs cold (they
  radiate to the sky), walls warm after sunset (by material and by how much each house is heated), asphalt
  warmer than the pavement, people, car engines, tyres and lamp heads hot. Paint, posters and shadows do not
  exist in it; road paint is faint.
* **A thermal sensor.** Rendered at ``thermal_scale`` of the image size with supersampling, the optics' blur,
  automatic gain from each frame's 1st and 99th percentiles, smoothed over frames (``agc_lag``: a hot car in view
  darkens the next frames too), vignetting, a fixed column pattern and temporal noise; then written at the image
  size as 16-bit counts (:data:`~domadapt_place.synthetic.THERMAL_COUNTS`). The RGB camera has auto exposure,
  vignetting, a little blur and noise.

The camera model, the route's shape and the poses are :class:`~domadapt_place.synthetic.RouteWorld`'s (a
side-looking camera, pitched up ``_PITCH`` degrees); this module adds the scene and the renderers. Every random
draw comes from the world's seed, so a route is the same on every machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from .synthetic import THERMAL_COUNTS, Poses, RouteWorld, _blur, _column, _photos, _resize, _tile_width

__all__ = ["StreetWorld", "StreetOptions"]

_H0 = 1.6          # the reference camera's height above the ground, metres
_FACADE = 7.0      # metres from the reference lane's centre to the facade
_SETBACK = 2.3     # trees, posts and parked cars stand this far in front of the facade
_CURB = 2.4        # the pavement's width (facade to curb)
_LANE = 3.2        # lane width; the reference lane is centred _FACADE from the facade
_TOP = 13.0        # the strips reach this many metres above the ground
_PITCH = 6.0       # the cameras look this many degrees above the horizontal
_MARGIN = 15.0     # metres of street before the route's start and after its end
_SUPER = 1.5       # strip pixels per view pixel at the nominal distance

# Night-time temperatures, in the scene's relative units (the sensor's gain maps each frame to its counts).
_T = {"sky": 0.02, "glass": 0.2, "frame": 0.5, "brick": 0.52, "render": 0.46, "wood": 0.42, "concrete": 0.5,
      "door": 0.56, "roof": 0.24, "leaves": 0.3, "trunk": 0.4, "hedge": 0.31, "post": 0.36, "lamp": 0.95,
      "asphalt": 0.58, "pavement": 0.5, "curb": 0.47, "paint": 0.55, "car": 0.38, "car_glass": 0.18, "tyre": 0.72,
      "engine": 0.92, "person": 0.86}


@dataclass(frozen=True)
class StreetOptions:
    """What a :class:`StreetWorld` takes beyond the route's length and image size (the source's options)."""

    design_pool: int = 4
    query_lane: float = 3.2
    query_height: float = 0.3
    query_yaw: float = 6.0
    thermal_scale: float = 0.35
    agc_lag: float = 0.7


class StreetWorld(RouteWorld):
    """The street of version ``v2``: facade, curb objects and ground, by day (RGB) and at night (thermal).

    Args:
        seed: the world's seed.
        route_length: metres.
        image_size: (height, width) of a view in pixels.
        options: the scene's and the drives' parameters.
    """

    def __init__(self, seed: int, route_length: float, image_size: tuple[int, int],
                 options: StreetOptions = StreetOptions()):
        self.seed = seed
        self.options = options
        self.length = float(route_length)
        self.height, self.width = image_size
        self.tan_half = math.tan(math.radians(70.0) / 2)
        self.ppm = _SUPER * self.width / (2 * self.tan_half * _FACADE)
        self.x0 = -_MARGIN
        self.strip_w = int(math.ceil((self.length + 2 * _MARGIN) * self.ppm))
        self.strip_h = int(math.ceil((_TOP + 0.5) * self.ppm))
        self.y_up = (_TOP - _H0) - (np.arange(self.strip_h) + 0.5) / self.ppm   # metres above the camera, per row
        self.x_m = self.x0 + (np.arange(self.strip_w) + 0.5) / self.ppm        # metres along the route, per column
        rng = np.random.default_rng(np.random.SeedSequence([seed, 7101]))
        self._make_route(rng)
        *photos, gravel = _photos()
        self._gravel = torch.from_numpy((gravel - gravel.mean()) / (gravel.std() + 1e-6))[None, None]
        self._photos_small = [_resize(p, 96, max(8, int(p.shape[1] * 96 / p.shape[0]))) for p in photos]
        self._noise = self._noise_field(rng)
        self._facade(rng)
        self._curb_objects(rng)
        self.column_pattern = rng.normal(0.0, 0.012, size=self._sensor_size()[1]).astype(np.float32)
        self.vignette = self._vignette()

    # ------------------------------------------------------------------------------------------ scene parts

    def _noise_field(self, rng: np.random.Generator) -> np.ndarray:
        """A fixed (H, W) texture noise of unit spread: gravel tiled along the strip, so repeated houses differ
        in their micro-texture as real ones do."""
        g = self._gravel[0, 0].numpy()
        tile = _resize(g, self.strip_h, max(8, int(g.shape[1] * self.strip_h / g.shape[0])))
        out = _tile_width(tile, self.strip_w)[:, :self.strip_w]
        return np.roll(out, int(rng.integers(out.shape[1])), axis=1).astype(np.float32)

    def _cols_of(self, x_from: float, x_to: float) -> slice:
        lo = int(np.clip(math.floor((x_from - self.x0) * self.ppm), 0, self.strip_w))
        hi = int(np.clip(math.ceil((x_to - self.x0) * self.ppm), 0, self.strip_w))
        return slice(lo, hi)

    def _designs(self, rng: np.random.Generator) -> list[dict]:
        """The pool of house designs every terrace draws from."""
        walls = {"brick": (0.55, 0.3, 0.22), "render": (0.82, 0.78, 0.7), "wood": (0.62, 0.6, 0.55),
                 "concrete": (0.6, 0.6, 0.58)}
        designs = []
        for _ in range(self.options.design_pool):
            material = str(rng.choice(list(walls)))
            floors = int(rng.integers(2, 4))
            width = float(rng.uniform(4.5, 7.0))
            n_win = int(rng.integers(1, 3)) if width < 5.5 else int(rng.integers(2, 4))
            designs.append({
                "material": material,
                "colour": np.clip(np.array(walls[material]) * rng.uniform(0.8, 1.2, 3), 0, 1),
                "width": width, "floors": floors, "floor_h": float(rng.uniform(2.7, 3.1)),
                "eave": float(rng.uniform(0.3, 0.8)), "roof_h": float(rng.uniform(0.0, 2.5)),
                "roof_colour": np.array([0.35, 0.2, 0.18]) * rng.uniform(0.6, 1.3) if rng.random() < 0.6
                else np.array([0.3, 0.31, 0.34]) * rng.uniform(0.7, 1.3),
                "windows": n_win, "win_w": float(rng.uniform(0.9, 1.4)), "win_h": float(rng.uniform(1.2, 1.7)),
                "frame_colour": np.array([0.92, 0.92, 0.9]) if rng.random() < 0.6
                else rng.uniform(0.1, 0.5, 3),
                "door_left": bool(rng.random() < 0.5)})
        return designs

    def _facade(self, rng: np.random.Generator) -> None:
        """The facade strip by day (``rgb`` (3, H, W)) and at night (``thermal`` (1, H, W)), with the masks the
        appearance conditions need (``sky_mask``, ``glass_mask``, ``roof_mask``) and the sun's shadow."""
        H, W = self.strip_h, self.strip_w
        y = self.y_up[:, None] + _H0                      # metres above the ground, per row
        rgb = np.zeros((H, W, 3), np.float32)
        temp = np.full((H, W), _T["sky"], np.float32)
        sky = np.ones((H, W), bool)
        glass = np.zeros((H, W), bool)
        roof = np.zeros((H, W), bool)
        shadow = np.zeros((H, W), np.float32)
        designs = self._designs(rng)
        self.gaps = []  # (x from, x to) of gardens and side streets: where trees stand in numbers
        x = self.x0
        while x < self.x0 + W / self.ppm:
            kind = rng.choice(["terrace", "shop", "office", "garden"], p=[0.62, 0.14, 0.1, 0.14])
            if kind == "terrace":
                d = designs[int(rng.integers(len(designs)))]
                for _ in range(int(rng.integers(3, 9))):
                    self._house(rng, d, x, rgb, temp, sky, glass, roof, shadow, y)
                    x += d["width"]
            elif kind in ("shop", "office"):
                width = float(rng.uniform(6.0, 16.0))
                self._commercial(rng, kind, x, width, rgb, temp, sky, glass, roof, shadow, y)
                x += width
            else:
                width = float(rng.uniform(4.0, 12.0))
                self._garden(rng, x, width, rgb, temp, sky, y)
                self.gaps.append((x, x + width))
                x += width
        # The sky by day: a pale gradient, whiter near the horizon.
        sky_rgb = np.stack([0.6 + 0.0 * y[:, 0], 0.72 + 0.0 * y[:, 0], 0.9 - 0.01 * y[:, 0]], 1)
        rgb = np.where(sky[..., None], sky_rgb[:, None, :].astype(np.float32), rgb)
        temp = np.where(sky, _T["sky"] - 0.002 * y, temp)  # colder towards the zenith
        self._facade_rgb, self._facade_temp = rgb, temp
        self.sky_mask, self.glass_mask, self.roof_mask = sky, glass, roof
        self._shadow = shadow

    def _wall(self, rng, material, colour, cols, rows, rgb, temp, heat: float) -> None:
        """Paints a wall of ``material`` over ``rows`` x ``cols`` (boolean rows, a column slice)."""
        n = self._noise[:, cols]
        y = self.y_up + _H0
        if material == "brick":
            courses = (np.mod(y, 0.3) < 0.05)[:, None]
            tex = 1.0 + 0.12 * n - 0.25 * courses
        elif material == "wood":
            tex = 1.0 + 0.05 * n - 0.18 * (np.mod(y, 0.2) < 0.03)[:, None]
        else:
            tex = 1.0 + 0.05 * n
        block = (tex[..., None] * colour[None, None, :]).astype(np.float32)
        m = rows[:, None] & np.ones((1, cols.stop - cols.start), bool)
        rgb[:, cols][m] = block[m]
        temp[:, cols][m] = (_T[material] + heat + 0.01 * n)[m]

    def _rect(self, x_from, x_to, y_from, y_to):
        """The strip's column slice and boolean rows of a rectangle in metres (along, above the ground)."""
        y = self.y_up + _H0
        return self._cols_of(x_from, x_to), (y >= y_from) & (y < y_to)

    def _fill(self, cols, rows, rgb, temp, colour, t, mask=None) -> None:
        m = rows[:, None] & np.ones((1, cols.stop - cols.start), bool)
        if mask is not None:
            m &= mask
        rgb[:, cols][m] = np.asarray(colour, np.float32)
        temp[:, cols][m] = t

    def _photo_patch(self, rng, h_px: int, w_px: int) -> np.ndarray:
        """A crop of one of scikit-image's photographs, (h_px, w_px, 3): posters, signs, curtains, displays."""
        p = self._photos_small[int(rng.integers(len(self._photos_small)))]
        p = _resize(p, max(h_px, 8) * 2, max(int(p.shape[1] * max(h_px, 8) * 2 / p.shape[0]), w_px + 1))
        oy, ox = rng.integers(0, p.shape[0] - h_px + 1), rng.integers(0, p.shape[1] - w_px + 1)
        return p[oy:oy + h_px, ox:ox + w_px]

    def _house(self, rng, d, x, rgb, temp, sky, glass, roof, shadow, y) -> None:
        width, top = d["width"], d["floors"] * d["floor_h"]
        cols, rows = self._rect(x, x + width, -1.0, top)
        heat = float(rng.normal(0.0, 0.05))  # how much this house is heated
        self._wall(rng, d["material"], d["colour"], cols, rows, rgb, temp, heat)
        sky[:, cols] &= ~rows[:, None]
        # The roof seen from the street: a band above the eave line, then the sky.
        if d["roof_h"] > 0.2:
            rc, rr = self._rect(x, x + width, top, top + d["roof_h"])
            tex = 1.0 + 0.08 * self._noise[:, rc]
            m = rr[:, None] & np.ones((1, rc.stop - rc.start), bool)
            rgb[:, rc][m] = (tex[..., None] * d["roof_colour"][None, None])[m]
            temp[:, rc][m] = _T["roof"]
            sky[:, rc] &= ~rr[:, None]
            roof[:, rc] |= m
        # The sun from the upper left: the eave's shadow along the top of the wall.
        ec, er = self._rect(x, x + width, top - d["eave"], top)
        shadow[:, ec] = np.maximum(shadow[:, ec], er[:, None].astype(np.float32))
        # The door, its colour this house's own.
        door_x = x + 0.5 if d["door_left"] else x + width - 1.5
        dc, dr = self._rect(door_x, door_x + 1.0, 0.0, 2.1)
        self._fill(dc, dr, rgb, temp, rng.uniform(0.05, 0.8, 3), _T["door"] + heat)
        # Windows: the same grid on every house of the design; curtains and lit rooms are this house's own.
        span = width - 1.6
        for f in range(d["floors"]):
            y0 = f * d["floor_h"] + 0.9
            for k in range(d["windows"]):
                wx = x + 0.8 + (k + 0.5) * span / d["windows"] - d["win_w"] / 2
                if f == 0 and abs((wx + d["win_w"] / 2) - (door_x + 0.5)) < 1.0:
                    continue
                fc, fr = self._rect(wx - 0.08, wx + d["win_w"] + 0.08, y0 - 0.08, y0 + d["win_h"] + 0.08)
                self._fill(fc, fr, rgb, temp, d["frame_colour"], _T["frame"] + heat)
                gc, gr = self._rect(wx, wx + d["win_w"], y0, y0 + d["win_h"])
                n = gc.stop - gc.start
                h = int(gr.sum())
                if n <= 0 or h <= 0:
                    continue
                # By day glass shows the sky's reflection and the room behind: dark, bluish, a curtain.
                inner = np.full((h, n, 3), 0.12, np.float32) + np.array([0.02, 0.05, 0.1], np.float32)
                if rng.random() < 0.5:
                    inner = 0.5 * inner + 0.5 * self._photo_patch(rng, h, n) * rng.uniform(0.3, 0.7)
                rgb[gr, gc] = inner
                temp[gr, gc] = _T["glass"] + 0.03 * rng.random()
                glass[gr, gc] = True
                # The window's recess shadow at its top.
                sc, sr = self._rect(wx, wx + d["win_w"], y0 + d["win_h"] - 0.25, y0 + d["win_h"])
                shadow[:, sc] = np.maximum(shadow[:, sc], 0.7 * sr[:, None])
        # Painted detail: a sign, a house number or a poster on some houses (RGB only).
        if rng.random() < 0.3:
            pw, ph = float(rng.uniform(0.5, 1.6)), float(rng.uniform(0.4, 1.0))
            px = x + float(rng.uniform(0.2, max(0.3, width - pw - 0.2)))
            py = float(rng.uniform(2.2, max(2.3, top - ph - 0.3)))
            pc, pr = self._rect(px, px + pw, py, py + ph)
            h, n = int(pr.sum()), pc.stop - pc.start
            if h > 0 and n > 0:
                rgb[pr, pc] = self._photo_patch(rng, h, n)

    def _commercial(self, rng, kind, x, width, rgb, temp, sky, glass, roof, shadow, y) -> None:
        floors = int(rng.integers(1, 3)) if kind == "shop" else int(rng.integers(3, 5))
        top = floors * 3.2 + (0.6 if kind == "shop" else 0.0)
        cols, rows = self._rect(x, x + width, -1.0, top)
        material = "concrete" if kind == "office" else str(rng.choice(["render", "brick"]))
        colour = np.clip(np.array({"concrete": (0.62, 0.62, 0.6), "render": (0.8, 0.76, 0.68),
                                   "brick": (0.55, 0.32, 0.24)}[material]) * rng.uniform(0.8, 1.2, 3), 0, 1)
        heat = float(rng.normal(0.02, 0.04))
        self._wall(rng, material, colour, cols, rows, rgb, temp, heat)
        sky[:, cols] &= ~rows[:, None]
        ec, er = self._rect(x, x + width, top - 0.4, top)
        shadow[:, ec] = np.maximum(shadow[:, ec], er[:, None].astype(np.float32))
        if kind == "shop":
            # A shop front: a wide window with the display behind it, a fascia sign above (painted).
            gc, gr = self._rect(x + 0.4, x + width - 0.4, 0.3, 2.6)
            h, n = int(gr.sum()), gc.stop - gc.start
            if h > 0 and n > 0:
                rgb[gr, gc] = 0.35 * self._photo_patch(rng, h, n) + 0.1
                temp[gr, gc] = _T["glass"] + 0.05
                glass[gr, gc] = True
            sc, sr = self._rect(x + 0.3, x + width - 0.3, 2.8, 3.5)
            h, n = int(sr.sum()), sc.stop - sc.start
            if h > 0 and n > 0:
                rgb[sr, sc] = self._photo_patch(rng, h, n)
            for f in range(1, floors):
                self._window_row(rng, x, width, f * 3.2 + 0.9, 1.3, 1.5, rgb, temp, glass, heat)
        else:
            for f in range(floors):
                self._window_row(rng, x, width, f * 3.2 + 0.6, 1.8, 2.0, rgb, temp, glass, heat)

    def _window_row(self, rng, x, width, y0, ww, wh, rgb, temp, glass, heat) -> None:
        n_win = max(1, int((width - 0.6) // (ww + 0.6)))
        pitch = (width - 0.6) / n_win
        for k in range(n_win):
            wx = x + 0.3 + k * pitch + (pitch - ww) / 2
            fc, fr = self._rect(wx - 0.06, wx + ww + 0.06, y0 - 0.06, y0 + wh + 0.06)
            self._fill(fc, fr, rgb, temp, (0.3, 0.3, 0.32), _T["frame"] + heat)
            gc, gr = self._rect(wx, wx + ww, y0, y0 + wh)
            self._fill(gc, gr, rgb, temp, np.array([0.14, 0.18, 0.25]) * rng.uniform(0.7, 1.3), _T["glass"])
            m = gr[:, None] & np.ones((1, gc.stop - gc.start), bool)
            glass[:, gc] |= m

    def _garden(self, rng, x, width, rgb, temp, sky, y) -> None:
        """A garden or a side street: a hedge or low wall at the back, the sky above (trees come later)."""
        if rng.random() < 0.6:
            cols, rows = self._rect(x, x + width, -1.0, float(rng.uniform(1.0, 2.0)))
            n = self._noise[:, cols]
            m = rows[:, None] & np.ones((1, cols.stop - cols.start), bool)
            green = np.array([0.2, 0.36, 0.14]) * rng.uniform(0.7, 1.2)
            rgb[:, cols][m] = ((1.0 + 0.25 * n)[..., None] * green)[m]
            temp[:, cols][m] = (_T["hedge"] + 0.015 * n)[m]
        else:
            cols, rows = self._rect(x, x + width, -1.0, float(rng.uniform(0.8, 1.5)))
            self._wall(rng, "brick", np.array([0.5, 0.32, 0.25]), cols, rows, rgb, temp, 0.0)
        sky[:, cols] &= ~rows[:, None]

    def _curb_objects(self, rng: np.random.Generator) -> None:
        """Trees and lamp posts (both passes), and each pass's parked cars and people, on the curb plane."""
        H, W = self.strip_h, self.strip_w
        y = self.y_up + _H0
        static_rgb = np.zeros((H, W, 3), np.float32)
        static_t = np.zeros((H, W), np.float32)
        static_a = np.zeros((H, W), np.float32)
        self.leaves_mask = np.zeros((H, W), bool)   # canopies (snow settles on them)
        self.lamp_mask = np.zeros((H, W), bool)     # lamp heads (lit at night)
        self.lamps = []
        x = self.x0 + float(rng.uniform(0, 10))
        while x < self.x0 + W / self.ppm:  # street trees every 8-13 m, more in gardens
            in_gap = any(a <= x < b for a, b in self.gaps)
            if in_gap or rng.random() < 0.55:
                self._tree(rng, x, static_rgb, static_t, static_a, y)
            x += float(rng.uniform(4.0, 6.0) if in_gap else rng.uniform(8.0, 13.0))
        x = self.x0 + float(rng.uniform(0, 25))
        while x < self.x0 + W / self.ppm:  # lamp posts every 25-35 m
            cols, rows = self._rect(x - 0.08, x + 0.08, 0.0, 5.5)
            self._paint_alpha(cols, rows, static_rgb, static_t, static_a, (0.28, 0.3, 0.3), _T["post"])
            cols, rows = self._rect(x - 0.35, x + 0.35, 5.3, 5.7)
            self._paint_alpha(cols, rows, static_rgb, static_t, static_a, (0.5, 0.5, 0.48), _T["lamp"])
            self.lamp_mask[:, cols] |= rows[:, None]
            self.lamps.append(x)
            x += float(rng.uniform(25.0, 35.0))
        # Parking bays every 5.5 m outside the gardens; each pass finds its own cars (another time of day).
        bays = [b for b in np.arange(self.x0 + 1.0, self.x0 + W / self.ppm - 5.0, 5.5)
                if not any(a <= b + 2.75 < c for a, c in self.gaps)]
        models = [{"len": float(rng.uniform(3.8, 4.8)), "h": float(rng.uniform(1.35, 1.9)),
                   "glass": float(rng.uniform(0.35, 0.5))} for _ in range(3)]
        occupied_ref = rng.random(len(bays)) < 0.6
        stays = rng.random(len(bays)) < 0.5
        occupied_q = np.where(occupied_ref, stays, rng.random(len(bays)) < 0.35)
        self.front = {}
        self.car_top_mask = np.zeros((H, W), bool)  # the reference pass's car roofs (snow settles on them)
        for name, occupied in (("database", occupied_ref), ("queries", occupied_q)):
            f_rgb, f_t, f_a = static_rgb.copy(), static_t.copy(), static_a.copy()
            self._tops = self.car_top_mask if name == "database" else np.zeros((H, W), bool)
            prng = np.random.default_rng(np.random.SeedSequence([self.seed, 7102, 0 if name == "database" else 1]))
            for b, on in zip(bays, occupied):
                if on:
                    self._car(prng, b + 0.4, models[int(prng.integers(len(models)))], f_rgb, f_t, f_a, y)
            for _ in range(int(self.length / 25)):  # people walking
                self._person(prng, float(prng.uniform(self.x0, self.x0 + W / self.ppm)), f_rgb, f_t, f_a, y)
            self.front[name] = (f_rgb, f_t, f_a)

    def _paint_alpha(self, cols, rows, rgb, t, a, colour, temp, mask=None, alpha=1.0) -> None:
        m = rows[:, None] & np.ones((1, cols.stop - cols.start), bool)
        if mask is not None:
            m &= mask
        rgb[:, cols][m] = np.asarray(colour, np.float32)
        t[:, cols][m] = temp
        a[:, cols][m] = alpha

    def _tree(self, rng, x, rgb, t, a, y) -> None:
        h, r = float(rng.uniform(3.5, 7.0)), float(rng.uniform(1.2, 2.4))
        cols, rows = self._rect(x - 0.15, x + 0.15, 0.0, h - r * 0.5)
        self._paint_alpha(cols, rows, rgb, t, a, (0.3, 0.22, 0.15), _T["trunk"])
        cols, rows = self._rect(x - r, x + r, h - 2 * r * 0.8, h + 0.2)
        xx = (self.x_m[cols] - x)[None, :] / r
        yy = ((y - (h - 0.8 * r)) / (0.8 * r))[:, None]
        n = self._noise[:, cols]
        canopy = (xx ** 2 + yy ** 2 < 1.0 + 0.25 * n) & (n > -1.2)  # ragged edge, holes where the noise is low
        green = np.array([0.18, 0.33, 0.12]) * rng.uniform(0.7, 1.3)
        m = rows[:, None] & canopy
        rgb[:, cols][m] = ((1.0 + 0.3 * n)[..., None] * green)[m].astype(np.float32)
        t[:, cols][m] = (_T["leaves"] + 0.02 * n)[m]
        a[:, cols][m] = 1.0
        self.leaves_mask[:, cols] |= m
        # Its shadow on the facade by day: the canopy shifted down and along by the sun.
        sc = self._cols_of(x - r + 1.2, x + r + 1.2)
        k = min(sc.stop - sc.start, m.shape[1])
        rows_shift = int(round(1.0 * self.ppm))
        sh = np.roll(m[:, :k], rows_shift, axis=0).astype(np.float32)
        self._shadow[:, sc.start:sc.start + k] = np.maximum(self._shadow[:, sc.start:sc.start + k], 0.8 * sh)

    def _car(self, rng, x, model, rgb, t, a, y) -> None:
        length, h = model["len"], model["h"]
        xx = self.x_m - x
        cols = self._cols_of(x, x + length)
        xl = xx[cols][None, :]
        yy = y[:, None]
        body = (yy > 0.3) & (yy < h * (1 - model["glass"])) & (xl >= 0) & (xl < length)
        cabin = (yy >= h * (1 - model["glass"])) & (yy < h) & (xl > 0.2 * length) & (xl < 0.85 * length)
        colour = rng.uniform(0.05, 0.9, 3) if rng.random() < 0.6 else np.full(3, rng.uniform(0.05, 0.9))
        front_left = rng.random() < 0.5
        engine_end = (xl < 0.28 * length) if front_left else (xl > 0.72 * length)
        warm = rng.random() < 0.4  # recently driven: hot engine and tyres
        self._paint_alpha(cols, np.ones(len(y), bool), rgb, t, a, colour, _T["car"], mask=body)
        if warm:
            t[:, cols][body & engine_end & (yy < 0.9)] = _T["engine"]
        self._paint_alpha(cols, np.ones(len(y), bool), rgb, t, a, (0.1, 0.12, 0.15), _T["car_glass"], mask=cabin)
        self._tops[:, cols] |= cabin & (yy > h - 0.15)
        for wx in (0.18 * length, 0.82 * length):
            wheel = ((xl - wx) / 0.33) ** 2 + ((yy - 0.33) / 0.33) ** 2 < 1.0
            self._paint_alpha(cols, np.ones(len(y), bool), rgb, t, a, (0.04, 0.04, 0.04),
                              _T["tyre"] if warm else _T["tyre"] - 0.25, mask=wheel)

    def _person(self, rng, x, rgb, t, a, y) -> None:
        h = float(rng.uniform(1.55, 1.9))
        cols = self._cols_of(x - 0.3, x + 0.3)
        xl = (self.x_m[cols] - x)[None, :]
        yy = y[:, None]
        shape = ((np.abs(xl) < 0.22) & (yy > 0) & (yy < h - 0.25)) | ((xl / 0.12) ** 2 + ((yy - h + 0.12) / 0.13)
                                                                     ** 2 < 1)
        self._paint_alpha(cols, np.ones(len(y), bool), rgb, t, a, rng.uniform(0.05, 0.7, 3), _T["person"],
                          mask=shape)

    # ------------------------------------------------------------------------------------------ the ground

    def _ground(self, x: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The ground's day colour (3, ...) and night temperature (...) at ``x`` metres along the route and ``w``
        metres out from the facade: pavement slabs, the curb, the parking strip with its bays, the lanes with a
        dashed line between them."""
        grid = torch.stack([torch.remainder(x / 3.0, 1.0) * 2 - 1, torch.remainder(w / 3.0, 1.0) * 2 - 1], -1)
        n = F.grid_sample(self._gravel, grid.reshape(1, -1, 1, 2), mode="bilinear", align_corners=False,
                          padding_mode="reflection").reshape(x.shape)
        pave = w < _CURB
        curb = (w >= _CURB) & (w < _CURB + 0.15)
        seams = pave & ((torch.remainder(x, 0.6) < 0.05) | (torch.remainder(w, 0.6) < 0.05))
        lane_edge = _FACADE - _LANE / 2
        bay = (w >= _CURB + 0.15) & (w < lane_edge) & (torch.remainder(x - self.x0 - 1.0, 5.5) < 0.12)
        dash = (torch.abs(w - (_FACADE + _LANE / 2)) < 0.07) & (torch.remainder(x, 9.0) < 3.0)
        edge = torch.abs(w - lane_edge) < 0.06
        paint = bay | dash | edge
        grey = torch.where(pave, 0.55 + 0.05 * n, 0.26 + 0.04 * n)
        grey = torch.where(seams, grey - 0.12, grey)
        grey = torch.where(curb, torch.full_like(grey, 0.68), grey)
        grey = torch.where(paint, torch.full_like(grey, 0.85), grey)
        rgb = torch.stack([grey, grey * 0.98, grey * 0.95])
        temp = torch.where(pave, _T["pavement"] + 0.01 * n, _T["asphalt"] + 0.01 * n)
        temp = torch.where(curb, torch.full_like(temp, _T["curb"]), temp)
        temp = torch.where(paint, temp - 0.03, temp)
        return rgb, temp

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

    def _sensor_size(self) -> tuple[int, int]:
        s = self.options.thermal_scale
        return max(8, int(round(self.height * s))), max(8, int(round(self.width * s)))

    def _vignette(self) -> np.ndarray:
        h, w = self._sensor_size()
        yy, xx = np.meshgrid(np.linspace(-1, 1, h), np.linspace(-1, 1, w), indexing="ij")
        return (-(xx ** 2 + yy ** 2) / 2).astype(np.float32)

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

    def _height(self, poses: Poses) -> np.ndarray:
        height = getattr(poses, "height", None)
        return np.zeros(len(poses)) if height is None else height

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
