"""The library's version, in a module of its own so that any layer can read it without importing the package's
lazy entry points (``domadapt/__init__.py`` pulls in the recipe and, when asked, the training API)."""

__version__ = "0.1.0"
