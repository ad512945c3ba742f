"""Datasets (plugins in ``domadapt.datasets``) and the unaligned, augmented sampling of two domains."""

from .base import DomainDataset, TensorImages

__all__ = ["DomainDataset", "TensorImages"]
