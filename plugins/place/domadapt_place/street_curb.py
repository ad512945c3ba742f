"""What lies in front of the street's facade (version ``v2``): trees, lamp posts and each pass's parked cars and
people on the curb plane, and the ground (pavement slabs, the curb, the parking strip with its bays, the lanes)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from .street_layout import _CURB, _FACADE, _H0, _LANE, _T


class StreetCurb:
    """The curb strips (``front``: per pass the colour, temperature and alpha of what stands at the curb) and the
    ground of a :class:`~domadapt_place.street.StreetWorld`."""

    # -------------------------------------------------------------------------------------------- the curb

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
