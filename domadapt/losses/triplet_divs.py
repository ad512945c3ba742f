"""Diversity constraint, Eq. (5) of MDI (Han et al., ICRA 2020).

``L_divs(A) = max(d(F_A, F_AB) - d(F_A, F_B) + alpha, 0)`` with ``alpha = 1``: the halfway feature of M for an image
(anchor ``F_A = M_L(X_A)``) must be closer to that of its own translation (positive ``F_AB``) than to that of an
unrelated image of the other domain (negative ``F_B``), which keeps the invariant images of different places apart
and fights mode collapse. The B direction swaps the roles.

Distance axis:
  * ``distance: sample`` (default, the paper's ``d(F_A, F_AB)``): the Euclidean distance between the whole feature
    maps of one sample, taken over all of C x H x W; the hinge is averaged over the batch.
  * ``distance: last_axis`` (the released MDII code): ``torch.nn.TripletMarginLoss`` applied to (N, C, H, W)
    tensors, which takes the distance over the *last* axis only (each row of width W separately) and averages the
    hinge over N x C x H rows.
Both add ``eps = 1e-6`` to the difference before the norm, as ``torch.nn.functional.pairwise_distance`` does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F

from ..config import bounded
from .base import ConstraintLoss


def triplet_hinge(anchor: torch.Tensor, positive: torch.Tensor, negative: torch.Tensor, margin: float = 1.0,
                  p: float = 2.0, distance: str = "sample", eps: float = 1e-6) -> torch.Tensor:
    """The triplet hinge of Eq. (5), averaged (see the module docstring for ``distance``)."""
    anchor, positive, negative = anchor.float(), positive.float(), negative.float()
    if distance == "sample":
        # ||a - b + eps|| over every axis but the batch, as pairwise_distance on flattened maps computes it, but
        # without flattening: that would copy a channels-last map and send its gradient back channels-first
        dims = tuple(range(1, anchor.dim()))
        d_pos = torch.linalg.vector_norm(anchor - positive + eps, ord=p, dim=dims)
        d_neg = torch.linalg.vector_norm(anchor - negative + eps, ord=p, dim=dims)
    else:
        d_pos = F.pairwise_distance(anchor, positive, p=p, eps=eps)
        d_neg = F.pairwise_distance(anchor, negative, p=p, eps=eps)
    return torch.clamp(d_pos - d_neg + margin, min=0).mean()


class TripletDivsLoss(ConstraintLoss):
    """Triplet (F_A, F_AB, F_B) and (F_B, F_BA, F_A) on the halfway feature of the invariant model."""

    needs = ("f_a", "f_ab", "f_b", "f_ba")

    @dataclass
    class Config:
        margin: float = bounded(1.0, min=0.0)
        p: float = bounded(2.0, min=1.0)
        distance: Literal["sample", "last_axis"] = "sample"

    def forward(self, ctx):
        c = self.config
        return {
            "A": triplet_hinge(ctx.f_a, ctx.f_ab, ctx.f_b, c.margin, c.p, c.distance),
            "B": triplet_hinge(ctx.f_b, ctx.f_ba, ctx.f_a, c.margin, c.p, c.distance),
        }
