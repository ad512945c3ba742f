"""Discriminability constraint, Eq. (4) of MDI (Han et al., ICRA 2020).

``L_disc(A) = 1/N sum_(i,j) (1 - SSIM(Y_A, Y_AB)) / 2``: single-scale SSIM (Wang et al. 2004) between the invariant
image of an image and that of its translation, with a 3x3 *block* (uniform) filter instead of the usual Gaussian,
so local structure, not just pixel values, must agree. Local statistics are taken over valid 3x3 windows (no
padding), variances are the biased ones, and ``C1 = (0.01 L)^2``, ``C2 = (0.03 L)^2`` with data range ``L = 1`` —
the released MDII code's constants. ``ssim`` equals scikit-image's ``structural_similarity`` with
``win_size=3, gaussian_weights=False, use_sample_covariance=False, data_range=1``.

The released MDII code computes this loss but never adds it to the objective; the paper weighs it 0.1 (lambda_1).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ..config import bounded
from .base import ConstraintLoss


def ssim_map(x: torch.Tensor, y: torch.Tensor, window: int = 3, data_range: float = 1.0) -> torch.Tensor:
    """Per-pixel SSIM over valid ``window x window`` box windows, shape (N, C, H-window+1, W-window+1)."""
    x, y = x.float(), y.float()
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    # One pooling call over the five stacked statistics keeps this to a single pass over memory.
    stats = F.avg_pool2d(torch.cat([x, y, x * x, y * y, x * y], dim=1), window, stride=1)
    mu_x, mu_y, xx, yy, xy = stats.chunk(5, dim=1)
    var_x = xx - mu_x * mu_x
    var_y = yy - mu_y * mu_y
    cov = xy - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * cov + c2)
    den = (mu_x * mu_x + mu_y * mu_y + c1) * (var_x + var_y + c2)
    return num / den


def ssim(x: torch.Tensor, y: torch.Tensor, window: int = 3, data_range: float = 1.0) -> torch.Tensor:
    """Mean SSIM (a scalar) between two image batches."""
    return ssim_map(x, y, window, data_range).mean()


class SSIMDiscLoss(ConstraintLoss):
    """``mean(clamp((1 - SSIM(Y_A, Y_AB)) / 2, 0, 1))`` and the same for B."""

    needs = ("y_a", "y_ab", "y_b", "y_ba")

    @dataclass
    class Config:
        window: int = bounded(3, min=1)
        data_range: float = bounded(1.0, min=0.0, min_exclusive=True)

    def _term(self, ref: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
        s = ssim_map(ref, other, self.config.window, self.config.data_range)
        return torch.clamp((1 - s) / 2, 0, 1).mean()

    def forward(self, ctx):
        return {"A": self._term(ctx.y_a, ctx.y_ab), "B": self._term(ctx.y_b, ctx.y_ba)}
