"""The street's facade (version ``v2``): a row of blocks, terraces of houses drawn from a pool of designs, shops,
offices and gardens, painted by day (RGB, with the sun's shadows) and at night (temperatures), with the masks the
appearance conditions need."""

from __future__ import annotations

import math

import numpy as np

from .route_imaging import _resize, _tile_width
from .street_layout import _H0, _T


class StreetFacade:
    """The facade strips of a :class:`~domadapt_place.street.StreetWorld`: ``_facade_rgb``, ``_facade_temp``,
    ``_shadow`` and the sky, glass and roof masks, drawn from the world's random stream."""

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
