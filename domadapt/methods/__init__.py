"""Invariance learners. Each is a plugin in the ``domadapt.methods`` group; see :mod:`domadapt.methods.base`."""

from .base import Context, Method

__all__ = ["Context", "Method"]
