"""Identity mapping loss, the official CycleGAN option (Zhu et al., Sec. 5.2; Taigman et al. 2017).

The generator into a domain, fed that domain's own image (for MDI: its own invariant image), should return it:
``|| G_IA(M(X_A)) - X_A ||_1`` (MDI) or ``|| G_BA(X_A) - X_A ||_1`` (CycleGAN). The official CycleGAN code weighs it
``lambda_identity * lambda_cycle`` (0.5 * 10 = 5); the MDI paper does not use it, the released MDII code does, at 5.
"""

from __future__ import annotations

import torch.nn.functional as F

from .base import ConstraintLoss


class IdentityLoss(ConstraintLoss):
    """L1 between each image and its own domain's generator applied to it, for A and B."""

    needs = ("x_a", "x_aa", "x_b", "x_bb")

    def forward(self, ctx):
        return {"A": F.l1_loss(ctx.x_aa, ctx.x_a), "B": F.l1_loss(ctx.x_bb, ctx.x_b)}
