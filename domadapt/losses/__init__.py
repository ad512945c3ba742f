"""Constraint losses. Each is a plugin in the ``domadapt.losses`` group; see :mod:`domadapt.losses.base`."""

from .base import ConstraintLoss

__all__ = ["ConstraintLoss"]
