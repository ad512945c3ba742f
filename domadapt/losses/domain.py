"""Domain consistency, Eq. (3) of MDI (Han et al., ICRA 2020).

``L_domain(A) = || M(G_IB(M(X_A))) - M(X_A) ||_1 = || Y_AB - Y_A ||_1``: an image and its translation into the other
domain must give the same invariant image, so the invariant image keeps only what both domains show. Averaged over
pixels (the released MDII code's ``L1Loss``).
"""

from __future__ import annotations

import torch.nn.functional as F

from .base import ConstraintLoss


class DomainLoss(ConstraintLoss):
    """L1 between the invariant image of each image and that of its translation, for A and B."""

    needs = ("y_a", "y_ab", "y_b", "y_ba")

    def forward(self, ctx):
        return {"A": F.l1_loss(ctx.y_ab, ctx.y_a), "B": F.l1_loss(ctx.y_ba, ctx.y_b)}
