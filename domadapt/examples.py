"""Plain data of tiny recipes, for the examples that plugins give the conformance kit (``conformance_example``)
and for tests. ``synthetic_shapes`` is the kit's own dataset (:mod:`domadapt.testing`)."""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["tiny_recipe_data"]

_TINY = {
    "name": "tiny",
    "seed": 0,
    "data": {
        "source": {"name": "synthetic_shapes", "domain": "A", "size": 16, "count": 12},
        "target": {"name": "synthetic_shapes", "domain": "B", "size": 16, "count": 12},
        "image_size": 16, "load_size": 18, "flip": True, "channels": 1,
    },
    "method": {"name": "mdi", "ngf": 4, "nef": 4, "ndf": 4, "n_blocks": 1, "invariant_blocks": 2, "n_layers_d": 2},
    "losses": {"adversarial": {"weight": 1.0}, "cycle": {"weight": 10.0}, "domain": {"weight": 1.0},
               "ssim_disc": {"weight": 0.1}, "triplet_divs": {"weight": 0.1}},
    "train": {"epochs": 2, "decay_epochs": 1, "batch_size": 2, "device": "cpu", "checkpoint_every": 2,
              "sample_every": 3, "log_every": 1, "report": False},
}


def tiny_recipe_data(**sections: Any) -> dict[str, Any]:
    """Plain data of a tiny MDI recipe on ``synthetic_shapes`` (tiny nets, 16x16 images, 2 epochs of 6 steps);
    keyword arguments replace whole top-level sections."""
    data = copy.deepcopy(_TINY)
    data.update(copy.deepcopy(sections))
    return data
