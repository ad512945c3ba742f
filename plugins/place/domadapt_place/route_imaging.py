"""The image tools the synthetic route's worlds are painted and viewed with: scikit-image's photographs (and its
gravel texture), antialiased resizing, seamless tiling, a separable Gaussian blur, and per-pose values shaped to
broadcast over a view's pixels."""

from __future__ import annotations

import functools
import math

import numpy as np
import torch
import torch.nn.functional as F

_PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "stereo_motorcycle", "immunohistochemistry",
           "hubble_deep_field", "retina")


@functools.lru_cache(maxsize=1)
def _photos() -> tuple[np.ndarray, ...]:
    """scikit-image's colour photographs as float32 (H, W, 3) in [0, 1], and its gravel texture (H, W)."""
    import skimage.data

    out = []
    for name in _PHOTOS:
        img = getattr(skimage.data, name)()
        img = img[0] if isinstance(img, tuple) else img  # stereo_motorcycle: (left, right, disparity)
        out.append(np.asarray(img[..., :3], dtype=np.float32) / 255.0)
    out.append(np.asarray(skimage.data.gravel(), dtype=np.float32) / 255.0)
    return tuple(out)


def _resize(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """(H, W[, C]) float image resized to (h, w[, C]) with antialiasing."""
    t = torch.from_numpy(np.ascontiguousarray(img))
    t = t.permute(2, 0, 1)[None] if t.ndim == 3 else t[None, None]
    t = F.interpolate(t, size=(h, w), mode="bilinear", antialias=True, align_corners=False)[0]
    return (t.permute(1, 2, 0) if img.ndim == 3 else t[0]).numpy()


def _tile_width(img: np.ndarray, w: int) -> np.ndarray:
    """``img`` repeated with alternate horizontal flips (seamless) until it is at least ``w`` wide."""
    parts, total, flip = [], 0, False
    while total < w:
        parts.append(img[:, ::-1] if flip else img)
        total += img.shape[1]
        flip = not flip
    return np.concatenate(parts, axis=1)


def _blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (N, C, H, W), reflecting at the borders."""
    r = max(1, int(math.ceil(2.5 * sigma)))
    k = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=x.dtype) / sigma) ** 2)
    k = k / k.sum()
    c = x.shape[1]
    x = F.conv2d(F.pad(x, (r, r, 0, 0), mode="reflect"), k.view(1, 1, 1, -1).repeat(c, 1, 1, 1), groups=c)
    return F.conv2d(F.pad(x, (0, 0, r, r), mode="reflect"), k.view(1, 1, -1, 1).repeat(c, 1, 1, 1), groups=c)


def _column(x) -> torch.Tensor:
    """Per-pose values as a float32 (N, 1, 1) tensor, to broadcast over a view's pixels."""
    return torch.as_tensor(np.asarray(x, dtype=np.float32))[:, None, None]
