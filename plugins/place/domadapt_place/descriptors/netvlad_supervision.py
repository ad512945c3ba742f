"""The weak supervision ``netvlad`` trains from (Arandjelović et al., CVPR 2016, Sec. 4).

Positions alone say which reference images are potential positives (near) and definite negatives (far) of each
query (:func:`place_masks`); :func:`triplet_loss` is the ranking loss of Eq. 7 on the mined tuples.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from domadapt.plugin import DataError

__all__ = ["triplet_loss", "place_masks"]


def triplet_loss(q: torch.Tensor, p: torch.Tensor, n: torch.Tensor, margin: float = 0.1) -> torch.Tensor:
    """The weakly supervised ranking loss (Eq. 7), averaged over queries.

    Args:
        q: (B, E) query descriptors.
        p: (B, E) the best positive of each query.
        n: (B, M, E) the negatives of each query.
        margin: m (0.1 in the paper, on squared distances of unit vectors).

    Returns:
        mean over queries of Σ_j max(0, m + ‖q − p‖² − ‖q − n_j‖²).
    """
    dp = (q - p).square().sum(-1)
    dn = (q[:, None] - n).square().sum(-1)
    return F.relu(margin + dp[:, None] - dn).sum(1).mean()


def place_masks(positions: np.ndarray, pos_threshold: float, neg_threshold: float
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The weak supervision of Sec. 4 from positions: potential positives, definite negatives, usable queries.

    Args:
        positions: (N, 2) metres.
        pos_threshold: images within this distance of a query (itself excluded) are its potential positives.
        neg_threshold: images farther than this are its negatives.

    Returns:
        (N, N) bool potential positives, (N, N) bool negatives, and the indices of the queries having both.

    Raises:
        DataError: fewer than 2 images with a potential positive, or no query with a negative.
    """
    n = positions.shape[0]
    pos = torch.from_numpy(np.asarray(positions, dtype=np.float64))
    dist = torch.cdist(pos, pos)
    positives = (dist <= pos_threshold) & ~torch.eye(n, dtype=torch.bool)
    negatives = dist > neg_threshold
    with_positive = int(positives.any(1).sum())
    if with_positive < 2:
        raise DataError(f"netvlad: only {with_positive} reference image(s) have another within pos_threshold = "
                        f"{pos_threshold} m; training needs at least 2. Raise descriptor.pos_threshold or use a "
                        "denser reference pass")
    anchors = torch.nonzero(positives.any(1) & negatives.any(1)).flatten()
    if anchors.numel() == 0:
        raise DataError(f"netvlad: no reference image has a negative farther than neg_threshold = {neg_threshold}"
                        f" m (the route spans {float(dist.max()):.1f} m); lower descriptor.neg_threshold or use a "
                        "longer reference pass")
    return positives, negatives, anchors
