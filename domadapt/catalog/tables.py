"""The catalog's Markdown tables: one row per key of a config dataclass (type, default, bounds, description), the
section of a config with its nested dataclasses below it, and links to headings."""

from __future__ import annotations

import dataclasses
import re
import typing
from typing import Any

from .docstrings import _markdown, _own_doc, _prose, docstring_entries
from .values import _default, bounds_text, type_text

Row = tuple[str, str, str, str, str]  # key, type, default, bounds, description (each already Markdown)


def _field_docs(cls: type, owner: Any = None) -> dict[str, str]:
    """Field descriptions from the docstrings: the ``Attributes:`` of ``cls`` (and of its dataclass bases), then
    the ``Config:`` section of ``owner`` (the plugin ``cls`` configures)."""
    docs: dict[str, str] = {}
    if owner is not None:
        docs.update(docstring_entries(_own_doc(owner), "Config"))
    for base in reversed(cls.__mro__):
        if dataclasses.is_dataclass(base):
            docs.update(docstring_entries(_own_doc(base), "Attributes"))
    return docs


def _fields(cls: type) -> list[tuple[dataclasses.Field, Any]]:
    hints = typing.get_type_hints(cls)
    return [(f, hints[f.name]) for f in dataclasses.fields(cls) if f.init]


def _nested(tp: Any) -> list[type]:
    """The dataclasses a field type holds (itself, or inside a union, list or mapping)."""
    if dataclasses.is_dataclass(tp):
        return [tp]
    found: list[type] = []
    for arg in typing.get_args(tp):
        found.extend(c for c in _nested(arg) if c not in found)
    return found


def _code(text: str) -> str:
    return f"`{text}`".replace("|", "\\|") if text else ""


def field_rows(cls: type, owner: Any = None) -> list[Row]:
    """One table row per key of the config dataclass ``cls``, in declaration order."""
    docs = _field_docs(cls, owner)
    rows = []
    for f, tp in _fields(cls):
        description = f.metadata.get("doc") or docs.get(f.name, "")
        kind = _code(type_text(tp)) + (" (below)" if _nested(tp) else "")
        rows.append((_code(f.name), kind, _code(_default(f)) if _default(f) != "required" else "required",
                     bounds_text(f.metadata), _markdown(description, cell=True)))
    return rows


def _table(rows: list[Row]) -> str:
    lines = ["| key | type | default | bounds | description |", "|---|---|---|---|---|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _config_section(cls: type, path: str, level: int, owner: Any = None, intro: list[str] | None = None) -> list[str]:
    """The table of ``cls`` and, below it, one subsection per nested dataclass (fields of one dataclass share
    one), headed by the key paths that hold it."""
    blocks = list(intro or [])
    prose = _prose(_own_doc(cls))
    if prose:
        blocks.append(prose)
    blocks.append(_table(field_rows(cls, owner)))
    holders: dict[type, list[str]] = {}
    for f, tp in _fields(cls):
        for sub in _nested(tp):
            holders.setdefault(sub, []).append(f"{path}.{f.name}" if path else f.name)
    for sub, keys in holders.items():
        title = " and ".join(f"`{k}`" for k in keys)
        blocks.append(f"{'#' * level} {title}")
        blocks.extend(_config_section(sub, keys[0], level + 1))
    return blocks


def _spec_table(rows: list[tuple[str, str, str, str, str]]) -> str:
    return _table([(_code(k), _code(t), d, b, text) for k, t, d, b, text in rows])


def _slug(heading: str) -> str:
    """The anchor GitHub gives a heading."""
    text = re.sub(r"[^\w\- ]", "", heading.lower())
    return text.replace(" ", "-")


def _link(heading: str) -> str:
    return f"[{heading}](#{_slug(heading)})"
