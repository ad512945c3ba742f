"""The *Plugin hooks* section: per recipe group, what its base class declares (class attributes and methods, with
their defaults), which is what the engine reads and calls on a plugin."""

from __future__ import annotations

import inspect
import re

from .docstrings import _markdown, _summary, docstring_entries
from .values import value_text


def _hook_sections() -> list[str]:
    """One table per base class of a recipe group: the class attributes and methods it declares (with their
    defaults), which are the hooks the engine reads and calls."""
    blocks = ["## Plugin hooks",
              "What the engine reads and calls on a plugin, as each group's base class (in `domadapt.plugin`) "
              "declares it: a plugin subclasses the base class (a recipe naming a class that does not is refused) "
              "and overrides what it needs; everything else keeps the default shown. Attributes first, then "
              "methods, in the order the class declares them."]
    from ..recipe.resolve import base_classes

    for kind, base in base_classes().items():
        rows = []
        hints = base.__dict__.get("__annotations__", {})
        docs = docstring_entries(base.__doc__ or "", "Class attributes")
        for name, hint in hints.items():
            if "ClassVar" in str(hint) and not name.startswith("_"):
                value = getattr(base, name)
                shown = value.__name__ if isinstance(value, type) else value_text(value)
                rows.append((f"`{name}`", f"`{shown}`", _markdown(docs.get(name, ""), cell=True)))
        for name, raw in base.__dict__.items():
            if name.startswith("_") and name != "__call__":
                continue
            func = raw.__func__ if isinstance(raw, (classmethod, staticmethod)) else raw
            if not inspect.isfunction(func):
                continue
            sig = str(inspect.signature(func)).replace("'", "")
            sig = re.sub(r"\((cls|self)(, )?", "(", sig, count=1)
            kind_word = "classmethod " if isinstance(raw, classmethod) else ""
            declared = _markdown(f"{kind_word}`{name}{sig}`", cell=True)
            rows.append((f"`{name}`", declared, _markdown(_summary(func.__doc__ or ""), cell=True)))
        lines = [f"### `{base.__name__}` (`domadapt.{kind}`)", "", "| hook | declared as | what it is for |",
                 "|---|---|---|"]
        lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
        blocks.append("\n".join(lines))
    return blocks
