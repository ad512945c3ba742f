"""The catalog of recipes and plugins: every section and key of a recipe, and every plugin's options, as Markdown.

:func:`render_catalog` reads the recipe schema (:mod:`domadapt.recipe`) and each registered plugin's ``Config``
dataclass and writes one table per section: key, type, default, bounds (from :func:`~domadapt.config.bounded`)
and description (a field's ``doc=``, else its entry in the dataclass docstring's ``Attributes:`` section, else,
for a plugin's ``Config``, its entry in the plugin docstring's ``Config:`` section). Its section *Context
tensors* lists the tensors each method's training-step context produces (:meth:`Method.produces`), each described
by its ``cached_property``'s docstring (or, for a dataclass field, its ``Attributes:`` entry), and the tensors each
loss ``needs`` with the methods that produce them. *Plugin hooks*, the last, lists the
hooks each group's base class declares. ``docs/catalog.md`` is its output, checked in;
``tests/test_catalog.py`` fails when it is stale.

The output depends on nothing but the code: fields keep their declared order, plugins and groups are sorted or
in a fixed order, and only the plugins of this repository's distributions (:data:`DISTRIBUTIONS`) are listed, so
a third-party plugin installed beside them changes nothing. :func:`render_distribution_catalog` gives the same
tables for the plugins of one installed distribution (``domadapt recipes catalog --distribution NAME``), so a
plugin package documents its options the way the core does.

Its modules: :mod:`~domadapt.catalog.values` (types, defaults and bounds as cells),
:mod:`~domadapt.catalog.docstrings` (docstring sections and Markdown), :mod:`~domadapt.catalog.tables` (the
options tables), :mod:`~domadapt.catalog.recipe_sections` (the recipe's sections),
:mod:`~domadapt.catalog.plugins` (which plugins are listed, and their sections), :mod:`~domadapt.catalog.context`
(*Context tensors*), :mod:`~domadapt.catalog.hooks` (*Plugin hooks*), :mod:`~domadapt.catalog.document` (the
whole ``docs/catalog.md``) and :mod:`~domadapt.catalog.distribution` (one distribution's plugins).
"""

from .context import CONTEXT_TENSORS, tensor_docs
from .distribution import render_distribution_catalog, write_distribution_catalog
from .docstrings import docstring_entries
from .document import COMMAND, render_catalog, write_catalog
from .plugins import DISTRIBUTIONS
from .tables import field_rows
from .values import bounds_text, type_text, value_text

__all__ = ["DISTRIBUTIONS", "COMMAND", "render_catalog", "write_catalog", "type_text", "value_text",
           "bounds_text", "docstring_entries", "field_rows", "tensor_docs", "CONTEXT_TENSORS",
           "render_distribution_catalog", "write_distribution_catalog"]
