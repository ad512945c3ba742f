"""Docstrings as the catalog reads them: an object's own docstring, its prose and Google-style sections
(``Attributes:``, ``Config:``, ...), its first paragraph, and reStructuredText markup turned into Markdown."""

from __future__ import annotations

import dataclasses
import inspect
import re
from typing import Any

_SECTION = re.compile(r"^([A-Z][A-Za-z ]*):\s*$")
_ENTRY = re.compile(r"^([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)*)\s*(?:\([^)]*\))?\s*:\s*(.*)$")


def _own_doc(obj: Any) -> str:
    """The docstring an object declares itself (not a base class's, nor the signature dataclasses makes up)."""
    doc = obj.__dict__.get("__doc__") if isinstance(obj, type) else getattr(obj, "__doc__", None)
    if not isinstance(doc, str):
        return ""
    doc = inspect.cleandoc(doc)
    if dataclasses.is_dataclass(obj) and doc.startswith(f"{obj.__name__}("):
        return ""
    return doc


def _split_doc(doc: str) -> tuple[list[str], dict[str, list[str]]]:
    """A cleaned docstring's prose lines and its Google-style sections (``Attributes:``, ``Raises:``, ...), each
    the lines of its indented body."""
    prose: list[str] = []
    sections: dict[str, list[str]] = {}
    body: list[str] | None = None
    lines = doc.splitlines()
    for i, line in enumerate(lines):
        nxt = next((n for n in lines[i + 1:] if n.strip()), "")
        match = _SECTION.match(line)
        if match and nxt[:1].isspace():
            body = sections.setdefault(match.group(1), [])
            continue
        if body is not None and (not line.strip() or line[:1].isspace()):
            body.append(line)
            continue
        body = None
        prose.append(line)
    return prose, sections


def docstring_entries(doc: str, section: str = "Attributes") -> dict[str, str]:
    """The ``name: text`` entries of one Google-style section of a docstring, continuation lines joined; an entry
    naming several fields (``low, high: ...``) gives each of them its text."""
    _, sections = _split_doc(inspect.cleandoc(doc or ""))
    body = sections.get(section, [])
    indent = min((len(line) - len(line.lstrip()) for line in body if line.strip()), default=0)
    entries: dict[str, str] = {}
    names: list[str] = []
    for line in body:
        if not line.strip():
            continue
        match = _ENTRY.match(line[indent:]) if len(line) - len(line.lstrip()) == indent else None
        if match:
            names = [n.strip() for n in match.group(1).split(",")]
            for name in names:
                entries[name] = match.group(2).strip()
        else:
            for name in names:
                entries[name] = f"{entries[name]} {line.strip()}".strip()
    return entries


def _prose(doc: str) -> str:
    """The prose of a docstring (its sections left out) as Markdown paragraphs; a ``*`` or ``-`` item keeps its
    own line."""
    lines, _ = _split_doc(doc)
    blocks: list[list[str]] = [[]]
    for line in lines:
        text = line.strip()
        if not text:
            blocks.append([])
        elif text[:2] in ("* ", "- ") or not blocks[-1]:
            blocks[-1].append(text)
        else:
            blocks[-1][-1] += " " + text
    paragraphs = ["\n".join(_markdown(item) for item in block) for block in blocks if block]
    return "\n\n".join(paragraphs)


def _summary(doc: str) -> str:
    """The first paragraph of a docstring, as Markdown."""
    first = _prose(doc).split("\n\n", 1)[0]
    return first


_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?\.?([^`]+)`")


def _markdown(text: str, cell: bool = False) -> str:
    """reStructuredText markup of a docstring as Markdown: ``code`` and roles become code spans; outside them
    ``<`` is escaped, and in a table cell ``|`` too (in code spans as well, as tables need)."""
    text = _ROLE.sub(lambda m: f"`{m.group(1).rsplit('.', 1)[-1] if '~' in m.group(0) else m.group(1)}`", text)
    text = text.replace("``", "`")
    if cell:
        text = " ".join(text.split())
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if not (part.startswith("`") and part.endswith("`") and len(part) > 1):
            part = part.replace("<", "&lt;")
        if cell:
            part = part.replace("|", "\\|")
        out.append(part)
    return "".join(out)
