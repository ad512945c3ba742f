"""The thermal rendering of a synthetic driving scene (one channel), from its layout.

A temperature per material and object: people among the warmest (skin at 30-35 deg C), moving cars warm with hot
wheels, engine and exhaust, parked cars near the air's temperature, a cold sky, the road hot in the sun by day and
warmer than the air at night, kerbs, cones, guardrails and bumps close to their surroundings (weak contrast); then
a microbolometer: blur, automatic gain over the frame's range (half linear, half a coarse histogram equalisation),
noise, a fixed column pattern and vignetting. With ``sensor_scale`` below 1 (version v3) the microbolometer has
fewer pixels than the image, as MFNet's thermal camera (320 x 240) has half its 640 x 480 frames' pixels a side:
the temperatures are averaged over each sensor pixel, the sensor's image made at its own size and then shown at
the image's size.

Version v4 adds what makes real thermal images harder than v3's (:class:`ThermalWorld`, its own random stream,
so v1-v3 draw what they drew): scenes near thermal crossover, where objects' heat barely stands out from their
surroundings; warm and cool patches on the ground and the facades that no label marks (where a car stood, drains,
vents, heated rooms); the air's attenuation over distance; and a noisier sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .driving_background import (
    BUMP, BUMP_STRIPE, CURB, GUARDRAIL, HEDGE, MARKING, POST, ROAD, SIDEWALK, SKY, SKYLINE, VERGE, WALL, WINDOW,
    WINDOW_LIT, _FIRST_OBJECT, _GROUND_PARTS)
from .driving_image import _blur, _noise, _smooth_noise, _to_8bit
from .driving_objects import _PAINTS
from .driving_scene import _Draws, _Layout


def _temperatures(L: _Layout, rng: np.random.Generator):
    """Per part: temperature in deg C (P,) and texture strength (P,), and the sky's temperatures."""
    air, sun, night = L.env["air"], L.env["sun"], L.night
    rng = _Draws(rng)
    P = len(L.kinds)
    temp = np.full(P, air, np.float32)
    tex = np.zeros(P, np.float32)
    road = air + (sun * rng.uniform(6.0, 14.0) if not night else rng.uniform(2.0, 7.0))
    walk = air + (sun * rng.uniform(4.0, 9.0) if not night else rng.uniform(1.0, 4.0))
    bg = {SKYLINE: (air - rng.uniform(2.0, 6.0), 0.8), VERGE: (air + (sun * 3 if not night else -3) +
                                                                rng.uniform(-1.5, 1.5), 0.8),
          SIDEWALK: (walk, 0.35), ROAD: (road, 0.35), MARKING: (road - (sun * 5 if not night else 1.5), 0.3),
          CURB: (air + (sun * rng.uniform(4, 9) if not night else rng.uniform(0.5, 3.0)), 0.4),
          BUMP: (road - (sun * rng.uniform(1, 4) if not night else rng.uniform(0.5, 2.0)), 0.3),
          BUMP_STRIPE: (road - (sun * rng.uniform(2, 5) if not night else rng.uniform(1.0, 2.5)), 0.3),
          WALL: (air + (sun * rng.uniform(0, 8) if not night else rng.uniform(0.5, 4.0)), 0.5),
          WINDOW: (air - rng.uniform(3.0, 8.0), 0.5), WINDOW_LIT: (air + rng.uniform(1.0, 4.0), 0.3),
          HEDGE: (air - (rng.uniform(0, 2) if not night else rng.uniform(2, 4)), 0.8),
          GUARDRAIL: (air - rng.uniform(1.5, 4.0) + sun * 3, 0.2), POST: (air - rng.uniform(0.5, 3.0) + sun * 2, 0.2)}
    for pid, (c, t) in bg.items():
        temp[pid], tex[pid] = c, t
    sky = (air - rng.uniform(25.0, 40.0), air - rng.uniform(6.0, 12.0))  # zenith, horizon
    temp[SKY] = sky[1]
    obj_t = {}
    for i, ob in enumerate(L.objects):
        k = ob["kind"]
        if k == "car":
            dark = _PAINTS[ob["paint"]][1]
            body = air + sun * (3.0 + 9.0 * dark) * rng.uniform(0.7, 1.2) - (rng.uniform(0.0, 2.0) if night else 0)
            if ob["moving"]:
                body += rng.uniform(5.0, 12.0)  # the engine's and the exhaust's heat through the body
            obj_t[i] = body
        elif k == "person":
            skin = min(35.5, 30.0 + 0.15 * air + rng.uniform(-0.8, 0.8))
            obj_t[i] = (skin, rng.uniform(2.5, 7.0))
        elif k == "bike":
            obj_t[i] = air + (rng.uniform(6.0, 14.0) if ob["scooter"] and ob["moving"] else 0.0)
    for pid in range(_FIRST_OBJECT, P):
        kind, o = L.kinds[pid], L.objs[pid]
        ob = L.objects[o]
        t, x = air, 0.3
        if kind == "car_body":
            t, x = obj_t[o] + (rng.uniform(-1.5, 0.5) if L.shade[pid] < 1 else 0.0), 0.6
        elif kind == "car_window":
            t = air - rng.uniform(2.0, 7.0) + (rng.uniform(0, 3) if ob["moving"] else 0)
        elif kind == "car_wheel":
            t = air + (rng.uniform(10.0, 22.0) if ob["moving"] else sun * 5 + rng.uniform(0, 2))
        elif kind in ("car_light_rear", "car_light_front"):
            t = obj_t[o] + (rng.uniform(5.0, 15.0) if ob["lights"] else 0.0)
        elif kind == "plate":
            t = obj_t[o] - rng.uniform(0.5, 3.0)
        elif kind == "grille":
            t = obj_t[o] + (rng.uniform(15.0, 30.0) if ob["moving"] else rng.uniform(0, 2))
        elif kind == "exhaust":
            t = obj_t[o] + (rng.uniform(25.0, 50.0) if ob["moving"] else 0.0)
        elif kind == "skin":
            t, x = obj_t[o][0], 0.3
        elif kind == "clothes_top":
            t, x = obj_t[o][0] - obj_t[o][1] + sun * rng.uniform(0, 3), 0.5
        elif kind == "clothes_bottom":
            t, x = obj_t[o][0] - obj_t[o][1] - rng.uniform(0.5, 2.5) + sun * rng.uniform(0, 3), 0.5
        elif kind == "hair":
            t = obj_t[o][0] - rng.uniform(3.0, 7.0)
        elif kind == "bike_frame":
            t = air - rng.uniform(0.0, 2.0) + sun * 2
        elif kind == "bike_body":
            t = obj_t[o] + sun * 3
        elif kind == "bike_tyre":
            t = air + sun * 4 + (rng.uniform(1, 4) if ob["moving"] else 0)
        elif kind in ("cone", "cone_base"):
            t = air + sun * rng.uniform(1.0, 5.0) + rng.uniform(-1.0, 1.0)
        elif kind == "cone_stripe":
            t = air + sun * rng.uniform(0.0, 3.0) - rng.uniform(0.0, 1.5)
        elif kind == "car_stop":
            t = air + (sun * rng.uniform(3.0, 8.0) if not night else rng.uniform(0.5, 2.5)) + (L.shade[pid] - 1) * 4
        elif kind == "trunk":
            t = air + sun * 2 + rng.uniform(-1, 1)
        elif kind == "foliage":
            t, x = air - rng.uniform(0.0, 3.0), 1.2
        elif kind in ("pole", "sign"):
            t = air - rng.uniform(1.0, 4.0) + sun * 2
        elif kind == "lamp":
            t = air + (rng.uniform(15.0, 35.0) if night else 0.0)
        temp[pid], tex[pid] = t, x
    return temp, tex, sky


@dataclass(frozen=True)
class ThermalWorld:
    """Version v4's additions to the thermal rendering, each a range a scene draws from uniformly.

    Attributes:
        contrast: the share of an object's temperature difference from the air that is seen (thermal crossover,
            wind, damp clothing); each object draws a further factor of 0.75-1.25 around the scene's.
        clutter: how many unlabeled warm or cool patches a scene has (ground: where a car stood, drains,
            puddles; facades: vents and heated rooms), 2-10 deg C off their surroundings (facades), 2-6 (ground).
        haze: the air's attenuation length in metres: a surface ``Z`` metres away is seen
            ``exp(-Z / haze)`` of the way from the air's temperature to its own.
        noise: the sensor's temporal noise, standard deviation as a share of the grey range (v1-v3: 0.01-0.02);
            a second fixed column pattern as strong as v3's comes with it.
    """

    contrast: tuple[float, float] = (0.35, 1.0)
    clutter: tuple[int, int] = (4, 12)
    haze: tuple[float, float] = (40.0, 200.0)
    noise: tuple[float, float] = (0.02, 0.045)


_OBJECT_KINDS_SKIPPED = ("lamp",)  # light sources keep their heat


def _crossover(L: _Layout, temp: np.ndarray, world: ThermalWorld, rng: np.random.Generator) -> None:
    """Objects' temperature differences from the air scaled by the scene's contrast (in place)."""
    air = np.float32(L.env["air"])
    c = rng.uniform(*world.contrast)
    n_obj = len(L.objects)
    per_obj = (c * rng.uniform(0.75, 1.25, max(n_obj, 1))).astype(np.float32)
    for pid in range(_FIRST_OBJECT, len(temp)):
        if L.kinds[pid] in _OBJECT_KINDS_SKIPPED:
            continue
        temp[pid] = air + per_obj[L.objs[pid]] * (temp[pid] - air)


_CLUTTER_GROUND = (ROAD, SIDEWALK, VERGE)
_CLUTTER_WALL = (WALL, HEDGE)


def _clutter(L: _Layout, T: np.ndarray, world: ThermalWorld, rng: np.random.Generator) -> None:
    """Unlabeled warm or cool patches on the ground and the facades, drawn into the temperatures ``T`` (in
    place) where those background parts are visible."""
    part, H, W = L.part, L.H, L.W
    count = int(rng.integers(world.clutter[0], world.clutter[1] + 1))
    patch = np.zeros((H, W), np.float32)
    where = {}  # the pixels of each group of parts, found once
    for _ in range(count):
        wall = rng.random() < 0.4
        if wall not in where:
            where[wall] = np.nonzero(np.isin(part, _CLUTTER_WALL if wall else _CLUTTER_GROUND))
        ys, xs = where[wall]
        if not ys.size:
            continue
        k = int(rng.integers(ys.size))
        y, x = float(ys[k]), float(xs[k])
        if wall:
            Z = max(float(L.depth[ys[k], xs[k]]), 2.0) if np.isfinite(L.depth[ys[k], xs[k]]) else 20.0
            w, h = rng.uniform(0.4, 1.6) * L.f / Z, rng.uniform(0.5, 2.0) * L.f / Z  # metres to pixels
            delta = rng.uniform(3.0, 10.0) * (1.0 if rng.random() < 0.8 else -0.5)
            cv2.rectangle(patch, (round(x - w / 2), round(y - h)), (round(x + w / 2), round(y)), float(delta), -1)
        else:
            Z = max(L.f * L.cam_h / max(y - L.yh, 0.5), 4.0)
            a = rng.uniform(0.3, 1.5) * L.f / Z
            delta = rng.uniform(2.0, 6.0) * (1.0 if rng.random() < 0.7 else -0.6)
            cv2.ellipse(patch, (round(x), round(y)), (max(1, round(a)), max(1, round(a * L.cam_h / Z * 1.5))),
                        0, 0, 360, float(delta), -1)
    visible = np.isin(part, _CLUTTER_GROUND + _CLUTTER_WALL)
    T += _blur(patch, 0.7 * L.scale) * visible


def _haze(L: _Layout, T: np.ndarray, world: ThermalWorld, rng: np.random.Generator) -> None:
    """The air between camera and surface: temperatures pulled towards the air's with distance (in place)."""
    depth = L.depth_map()
    length = np.float32(rng.uniform(*world.haze))
    seen = np.isfinite(depth) & (depth > 0)
    keep = np.exp(-np.where(seen, depth, 0.0) / length).astype(np.float32)
    air = np.float32(L.env["air"])
    T[seen] = air + (T[seen] - air) * keep[seen]


def render_thermal(L: _Layout, rng: np.random.Generator, sensor_scale: float = 1.0,
                   world: ThermalWorld | None = None, world_rng: np.random.Generator | None = None) -> np.ndarray:
    """The thermal rendering (H, W) float32 in [0, 1]: temperatures seen by a microbolometer with automatic gain,
    of ``sensor_scale`` times the image's pixels a side (1: as many; versions v1 and v2). ``world`` (version
    v4) adds crossover, clutter, haze and a noisier sensor, drawn from ``world_rng``."""
    H, W = L.H, L.W
    temp, tex, (t_zenith, t_horizon) = _temperatures(L, rng)
    if world is not None:
        _crossover(L, temp, world, world_rng)
    part = L.part
    texture = np.float32(0.7) * _smooth_noise(rng, H, W, 7) + np.float32(0.3) * _noise(rng, (H, W))
    T = temp.take(part) + tex.take(part) * texture
    # The sky: cold overhead, warmer towards the horizon (a longer path through the air).
    rs = int(min(H, math.ceil(L.yh)))
    ys = np.arange(rs, dtype=np.float32)[:, None] + np.float32(0.5)
    t = np.sqrt(np.clip((L.yh - ys) / max(L.yh, 1.0), 0.0, 1.0))
    sky = part[:rs] == SKY
    T[:rs][sky] = np.broadcast_to(np.float32(t_horizon) + np.float32(t_zenith - t_horizon) * t, (rs, W))[sky]
    # The ground: emissivity falls at grazing angles, so the far ground looks cooler; cast shadows cool it by day.
    r0, Zg = L._ground
    is_ground = np.zeros(len(temp), np.float32)
    is_ground[list(_GROUND_PARTS)] = 1.0
    ground = is_ground.take(part[r0:])
    cool = ((1.0 - np.exp(-Zg / 60.0)) * ((temp[ROAD] - t_horizon) * 0.35)).astype(np.float32)
    if not L.night:
        cool = cool + (np.float32(1.0) - L.shadow[r0:]) * np.float32(L.env["sun"] * rng.uniform(8.0, 14.0))
    T[r0:] -= ground * cool
    if world is not None:
        _clutter(L, T, world, world_rng)
        _haze(L, T, world, world_rng)
    if sensor_scale != 1.0:  # each sensor pixel sees the mean temperature of its patch of the scene
        H, W = max(8, round(L.H * sensor_scale)), max(8, round(L.W * sensor_scale))
        T = cv2.resize(T, (W, H), interpolation=cv2.INTER_AREA)
    T = _blur(T, rng.uniform(0.8, 1.1) * L.scale * sensor_scale)
    # Automatic gain as a camera's display does it: half a linear map of the frame's range, half a coarse
    # histogram equalisation (through the frame's quartiles), so large areas spread over the grey levels.
    sample = T[::2, ::2].ravel()  # percentiles of every fourth pixel (nearest rank)
    ranks = (np.array([0.01, 0.25, 0.5, 0.75, 0.997]) * (sample.size - 1)).round().astype(np.intp)
    q = np.partition(sample, ranks)[ranks].astype(np.float64)
    lo, hi = q[0] - rng.uniform(0.0, 2.0), q[4] + rng.uniform(1.0, 4.0)
    hi = max(hi, lo + 8.0)
    knots = [lo]
    for k in (q[1], q[2], q[3], hi):  # knots at least an eighth of the range apart: no stretching of flat areas
        knots.append(max(k, knots[-1] + (hi - lo) / 8))
    # The display curve as a table over the range (1,024 steps, finer than the 8-bit output).
    span = knots[-1] - lo
    grid = np.linspace(lo, knots[-1], 1024)
    curve = 0.55 * np.interp(grid, knots, (0.05, 0.275, 0.5, 0.725, 0.95)) + 0.4 * (grid - lo) / span + 0.0225
    idx = np.clip((T - np.float32(lo)) * np.float32(1023 / span) + np.float32(0.5), 0, 1023).astype(np.intp)
    img = curve.astype(np.float32).take(idx)
    img += _noise(rng, (H, W)) * np.float32(rng.uniform(0.01, 0.02))
    img += _noise(rng, (1, W)) * np.float32(0.008)  # the fixed column pattern
    if world is not None:  # the noisier sensor: its noise on top of v3's, to the drawn level in all
        extra = max(float(world_rng.uniform(*world.noise)) ** 2 - 0.015 ** 2, 0.0) ** 0.5
        img += _noise(world_rng, (H, W)) * np.float32(extra)
        img += _noise(world_rng, (1, W)) * np.float32(0.008)
    xs = (np.arange(W, dtype=np.float32) + np.float32(0.5)) / np.float32(W) - np.float32(0.5)
    yv = (np.arange(H, dtype=np.float32) + np.float32(0.5)) / np.float32(H) - np.float32(0.5)
    img += np.float32(0.04) * (np.float32(0.25) - (xs[None, :] ** 2 + yv[:, None] ** 2))  # vignetting
    if (H, W) != (L.H, L.W):  # the sensor's image shown at the image's size
        img = cv2.resize(img, (L.W, L.H), interpolation=cv2.INTER_LINEAR)
    return _to_8bit(img)
