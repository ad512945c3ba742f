"""The RGB rendering of a synthetic driving scene, from its layout.

By day: a sky gradient with clouds, each object's own random colour, texture noise, shading from above, cast
shadows, haze with distance, mild sensor noise. By night: a dark sky, low ambient light, pools of street light,
the car's own headlight beam, glowing head- and tail-lights, lit windows, a raised gain with strong sensor noise;
unlit objects are hard to see.
"""

from __future__ import annotations

import math

import numpy as np

from .driving_background import (
    BUMP, BUMP_STRIPE, CURB, GUARDRAIL, HEDGE, MARKING, POST, ROAD, SIDEWALK, SKY, SKYLINE, VERGE, WALL, WINDOW,
    WINDOW_LIT, _FIRST_OBJECT)
from .driving_image import _blur, _noise, _smooth_noise, _to_8bit
from .driving_objects import _CLOTHES, _PAINTS
from .driving_scene import _Layout


# RGB of object parts by kind: (albedo, or None for the object's own colour; jitter; texture strength).
_RGB_KINDS = {
    "car_body": (None, 0.0, 0.04), "car_window": ((0.12, 0.14, 0.17), 0.2, 0.1),
    "car_wheel": ((0.05, 0.05, 0.05), 0.1, 0.05), "bike_tyre": ((0.05, 0.05, 0.05), 0.1, 0.05),
    "car_light_rear": ((0.65, 0.08, 0.06), 0.05, 0.05), "car_light_front": ((0.85, 0.85, 0.8), 0.05, 0.05),
    "plate": ((0.85, 0.85, 0.8), 0.05, 0.05), "grille": ((0.08, 0.08, 0.09), 0.1, 0.08),
    "exhaust": ((0.08, 0.08, 0.09), 0.1, 0.08), "clothes_top": (None, 0.0, 0.1), "clothes_bottom": (None, 0.0, 0.1),
    "skin": (None, 0.0, 0.04), "hair": (None, 0.0, 0.08), "bike_frame": (None, 0.0, 0.08),
    "bike_body": (None, 0.0, 0.05), "cone": ((0.95, 0.32, 0.06), 0.08, 0.05),
    "cone_stripe": ((0.92, 0.92, 0.9), 0.03, 0.05), "cone_base": ((0.12, 0.12, 0.12), 0.1, 0.08),
    "car_stop": (None, 0.0, 0.15), "trunk": ((0.28, 0.2, 0.14), 0.2, 0.2), "foliage": ((0.16, 0.3, 0.1), 0.3, 0.5),
    "pole": ((0.5, 0.5, 0.52), 0.2, 0.08), "lamp": ((0.75, 0.75, 0.7), 0.05, 0.05), "sign": (None, 0.0, 0.08)}
# Lights by night: (colour, strength low, high); car lights only when the car's lights are on.
_EMIT_KINDS = {"car_light_rear": ((1.0, 0.12, 0.08), 0.7, 1.2), "car_light_front": ((1.0, 0.95, 0.8), 1.5, 2.5),
               "lamp": ((1.0, 0.85, 0.55), 1.5, 2.5)}
_SKIN = (0.8, 0.6, 0.48)
_HAIR = ((0.06, 0.05, 0.04), (0.25, 0.18, 0.1), (0.5, 0.5, 0.5))
_SIGNS = ((0.1, 0.25, 0.7), (0.8, 0.1, 0.1), (0.9, 0.9, 0.9))


def _rgb_tables(L: _Layout, rng: np.random.Generator):
    """Per part: albedo (P, 3), emission (P, 3) and texture strength (P,)."""
    night = L.night
    P = len(L.kinds)
    base = np.zeros((P, 3), np.float64)
    amp = np.zeros(P)
    tex = np.zeros(P, np.float32)
    emit = np.zeros((P, 3), np.float32)
    u = rng.random(16)
    walk = ((0.58, 0.56, 0.53), (0.62, 0.45, 0.4), (0.5, 0.5, 0.5))[int(u[0] * 3)]
    verge = ((0.28, 0.36, 0.18), (0.4, 0.36, 0.25), (0.22, 0.3, 0.15))[int(u[1] * 3)]
    wall = ((0.7, 0.66, 0.58), (0.55, 0.55, 0.56), (0.6, 0.38, 0.3), (0.82, 0.8, 0.76),
            (0.4, 0.42, 0.45))[int(u[2] * 5)]
    yellow_bump = u[3] < 0.6
    road = 0.33 * (0.7 + 0.55 * u[4])
    bg = {SKY: ((0.6, 0.7, 0.85), 0.0, 0.0), SKYLINE: ((0.5, 0.54, 0.6), 0.15, 0.1), VERGE: (verge, 0.15, 0.35),
          SIDEWALK: (walk, 0.1, 0.15), ROAD: ((road, road, road * 1.06), 0.08, 0.12),
          MARKING: ((0.85, 0.85, 0.82), 0.08, 0.06), CURB: ((0.72, 0.72, 0.7), 0.1, 0.12),
          BUMP: ((0.8, 0.68, 0.15) if yellow_bump else (0.2, 0.2, 0.2), 0.1, 0.08),
          BUMP_STRIPE: ((0.1, 0.1, 0.1) if yellow_bump else (0.9, 0.9, 0.88), 0.05, 0.05),
          WALL: (wall, 0.15, 0.15), WINDOW: ((0.16, 0.2, 0.26), 0.2, 0.1), WINDOW_LIT: ((0.2, 0.18, 0.12), 0.0, 0.05),
          HEDGE: ((0.14, 0.28, 0.1), 0.2, 0.45), GUARDRAIL: ((0.72, 0.74, 0.76), 0.08, 0.06),
          POST: ((0.55, 0.56, 0.58), 0.1, 0.05)}
    for pid, (c, a, t) in bg.items():
        base[pid], amp[pid], tex[pid] = c, a, t
    if night:
        emit[WINDOW_LIT] = np.array((1.0, 0.8, 0.5)) * (0.35 + 0.35 * u[5])
    uo = rng.random((max(1, len(L.objects)), 4))
    colours = {}
    for i, ob in enumerate(L.objects):
        k = ob["kind"]
        if k == "car":
            colours[i] = _PAINTS[ob["paint"]][0]
        elif k == "person":
            skin = tuple(c * (0.45 + 0.6 * uo[i, 0]) for c in _SKIN)
            colours[i] = (_CLOTHES[ob["top"]], _CLOTHES[ob["bottom"]], skin, _HAIR[int(uo[i, 1] * 3)])
        elif k == "bike":
            colours[i] = _CLOTHES[ob["colour"]]
        elif k == "car_stop":
            colours[i] = (0.85, 0.72, 0.15) if ob["painted"] else (0.6, 0.6, 0.58)
        elif k == "sign":
            colours[i] = _SIGNS[int(uo[i, 2] * 3)]
    which = {"clothes_top": 0, "clothes_bottom": 1, "skin": 2, "hair": 3}
    up = rng.random((P, 2))
    for pid in range(_FIRST_OBJECT, P):
        kind, o = L.kinds[pid], L.objs[pid]
        c, a, t = _RGB_KINDS[kind]
        if c is None:
            c, a = colours[o], 0.1 if kind != "skin" else 0.03
            if kind in which:
                c = c[which[kind]]
        base[pid], amp[pid], tex[pid] = c, a, t
        if kind == "car_window" and not night:
            base[pid] += 0.2 * up[pid, 0]  # the sky's reflection
        elif kind == "plate" and up[pid, 0] < 0.3:
            base[pid] = (0.85, 0.78, 0.2)
        if kind in _EMIT_KINDS and (L.objects[o].get("lights") if kind != "lamp" else night):
            colour, lo, hi = _EMIT_KINDS[kind]
            emit[pid] = np.array(colour) * (lo + (hi - lo) * up[pid, 1])
    jitter = 1.0 + amp[:, None] * (2.0 * rng.random((P, 3)) - 1.0)
    alb = (np.clip(base * jitter, 0.0, 1.0) * np.array(L.shade)[:, None]).astype(np.float32)
    return alb, emit, tex


def render_rgb(L: _Layout, rng: np.random.Generator) -> np.ndarray:
    """The RGB rendering (H, W, 3) float32 in [0, 1]."""
    H, W = L.H, L.W
    alb, emit, tex = _rgb_tables(L, rng)
    part = L.part
    rs = int(min(H, math.ceil(L.yh)))          # rows that may hold sky
    ys = np.arange(rs, dtype=np.float32)[:, None, None] + np.float32(0.5)
    t = np.clip((L.yh - ys) / max(L.yh, 1.0), 0.0, 1.0)  # 0 at the horizon, 1 at the top
    sky = part[:rs] == SKY
    depth = L.depth_map()
    texture = np.float32(0.6) * _smooth_noise(rng, H, W, 6) + np.float32(0.4) * _noise(rng, (H, W))
    lum = np.float32(1.0) + tex.take(part) * texture
    if not L.night:
        light = lum * L.vertical_shade(1.1 * rng.uniform(0.85, 1.1), 0.72 * rng.uniform(0.85, 1.1))
        light = np.where(part < _FIRST_OBJECT, light * L.shadow, light)
        img = alb.take(part, axis=0) * light[..., None]
        horizon = np.clip(np.array((0.78, 0.83, 0.9)) * rng.uniform(0.9, 1.1, 3), 0, 1).astype(np.float32)
        zenith = np.array((0.62, 0.64, 0.68)) if L.env["sun"] < 0.45 else np.clip(
            np.array((0.3, 0.5, 0.85)) * rng.uniform(0.85, 1.15, 3), 0, 1)
        clouds = np.clip(_smooth_noise(rng, rs, W, 10) * np.float32(rng.uniform(0.1, 0.3)), 0.0, None)
        sky_rgb = horizon + (zenith.astype(np.float32) - horizon) * t + clouds[..., None]
        np.copyto(img[:rs], sky_rgb, where=sky[..., None])
        haze = np.float32(1.0) - np.exp(depth * np.float32(-1.0 / rng.uniform(150.0, 400.0)))
        haze[:rs][sky] = 0.0
        img += (horizon - img) * haze[..., None]
        img = _blur(img, 0.45 * L.scale)
        img *= np.float32(rng.uniform(0.9, 1.1))
        img += _noise(rng, (H, W, 3)) * np.float32(0.012)
        gamma = rng.uniform(0.9, 1.1)
    else:
        Zc = np.where(np.isfinite(depth), depth, np.float32(1e3))
        Zc[:rs][sky] = 1e3
        X = (np.arange(W, dtype=np.float32)[None, :] + np.float32(0.5 - L.cx)) * Zc * np.float32(1.0 / L.f)
        # Ambient light, the car's own low beam (a cone ahead, fading with distance) and pools of street light.
        beam = np.exp(-np.square(X / (np.float32(0.35) * Zc + np.float32(0.8)))) / (
            np.float32(1.0) + np.square(Zc * np.float32(1 / 14.0)))
        beam[Zc < 2.0] = 0.0
        light = np.float32(rng.uniform(0.02, 0.06)) + np.float32(rng.uniform(0.4, 0.8)) * beam
        for lx, lz in L.lamps:
            d2 = np.square(X - np.float32(lx)) + np.square(Zc - np.float32(lz))
            light += np.float32(rng.uniform(0.3, 0.7)) * np.exp(d2 * np.float32(-0.5 / rng.uniform(3.0, 5.5) ** 2))
        img = alb.take(part, axis=0) * (lum * light)[..., None]
        glow = (np.array((0.12, 0.09, 0.06)) * rng.uniform(0.3, 1.0)).astype(np.float32)  # city glow
        sky_rgb = np.array((0.015, 0.02, 0.035), np.float32) * (1 - t) + glow * np.exp(-6 * t)
        np.copyto(img[:rs], sky_rgb, where=sky[..., None])
        e = emit.take(part, axis=0)
        img += e + np.float32(0.5) * _blur(e, 1.2 * L.scale) + np.float32(0.8) * _blur(e, 4.0 * L.scale)
        img = _blur(img, 0.6 * L.scale)
        img *= np.float32(rng.uniform(1.0, 1.6))
        img += _noise(rng, (H, W, 1)) * np.float32(rng.uniform(0.03, 0.06)) + _noise(rng, (H, W, 3)) * np.float32(0.015)
        gamma = rng.uniform(0.75, 0.9)
    return _to_8bit(img, gamma)
