"""Data sources (plugins in ``domadapt.datasets``) and the unaligned, augmented sampling of two domains."""

from .base import DataSource, TensorImages

__all__ = ["DataSource", "TensorImages"]
