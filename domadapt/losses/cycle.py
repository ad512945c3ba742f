"""Cyclic consistency, Eq. (2) of MDI (Han et al., ICRA 2020) and of CycleGAN (Zhu et al., ICCV 2017).

``L_cycle(A) = || G_IA(M(G_IB(M(X_A)))) - X_A ||_1``: an image translated to the other domain and back must come back
unchanged. For plain CycleGAN the same tensors are ``G_BA(G_AB(X_A))``. The L1 norm is averaged over pixels, as in
the official code; CycleGAN's weight is 10 (``lambda_A = lambda_B = 10``).
"""

from __future__ import annotations

import torch.nn.functional as F

from .base import ConstraintLoss


class CycleLoss(ConstraintLoss):
    """L1 between each image and its round trip through the other domain, for A and B."""

    needs = ("x_a", "x_aba", "x_b", "x_bab")

    def forward(self, ctx):
        return {"A": F.l1_loss(ctx.x_aba, ctx.x_a), "B": F.l1_loss(ctx.x_bab, ctx.x_b)}
