"""What the disentanglement task measures: FDN's two codes of every domain's items, and the targets they are
measured against.

An item's target is a dict of Gaussian latents ``{"place", "appearance"}`` (the ``linear_gaussian`` source) or of
labels ``{"digit", "color"}`` (the ``colored_mnist`` source); :func:`target_kind` tells which. :class:`Codes` holds
the flattened codes of one split of every domain, pooled, with their targets.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from domadapt.plugin import DataError

__all__ = ["Codes", "target_kind", "GAUSSIAN_KEYS", "COLORED_KEYS", "CODES", "ROW_TITLES"]

GAUSSIAN_KEYS = ("place", "appearance")
COLORED_KEYS = ("digit", "color")
ROW_TITLES = {"place_code": "Place code", "appearance_code": "Appearance code"}
CODES = ("place", "appearance")


def _target(dataset: Any, i: int) -> Any:
    reader = getattr(dataset, "target", None)
    return reader(i) if callable(reader) else dataset[i][1]


def _first_target(dataset: Any) -> Any:
    return _target(dataset, 0)


def target_kind(target: Any) -> str | None:
    """``"gaussian"`` for a dict holding ``place`` and ``appearance`` latents, ``"colored"`` for one holding
    ``digit`` and ``color``, else ``None``."""
    if isinstance(target, dict):
        if all(k in target for k in GAUSSIAN_KEYS):
            return "gaussian"
        if all(k in target for k in COLORED_KEYS):
            return "colored"
    return None


def _describe(target: Any) -> str:
    if isinstance(target, dict):
        return "a dict with keys " + ", ".join(repr(k) for k in target)
    return f"{type(target).__name__} targets ({target!r})"


def _need(domain: str, source: Any, target: Any) -> DataError:
    name = getattr(source, "short_name", None) or type(source).__name__
    return DataError(f"the disentanglement task needs item targets holding the latents 'place' and 'appearance' "
                     f"(the linear_gaussian source) or the labels 'digit' and 'color' (the colored_mnist source); "
                     f"domain {domain!r} ({name}) gives {_describe(target)}")


@dataclass
class Codes:
    """Flattened codes (float64) of one split of every domain, pooled in domain order, with their targets."""

    place: np.ndarray
    appearance: np.ndarray
    targets: dict[str, np.ndarray]
    domain: np.ndarray          # index of the domain (in env.domains order) of every row
    reconstruction_mse: float   # mean squared error of decode(place, appearance) against the input, [-1, 1] units
