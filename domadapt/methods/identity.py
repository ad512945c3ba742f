"""The identity method: raw images, no learning. It gives the paper's *source only* and *target only* rows."""

from __future__ import annotations

import torch

from .base import Method, check_domain


class IdentityMethod(Method):
    """``encode(x, domain) = x``."""

    trainable = False

    def encode(self, x: torch.Tensor, domain: str) -> torch.Tensor:
        check_domain(domain)
        return x
