"""The passthrough method: raw images, no learning. It gives the paper's *source only* and *target only* rows."""

from __future__ import annotations

import torch

from .base import MODEL_RANGE, Method


class PassthroughMethod(Method):
    """``encode(x, domain) = x``."""

    former_names = ("identity",)  # renamed: "identity" is CycleGAN's loss
    trainable = False
    output_range = MODEL_RANGE  # the prepared images themselves
    domain_count = (2, None)

    def encode(self, x: torch.Tensor, domain: str) -> torch.Tensor:
        if domain not in self.domain_names:
            self.domain_letter(domain)
        return x
