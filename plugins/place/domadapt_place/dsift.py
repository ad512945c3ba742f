"""Dense SIFT in torch, equivalent to VLFeat's ``vl_dsift``, and the multi-scale extractor of the DenseVLAD pipeline.

References:
    D. Lowe, "Distinctive image features from scale-invariant keypoints", IJCV 2004 (the descriptor).
    A. Vedaldi and B. Fulkerson, VLFeat (``vl/dsift.c``, ``vl_dsift``, ``vl_phow``; ``apps/recognition/getDenseSIFT.m``).
    A. Torii et al., "24/7 place recognition by view synthesis", CVPR 2015 (DenseVLAD).
    H. Han et al., "Multispectral Domain Invariant Image for Retrieval-based Place Recognition", ICRA 2020, and its
    released recognition code (``recognition/experiments.m``: ``getDenseSIFT`` with step 4, bin 8 and the nine
    scales ``2.^(1:-.5:-3)`` of a 128×128 image).

Conventions follow VLFeat exactly, so that descriptors can be compared element by element with ``vl_dsift`` (and
its Python binding ``cyvlfeat.sift.dsift``):

* the spatial bin centres lie on integer pixels; the upper-left bin of the first descriptor sits at pixel (0, 0) and
  a descriptor spans ``3·bin + 1`` pixels, so an image of side ``S`` gives ``(S - 1 - 3·bin) // step + 1`` frames
  along that side (none when negative); frames are ordered row-major (y outer, x inner);
* element ``t + 8·bx + 32·by`` holds orientation bin ``t`` of spatial bin (``bx`` across columns, ``by`` down rows);
  orientation is ``atan2(dI/drow, dI/dcol)`` mod 2π (clockwise on screen, since rows grow downwards), split
  linearly between the two nearest of 8 bins;
* gradients are central differences inside the image and one-sided on its border;
* each gradient votes into the spatial bins with the bilinear (triangular, unit-height, ``2·bin - 1`` taps) weight,
  with the image padded by continuity. The ``fast`` variant (VLFeat's flat window, the default of
  ``getDenseSIFT``/``vl_phow``) then scales each spatial bin by the mean of the Gaussian window over it; without
  ``fast`` the Gaussian window (σ = ``window_size``·bin around the descriptor centre) multiplies every vote;
* a descriptor is L2 normalised (norm + FLT_EPSILON), clamped at 0.2 and normalised again. VLFeat's MEX and
  cyvlfeat additionally return ``min(512·d, 255)``; that scale is dropped here (the pipeline L2-normalises again).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
import torch.nn.functional as F

from domadapt.plugin import bounded

__all__ = ["DenseSIFT", "DenseSIFTFeatures", "MDII_SCALES", "dense_sift", "frame_grid", "imresize", "smooth"]

#: The nine image scales of the MDI paper's released pipeline, ``2.^(1:-.5:-3)`` (``recognition/experiments.m``).
MDII_SCALES: tuple[float, ...] = tuple(2.0 ** (1 - 0.5 * i) for i in range(9))

_FLT_EPSILON = 1.1920928955078125e-07  # VL_EPSILON_F, added to the norm by vl_dsift
_NUM_SPATIAL = 4
_NUM_ORIENT = 8


class DenseSIFTFeatures(NamedTuple):
    """Descriptors of a batch of same-sized images.

    Attributes:
        descriptors: (N, K, 128) float32, unit L2 norm (or all zero on a flat patch).
        frames: (K, 3) float32: x (column), y (row) of each descriptor centre in input-image pixels (0-based), and
            the bin size in input pixels.
        contrast: (N, K) float32, VLFeat's ``norm`` output: the mean gradient mass per pixel before normalisation.
    """

    descriptors: torch.Tensor
    frames: torch.Tensor
    contrast: torch.Tensor


def frame_grid(height: int, width: int, step: int, bin_size: int) -> tuple[int, int]:
    """Number of descriptors (rows, columns) ``vl_dsift`` places in an image of this size (0 when too small)."""
    span = (_NUM_SPATIAL - 1) * bin_size
    rows = (height - 1 - span) // step + 1 if height - 1 - span >= 0 else 0
    cols = (width - 1 - span) // step + 1 if width - 1 - span >= 0 else 0
    return rows, cols


def _smoothing_matrix(length: int, sigma: float) -> torch.Tensor:
    """(length, length) matrix of ``vl_imsmooth``'s 1-D Gaussian: half-width ceil(4σ), normalised, edge padding."""
    radius = int(math.ceil(4.0 * sigma))
    x = torch.arange(-radius, radius + 1, dtype=torch.float64)
    kernel = torch.exp(-0.5 * (x / sigma) ** 2)
    return _sampling_matrix(length, torch.arange(length), (kernel / kernel.sum()).float()[None])[0]


def _resize_matrix(length: int, scale: float) -> torch.Tensor:
    """(out, length) matrix of :func:`imresize` along one axis (the response of the resize to each unit impulse)."""
    out = max(1, math.ceil(scale * length - 1e-9))
    eye = torch.eye(length, dtype=torch.float32)[None, None]
    return F.interpolate(eye, size=(out, length), mode="bicubic", align_corners=False, antialias=True)[0, 0]


def _apply_separable(images: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
    """``rows @ image @ cols.T`` for every image of (N, C, H, W): the form of every linear resampling used here."""
    n, c, h, w = images.shape
    t = images.reshape(n * c * h, w) @ cols.T
    t = rows @ t.reshape(n * c, h, cols.shape[0])
    return t.reshape(n, c, rows.shape[0], cols.shape[0])


def smooth(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian smoothing as VLFeat's ``vl_imsmooth`` does it.

    Half-width ``ceil(4σ)``, a normalised kernel, the image padded by continuity (edge replication). ``σ <= 0`` is
    the identity, as in VLFeat.
    """
    if sigma <= 0:
        return images
    h, w = images.shape[-2:]
    rows = _smoothing_matrix(h, sigma).to(images.device)
    return _apply_separable(images.float(), rows, rows if h == w else _smoothing_matrix(w, sigma).to(images.device))


def imresize(images: torch.Tensor, scale: float) -> torch.Tensor:
    """Resize by ``scale`` to MATLAB ``imresize``'s output size, ``ceil(scale · side)``.

    Bicubic (Keys, a = -0.5) with an antialiasing kernel widened by ``1/scale`` when shrinking, as MATLAB's default;
    torch's antialiased bicubic is that filter (PIL's), differing from MATLAB only in how the border is extended.
    """
    if scale == 1.0:
        return images
    h, w = images.shape[-2:]
    size = (max(1, math.ceil(scale * h - 1e-9)), max(1, math.ceil(scale * w - 1e-9)))
    return F.interpolate(images, size=size, mode="bicubic", align_corners=False, antialias=True)


def _gradients(images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """d/dcol and d/drow: central differences, one-sided at the border (vl_dsift_process)."""

    def diff(x: torch.Tensor, dim: int) -> torch.Tensor:
        n = x.shape[dim]
        if n == 1:
            return torch.zeros_like(x)
        out = torch.empty_like(x)  # every element is written below
        torch.sub(x.narrow(dim, 2, n - 2), x.narrow(dim, 0, n - 2), out=out.narrow(dim, 1, n - 2))
        out.narrow(dim, 1, n - 2).mul_(0.5)
        out.narrow(dim, 0, 1).copy_(x.narrow(dim, 1, 1) - x.narrow(dim, 0, 1))
        out.narrow(dim, n - 1, 1).copy_(x.narrow(dim, n - 1, 1) - x.narrow(dim, n - 2, 1))
        return out

    return diff(images, -1), diff(images, -2)


def _orientation_maps(images: torch.Tensor) -> torch.Tensor:
    """(N, 1, H, W) → (N, 8, H, W): gradient magnitude split linearly between the two nearest orientation bins."""
    gx, gy = _gradients(images)
    position = torch.atan2(gy, gx).mul_(_NUM_ORIENT / (2 * math.pi))  # in [-4, 4]
    magnitude = torch.hypot(gx, gy)
    position = torch.where(position < 0, position + _NUM_ORIENT, position)
    lower_bin = position.to(torch.int64)  # truncation is floor here: position >= 0
    upper_share = position.sub_(lower_bin).mul_(magnitude)
    # An angle just below 2π can round to bin 8; it is bin 0 (vl_mod_2pi_f), hence the wrap by bit mask.
    lower_bin.bitwise_and_(_NUM_ORIENT - 1)
    maps = torch.zeros(images.shape[0], _NUM_ORIENT, *images.shape[2:], dtype=images.dtype, device=images.device)
    # The two bins of a pixel always differ, so plain scatters (no accumulation) suffice.
    maps.scatter_(1, lower_bin, magnitude.sub_(upper_share))
    maps.scatter_(1, lower_bin.add_(1).bitwise_and_(_NUM_ORIENT - 1), upper_share)
    return maps


def _bin_kernels(bin_size: int, fast: bool, window_size: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-spatial-bin 1-D voting kernels over offsets ``-(bin-1)..bin-1`` and the per-bin weights applied after.

    Returns ``(kernels, weights)``: kernels (B, 2·bin - 1) with B = 1 (fast: the shared triangle) or 4 (one
    triangle × Gaussian window per bin), weights (4,) multiplying each bin afterwards (fast: the Gaussian window's
    mean over the bin, VLFeat's compensation for the flat window; otherwise ones).
    """
    u = torch.arange(-bin_size + 1, bin_size, dtype=torch.float64)
    triangle = 1.0 - u.abs() / bin_size
    # Offset of each spatial bin's centre from the descriptor centre, and the window's σ (both vl_dsift's).
    delta = bin_size * (torch.arange(_NUM_SPATIAL, dtype=torch.float64) - 0.5 * (_NUM_SPATIAL - 1))
    sigma = bin_size * window_size
    # A vote from offset u of the bin centre lies u + delta from the descriptor centre.
    window = torch.exp(-0.5 * ((u[None, :] + delta[:, None]) / sigma) ** 2)
    if fast:
        return triangle[None].float(), window.mean(dim=1).float()
    return (triangle[None, :] * window).float(), torch.ones(_NUM_SPATIAL, dtype=torch.float32)


def _sampling_matrix(length: int, centres: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """(B, G, length) matrix whose rows apply each kernel at each centre, with padding by continuity folded in."""
    taps = kernels.shape[1]
    radius = taps // 2
    cols = (centres[:, None] + torch.arange(-radius, radius + 1)[None, :]).clamp_(0, length - 1)  # (G, taps)
    matrix = torch.zeros(kernels.shape[0], centres.numel(), length, dtype=torch.float32)
    src = kernels[:, None, :].expand(-1, centres.numel(), -1).contiguous()
    matrix.scatter_add_(2, cols[None].expand(kernels.shape[0], -1, -1).contiguous(), src)
    return matrix


@functools.lru_cache(maxsize=64)
def _binning_operator(length: int, frames: int, step: int, bin_size: int, fast: bool,
                      window_size: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The per-axis sampling matrix and the (4, 4, 1) bin weights of one geometry (cached: the pipeline reuses
    the same few image sizes for every batch)."""
    kernels, weights = _bin_kernels(bin_size, fast, window_size)
    pitch = math.gcd(step, bin_size)
    # Frame f, bin b has its centre at f·step + b·bin = pitch · (f·step/pitch + b·bin/pitch): a lattice of pitch
    # gcd(step, bin) holds every bin centre of every frame.
    lattice = (frames - 1) * (step // pitch) + (_NUM_SPATIAL - 1) * (bin_size // pitch) + 1
    matrix = _sampling_matrix(length, torch.arange(lattice) * pitch, kernels)
    return matrix, weights.view(_NUM_SPATIAL, 1, 1) * weights.view(1, _NUM_SPATIAL, 1)


def _bins_into(images: torch.Tensor, my: torch.Tensor, mx: torch.Tensor, bin_weights: torch.Tensor, rows: int,
               cols: int, ms: int, mb: int, out: torch.Tensor) -> None:
    """Spatial binning of a chunk: orientation maps, the two sampling products, the strided gather into ``out``."""
    n, _, height, width = images.shape
    maps = _orientation_maps(images)  # (n, 8, H, W)
    nk, gy, gx = my.shape[0], my.shape[1], mx.shape[1]
    # Columns first: one large (n·8·H, W) × (W, B·Gx) product, then rows: a batched (B·Gy, H) × (H, B·Gx) product.
    t = maps.reshape(n * _NUM_ORIENT * height, width) @ mx.reshape(nk * gx, width).T
    t = my.reshape(nk * gy, height) @ t.reshape(n * _NUM_ORIENT, height, nk * gx)  # (n·8, B·Gy, B·Gx)
    # Orientation innermost before the gather, so each of the 16 reads per lattice point is 8 contiguous floats.
    t = t.view(n, _NUM_ORIENT, nk * gy, nk * gx).permute(0, 2, 3, 1).contiguous()  # (n, B·Gy, B·Gx, 8)
    # Frame f, bin b is lattice point f·ms + b·mb, read from kernel b's block when there is one per bin
    # (Gaussian window): a strided view, no index tensors.
    s0, sy, sx = t.stride(0), t.stride(1), t.stride(2)
    by_stride = mb * sy + (gy * sy if nk > 1 else 0)
    bx_stride = mb * sx + (gx * sx if nk > 1 else 0)
    view = t.as_strided((n, rows, cols, _NUM_SPATIAL, _NUM_SPATIAL, _NUM_ORIENT),
                        (s0, ms * sy, ms * sx, by_stride, bx_stride, 1))
    torch.mul(view, bin_weights, out=out)  # bin weights applied; layout t + 8·bx + 32·by, frames row-major


def dense_sift(images: torch.Tensor, step: int = 4, bin_size: int = 8, *, fast: bool = True,
               window_size: float = 2.0, root: bool = False, out: torch.Tensor | None = None) -> DenseSIFTFeatures:
    """Dense SIFT descriptors of a batch, as ``vl_dsift(I, 'step', step, 'size', bin_size[, 'fast'])`` computes them.

    The spatial binning is a separable linear filter evaluated only where descriptors need it: the bin centres of
    all frames lie on a lattice of pitch ``gcd(step, bin)``, so each orientation map is multiplied by one small
    matrix per axis (kernel taps at those lattice points, border replication folded in), and the 4×4 bins of each
    frame are gathered from the result. This costs a few dense matrix products instead of a full-resolution
    convolution per orientation.

    Args:
        images: (N, 1, H, W) float grey images (any range; VLFeat's pipelines feed [0, 1]).
        step: pixels between neighbouring descriptor centres.
        bin_size: side of a spatial bin in pixels.
        fast: VLFeat's flat window (``'fast'``); otherwise the Gaussian window on every vote.
        window_size: σ of the Gaussian window in bins (``vl_dsift``'s default 2; ``vl_phow`` uses 1.5).
        root: RootSIFT (Arandjelović and Zisserman, CVPR 2012): L1 normalise, then square root.
        out: optional (N, K, 128) float32 tensor (may be a slice of a larger one along K) to write into.

    Returns:
        :class:`DenseSIFTFeatures` with frames in input pixels and bin size ``bin_size``.
    """
    if images.dim() != 4 or images.shape[1] != 1:
        raise ValueError(f"dense_sift expects (N, 1, H, W) grey images, got shape {tuple(images.shape)}")
    images = images.float()
    n, _, height, width = images.shape
    rows, cols = frame_grid(height, width, step, bin_size)
    k = rows * cols
    frames_x = torch.arange(cols, dtype=torch.float32) * step + 0.5 * bin_size * (_NUM_SPATIAL - 1)
    frames_y = torch.arange(rows, dtype=torch.float32) * step + 0.5 * bin_size * (_NUM_SPATIAL - 1)
    frames = torch.stack([frames_x.repeat(rows), frames_y.repeat_interleave(cols),
                          torch.full((k,), float(bin_size))], dim=1)
    if k == 0:
        empty = images.new_zeros(n, 0, _NUM_SPATIAL ** 2 * _NUM_ORIENT)
        return DenseSIFTFeatures(empty, frames, images.new_zeros(n, 0))

    pitch = math.gcd(step, bin_size)
    ms, mb = step // pitch, bin_size // pitch
    my, bin_weights = _binning_operator(height, rows, step, bin_size, fast, window_size)
    mx, _ = _binning_operator(width, cols, step, bin_size, fast, window_size)
    my, mx, bin_weights = my.to(images.device), mx.to(images.device), bin_weights.to(images.device)
    if out is None:
        out = torch.empty(n, k, _NUM_SPATIAL ** 2 * _NUM_ORIENT, dtype=torch.float32, device=images.device)
    # Images go through in chunks whose eight orientation maps stay cache-sized (~4 MB): the per-pixel passes
    # are memory bound, and a whole batch of 256×256 maps is tens of megabytes.
    chunk = max(1, (1 << 20) // (_NUM_ORIENT * height * width))
    contrast = images.new_empty(n, k)
    for start in range(0, n, chunk):
        stop = min(n, start + chunk)
        d = out[start:stop]
        _bins_into(images[start:stop], my, mx, bin_weights, rows, cols, ms, mb,
                   d.view(stop - start, rows, cols, _NUM_SPATIAL, _NUM_SPATIAL, _NUM_ORIENT))
        frame_side = bin_size * (_NUM_SPATIAL - 1) + 1
        torch.sum(d, dim=2, out=contrast[start:stop]).div_(frame_side * frame_side)
        # vl_dsift: a = d/(|d|+e); b = min(a, 0.2); out = b/(|b|+e). With c = min(d, 0.2(|d|+e)) = b(|d|+e)
        # this is c / (|c| + e(|d|+e)) exactly, one pass fewer over the descriptors.
        norm1 = d.norm(dim=2, keepdim=True).add_(_FLT_EPSILON)
        torch.minimum(d, norm1 * 0.2, out=d)
        d.div_(d.norm(dim=2, keepdim=True).add_(norm1.mul_(_FLT_EPSILON)))
        if root:
            d.div_(d.sum(dim=2, keepdim=True).clamp_(min=1e-12)).sqrt_()
    return DenseSIFTFeatures(out, frames, contrast)


class DenseSIFT:
    """Multi-scale dense SIFT of a batch: resize, smooth, ``vl_dsift`` per scale, frames in input pixels.

    This is ``getDenseSIFT`` of VLFeat's recognition app as the MDI paper's pipeline calls it (step 4, bin 8, the
    nine scales ``2.^(1:-.5:-3)``, flat window, float descriptors), plus ``vl_phow``'s smoothing of each resized
    image by σ = bin / magnif before extraction (``magnif: null`` turns it off, which is what ``getDenseSIFT``
    itself does). Scales at which the image is smaller than one descriptor contribute nothing (for a 128×128 image
    the two smallest, 23 and 16 pixels, are below the 25-pixel support of bin 8).
    """

    @dataclass
    class Config:
        step: int = bounded(4, min=1, doc="pixels between descriptor centres")
        bin: int = bounded(8, min=1, doc="spatial bin side in pixels")
        scales: list[float] = field(default_factory=lambda: list(MDII_SCALES))
        fast: bool = True
        window_size: float = bounded(2.0, min=0.0, min_exclusive=True, doc="Gaussian window σ in bins")
        magnif: float | None = bounded(6.0, min=0.0, min_exclusive=True,
                                       doc="smooth each scale by σ = bin / magnif first; null: no smoothing")
        contrast_threshold: float = bounded(0.0, min=0.0, doc="zero descriptors whose contrast is below this")
        root: bool = False

        def check(self) -> None:
            if not self.scales:
                raise ValueError("scales: expected a non-empty list of positive numbers, got []")
            bad = [s for s in self.scales if not (isinstance(s, (int, float)) and math.isfinite(s) and s > 0)]
            if bad:
                raise ValueError(f"scales: {bad[0]!r} is not accepted; every scale must be a positive number")

    def __init__(self, config: "DenseSIFT.Config | None" = None):
        self.config = config if config is not None else self.Config()
        self.config.check()
        self._matrices: dict[tuple[int, float], torch.Tensor] = {}

    def _scale_matrix(self, length: int, scale: float) -> torch.Tensor:
        """Resize then smooth along one axis, as one (out, length) matrix (both are linear; cached per size)."""
        key = (length, scale)
        if key not in self._matrices:
            m = _resize_matrix(length, scale) if scale != 1.0 else torch.eye(length)
            if self.config.magnif is not None:
                m = _smoothing_matrix(m.shape[0], self.config.bin / self.config.magnif) @ m
            self._matrices[key] = m
        return self._matrices[key]

    def __call__(self, images: torch.Tensor) -> DenseSIFTFeatures:
        """(N, 1, H, W) → descriptors (N, K, 128) of all scales, concatenated in scale order."""
        if images.dim() != 4 or images.shape[1] != 1:
            raise ValueError(f"DenseSIFT expects (N, 1, H, W) grey images, got shape {tuple(images.shape)}")
        cfg = self.config
        images = images.float()
        h, w = images.shape[-2:]
        plan = []  # (scale, row matrix, column matrix, frames) of the scales with at least one frame
        for scale in cfg.scales:
            rows = self._scale_matrix(h, scale).to(images.device)
            cols = rows if w == h else self._scale_matrix(w, scale).to(images.device)
            fy, fx = frame_grid(rows.shape[0], cols.shape[0], cfg.step, cfg.bin)
            if fy * fx:
                plan.append((scale, rows, cols, fy * fx))
        total = sum(p[3] for p in plan)
        # All scales write into one preallocated tensor: no concatenation copy of ~6,000×128 floats per image.
        d = images.new_empty(images.shape[0], total, 128)
        frames, contrasts, offset = [], [], 0
        for scale, rows, cols, k in plan:
            feats = dense_sift(_apply_separable(images, rows, cols), cfg.step, cfg.bin, fast=cfg.fast,
                               window_size=cfg.window_size, root=cfg.root, out=d[:, offset:offset + k])
            frames.append(feats.frames / scale)  # centres and bin size in input pixels (getDenseSIFT, 0-based)
            contrasts.append(feats.contrast)
            offset += k
        if not plan:
            return DenseSIFTFeatures(d, images.new_zeros(0, 3), images.new_zeros(images.shape[0], 0))
        contrast = torch.cat(contrasts, dim=1)
        if cfg.contrast_threshold > 0:
            d.mul_((contrast >= cfg.contrast_threshold).unsqueeze(-1))
        return DenseSIFTFeatures(d, torch.cat(frames, dim=0), contrast)
