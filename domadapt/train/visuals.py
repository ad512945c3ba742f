"""PNG grids of training progress, laid out like the MDI paper's Fig. 3: each row one tensor of the step
(domain A images, domain B images, then their invariant images), each column one sample."""

from __future__ import annotations

import os
from pathlib import Path

import torch


def _display(t: torch.Tensor) -> torch.Tensor:
    """Map a batch to [0, 1] for display: images in [-1, 1] linearly, anything else (invariant images, which
    are non-negative and unbounded) by each image's own min and max."""
    t = t.float()
    if t.min() >= -1.0001 and t.max() <= 1.0001 and t.min() < 0:
        return (t + 1) / 2
    lo = t.flatten(1).min(1).values.view(-1, 1, 1, 1)
    hi = t.flatten(1).max(1).values.view(-1, 1, 1, 1)
    return (t - lo) / (hi - lo).clamp_min(1e-8)


def save_grid(rows: list[torch.Tensor], path: str | Path, max_columns: int = 8) -> Path:
    """Write ``rows`` (each (N, C, H, W), C of 1 or 3) as one PNG grid, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = min(max_columns, min(r.shape[0] for r in rows))
    size = rows[0].shape[-2:]
    tiles = []
    for r in rows:
        r = _display(r[:n])
        if r.shape[1] == 1:
            r = r.expand(-1, 3, -1, -1)
        if r.shape[-2:] != size:
            r = torch.nn.functional.interpolate(r, size=size, mode="nearest")
        tiles.append(r)
    # Imported here: all of torchvision (and the torch compiler stack it pulls in) costs about 100 MB of resident
    # memory and a second of start-up, for a grid written every few hundred steps.
    from torchvision.utils import save_image

    tmp = path.with_name(f".{path.stem}.tmp.png")
    save_image(torch.cat(tiles), tmp, nrow=n, padding=2, pad_value=1.0)
    os.replace(tmp, path)
    return path
