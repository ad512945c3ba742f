"""The former name of :mod:`domadapt.catalog` (renamed: "reference" is the place task's map); importing it warns
once and gives the catalog's functions under their old names too."""

from . import catalog as _catalog
from .catalog import render_catalog, render_distribution_catalog, write_catalog, write_distribution_catalog
from .errors import deprecated

deprecated("domadapt.reference is now domadapt.catalog (render_reference: render_catalog, and so on)", stacklevel=2)

render_reference, write_reference = render_catalog, write_catalog
render_distribution_reference, write_distribution_reference = render_distribution_catalog, write_distribution_catalog

__all__ = [*_catalog.__all__, "render_reference", "write_reference", "render_distribution_reference",
           "write_distribution_reference"]


def __getattr__(name: str):
    return getattr(_catalog, name)
