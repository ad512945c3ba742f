"""Pixel helpers both renderings of the synthetic driving scenes share: cheap Gaussian noise, smooth noise,
blur and 8-bit quantisation."""

from __future__ import annotations

import math
from statistics import NormalDist

import cv2
import numpy as np


# Standard normal quantiles of the 256 byte values: a byte drawn uniformly maps to a (256-level) Gaussian draw,
# several times cheaper than drawing Gaussians.
_GAUSS = np.array([NormalDist().inv_cdf((k + 0.5) / 256) for k in range(256)], np.float32).reshape(1, 256)


def _noise(rng: np.random.Generator, shape) -> np.ndarray:
    """Gaussian noise of unit standard deviation (256 levels), float32, of ``shape`` (2-D, or 3-D with up to 4
    channels)."""
    n = int(np.prod(shape))
    u8 = np.frombuffer(rng.bytes(n), np.uint8).reshape(shape if len(shape) == 2 or shape[-1] > 1 else shape[:2])
    return cv2.LUT(u8, _GAUSS).reshape(shape)


def _smooth_noise(rng: np.random.Generator, H: int, W: int, cell: int) -> np.ndarray:
    """Zero-mean noise of structure ``cell`` pixels (a small random field resized up), float32."""
    small = _noise(rng, (max(2, H // cell + 2), max(2, W // cell + 2)))
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0.05:
        return img
    k = max(3, 2 * int(math.ceil(2.5 * sigma)) + 1)
    return cv2.GaussianBlur(img, (k, k), sigma, borderType=cv2.BORDER_REFLECT)


def _to_8bit(img: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    """``img`` clipped to [0, 1], raised to ``gamma`` and quantised to 8 bits (as a PNG stores it), float32."""
    u8 = np.clip(img * np.float32(255.0) + np.float32(0.5), 0.0, 255.0).astype(np.uint8)
    lut = (np.round(255.0 * (np.arange(256) / 255.0) ** gamma) / 255.0).astype(np.float32)
    return cv2.LUT(u8, lut.reshape(1, 256))
