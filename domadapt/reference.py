"""The recipe reference: every section and key of a recipe, and every plugin's options, as Markdown.

:func:`render_reference` reads the recipe schema (:mod:`domadapt.recipe`) and each registered plugin's ``Config``
dataclass and writes one table per section: key, type, default, bounds (from :func:`~domadapt.config.bounded`)
and description (a field's ``doc=``, else its entry in the dataclass docstring's ``Attributes:`` section, else,
for a plugin's ``Config``, its entry in the plugin docstring's ``Config:`` section). Its last section, *Context
tensors*, lists the tensors each method's training-step context produces (:meth:`Method.produces`), each described
by its ``cached_property``'s docstring (or, for a dataclass field, its ``Attributes:`` entry), and the tensors each
loss ``needs`` with the methods that produce them. ``docs/reference.md`` is its output, checked in;
``tests/test_reference.py`` fails when it is stale.

The output depends on nothing but the code: fields keep their declared order, plugins and groups are sorted or
in a fixed order, and only the plugins of this repository's distributions (:data:`DISTRIBUTIONS`) are listed, so
a third-party plugin installed beside them changes nothing.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
import re
import types
import typing
from pathlib import Path
from typing import Any, Literal, Union

from . import registry
from .errors import PluginError
from .losses.base import ConstraintLoss

__all__ = ["DISTRIBUTIONS", "COMMAND", "render_reference", "write_reference", "type_text", "value_text",
           "bounds_text", "docstring_entries", "field_rows", "tensor_docs", "CONTEXT_TENSORS"]

# The distributions of this repository; a plugin of any other distribution is left out of the reference.
DISTRIBUTIONS = ("domadapt", "domadapt-digits", "domadapt-disentangle", "domadapt-place", "domadapt-segmentation")
COMMAND = "domadapt recipes reference --out docs/reference.md"
CONTEXT_TENSORS = "Context tensors"  # the title of the section on methods' tensors and losses' needs

# Plugin groups in the order the reference shows them, each with its title and where a recipe names its plugins.
_GROUPS = (
    ("methods", "Method plugins", "named by `method.name`"),
    ("losses", "Loss plugins", "named by the keys of `losses` (or their `use`)"),
    ("datasets", "Dataset plugins (data sources)",
     "named by `name` in `data.source`, `data.target` and `data.domains`"),
    ("tasks", "Task plugins", "named by `task.name`"),
    ("transforms", "Transform plugins", "named by `name` in the items of `data.augment`"),
)


def _groups() -> list[tuple[str, str, str]]:
    """The core's groups, then those this repository's distributions declare (``domadapt.groups``), by kind."""
    out = list(_GROUPS)
    for kind in sorted(set(registry.groups()) - {k for k, _, _ in _GROUPS}):
        info, distribution = registry.group_info(kind)
        if info is not None and distribution in DISTRIBUTIONS:
            out.append((kind, info.title, info.named_by))
    return out

Row = tuple[str, str, str, str, str]  # key, type, default, bounds, description (each already Markdown)


# --- types, values and bounds ---------------------------------------------------------------------------------

def _quote(text: str) -> str:
    """A string as YAML writes it in single quotes."""
    return "'" + text.replace("'", "''") + "'"


def type_text(tp: Any) -> str:
    """A readable name of a config field's type: ``int``, ``list[int]``, ``'fp32' | 'bf16'``, ``int | null``;
    a nested dataclass is a ``mapping``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return "any"
    if tp is type(None):
        return "null"
    if origin is Literal:
        return " | ".join(value_text(a) for a in args)
    if origin in (Union, types.UnionType):
        return " | ".join(type_text(a) for a in args)
    if dataclasses.is_dataclass(tp):
        return "mapping"
    if origin in (list, tuple, set, frozenset, dict):
        name = origin.__name__
        if not args:
            return name
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return f"tuple[{type_text(args[0])}, ...]"
        return f"{name}[{', '.join(type_text(a) for a in args)}]"
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _number(x: int | float) -> str:
    return repr(x) if isinstance(x, float) else str(int(x))


def value_text(value: Any) -> str:
    """A default value in YAML's flow style: ``null``, ``true``, ``'fp32'``, ``[1, 2]``, ``{name: mdi}``; a
    dataclass instance shows the keys that differ from that dataclass's defaults (``{}`` when none do)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return _number(value)
    if isinstance(value, str):
        return _quote(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return value_text(_changed(value))
    if isinstance(value, dict):
        items = (f"{_key(k)}: {value_text(v)}" for k, v in value.items())
        return "{" + ", ".join(items) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    if isinstance(value, (set, frozenset)):
        return "[" + ", ".join(sorted(value_text(v) for v in value)) + "]"
    return _quote(str(value))


def _key(key: Any) -> str:
    """A mapping key as YAML's flow style writes it: plain when it is a simple name."""
    return key if isinstance(key, str) and _PLAIN.fullmatch(key) else value_text(key)


_PLAIN = re.compile(r"[A-Za-z_][\w.-]*")


def _changed(obj: Any) -> dict[str, Any]:
    """The init fields of a dataclass instance whose values differ from its class's defaults (all of them when the
    class has required fields)."""
    fields = [f for f in dataclasses.fields(obj) if f.init]
    try:
        base = type(obj)()
    except TypeError:
        return {f.name: getattr(obj, f.name) for f in fields}
    return {f.name: getattr(obj, f.name) for f in fields if getattr(obj, f.name) != getattr(base, f.name)}


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        return value_text(f.default)
    if f.default_factory is not dataclasses.MISSING:
        return value_text(f.default_factory())
    return "required"


def bounds_text(meta: typing.Mapping[str, Any]) -> str:
    """The range of a :func:`~domadapt.config.bounded` field: ``x ≥ 1``, ``x > 0.0``, ``0.0 ≤ x ≤ 1.0``; empty
    without bounds."""
    lo, hi = meta.get("min"), meta.get("max")
    low = "<" if meta.get("min_exclusive") else "≤"
    if lo is not None and hi is not None:
        return f"{_number(lo)} {low} x ≤ {_number(hi)}"
    if lo is not None:
        return f"x {'>' if meta.get('min_exclusive') else '≥'} {_number(lo)}"
    if hi is not None:
        return f"x ≤ {_number(hi)}"
    return ""


# --- docstrings -----------------------------------------------------------------------------------------------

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


# --- tables ---------------------------------------------------------------------------------------------------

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


# --- the reference --------------------------------------------------------------------------------------------

def _recipe_sections() -> list[str]:
    from . import recipe
    from .recipe.schema import DataConfig, LossSpec, TrainConfig, _RecipeFile

    groups = {kind: title for kind, title, _ in _groups()}
    top = {f.name: f for f in dataclasses.fields(_RecipeFile)}
    method_default = (_RecipeFile().method or {}).get("name")
    sections = {"data": "`data`", "method": "`method`", "losses": "`losses`", "train": "`train`",
                "task": "`task`"}
    kinds = {"data": "mapping", "method": "mapping", "losses": "mapping", "train": "mapping",
             "task": "mapping | null"}
    rows = []
    for f, tp in _fields(_RecipeFile):
        if f.name in sections:
            kind = f"{_code(kinds[f.name])} ({_link(sections[f.name])})"
        else:
            kind = _code(type_text(tp))
        rows.append((_code(f.name), kind, _code(_default(f)) if _default(f) != "required" else "required",
                     bounds_text(f.metadata), _markdown(f.metadata.get("doc", ""), cell=True)))
    blocks = ["## Top level", _prose(recipe.__doc__ or "").split("\n\n", 1)[0], _table(rows)]

    blocks += ["## `data`"]
    blocks += _config_section(DataConfig, "data", 3)
    blocks += ["### Data sources: `data.source`, `data.target`, `data.domains`",
               "Each data source is a mapping: `name` picks a dataset of "
               f"{_link(groups['datasets'])}; every other key is an option of that dataset (its table there).",
               _spec_table([("name", "str", "required", "", "a registered dataset")])]
    blocks += ["### Augmentations: the items of `data.augment`",
               f"Each item is a mapping: `name` picks a transform of {_link(groups['transforms'])}; every other key "
               "is an option of that transform.",
               _spec_table([("name", "str", "required", "", "a registered transform")])]

    blocks += ["## `method`",
               f"A mapping: `name` picks a method of {_link(groups['methods'])}; every other key is an option of "
               "that method (its table there).",
               _spec_table([("name", "str", _code(value_text(method_default)) if method_default else "required",
                             "", "a registered method")])]

    weight = next(f for f in dataclasses.fields(LossSpec) if f.name == "weight")
    blocks += ["## `losses`",
               "A mapping of loss names to their options (an empty entry, `cycle:`, takes every default). A key "
               f"picks a loss of {_link(groups['losses'])} unless `use` names one, so one loss can appear under "
               "several keys; every other key is an option of that loss (its table there).",
               _spec_table([("use", "str", "the entry's key", "", "the registered loss"),
                            ("weight", "float", _code(value_text(weight.default)), "x ≥ 0.0",
                             "the loss's weight in the objective")])]

    blocks += ["## `train`"]
    blocks += _config_section(TrainConfig, "train", 3)

    task_default = top["task"].default
    blocks += ["## `task`",
               f"`null` (no task) or a mapping: `name` picks a task of {_link(groups['tasks'])}; every other key is "
               "an option of that task (its table there).",
               _spec_table([("name", "str", "required", "", "a registered task")])]
    if task_default is not None:  # the schema's default task, should it have one
        blocks.append(f"Default: {_code(value_text(task_default))}.")
    return blocks


def _load(kind: str, record: registry.PluginRecord, conflicts: dict[str, Any]) -> Any:
    """The plugin object of ``record``; a name another distribution claims too is imported from its target."""
    if record.name not in conflicts:
        return registry.load(kind, record.name)
    module, _, attr = record.value.partition(":")
    obj = importlib.import_module(module)
    for part in attr.split(".") if attr else []:
        obj = getattr(obj, part)
    return obj


def _plugins(kind: str) -> list[tuple[registry.PluginRecord, Any]]:
    """The plugins of ``kind`` that this repository's distributions declare, sorted by name, each with its object."""
    report = registry.scan(kind)
    records = sorted((r for r in report.records if r.distribution in DISTRIBUTIONS),
                     key=lambda r: (r.name, r.distribution))
    return [(record, _load(kind, record, report.conflicts)) for record in records]


def _plugin_sections() -> list[str]:
    blocks: list[str] = []
    for kind, title, named_by in _groups():
        plugins = _plugins(kind)
        blocks += [f"## {title}", f"Entry-point group `{registry.scan(kind).group}`; {named_by}."]
        if not plugins:
            blocks.append("None registered.")
        for record, obj in plugins:
            blocks.append(f"### `{record.name}`")
            intro = [f"Distribution: `{record.distribution}`."]
            summary = _summary(_own_doc(obj))
            if not summary and isinstance(getattr(obj, "description", None), str):
                summary = _markdown(obj.description)
            if summary:
                intro.append(summary)
            config = getattr(obj, "Config", None)
            if config is None or not dataclasses.is_dataclass(config):
                blocks += intro + ["No options."]
            else:
                blocks += _config_section(config, "", 4, owner=obj, intro=intro)
    return blocks


def tensor_docs(context: type) -> dict[str, str]:
    """The one-line description of each tensor of a method's context class: the first paragraph of its
    ``cached_property``'s docstring, or for a dataclass field (``x_a``, ``x_b``) its entry in the ``Attributes:``
    section of the docstring of the class that declares it; ``""`` where there is none."""
    docs: dict[str, str] = {}
    for klass in reversed(context.__mro__):
        if dataclasses.is_dataclass(klass):
            docs.update(docstring_entries(_own_doc(klass), "Attributes"))
        for name, value in vars(klass).items():
            if isinstance(value, functools.cached_property) and value.__doc__:
                docs[name] = " ".join(inspect.cleandoc(value.__doc__).split("\n\n", 1)[0].split())
    return {name: docs.get(name, "") for name in context.tensor_names()}


def _function(method: Any) -> Any:
    """The function under a bound (class) method."""
    return getattr(method, "__func__", method)


def _default_needs(loss: Any) -> tuple[str, ...]:
    """The tensors a loss class needs with its default options (``needs_for(Config())``, else ``needs``)."""
    needs_for, config = getattr(loss, "needs_for", None), getattr(loss, "Config", None)
    if needs_for is not None:
        try:
            return tuple(needs_for(config() if config is not None else None))
        except TypeError:  # a Config with required fields: no default options to ask about
            pass
    return tuple(getattr(loss, "needs", ()))


def _codes(names: list[str] | tuple[str, ...]) -> str:
    return ", ".join(_code(n) for n in names) if names else "none"


def _context_sections() -> list[str]:
    methods = [(record.name, obj) for record, obj in _plugins("methods")]
    losses = [(record.name, obj) for record, obj in _plugins("losses")]
    produced = {name: set(obj.produces()) for name, obj in methods}
    needs = {name: _default_needs(obj) for name, obj in losses}
    blocks = [f"## {CONTEXT_TENSORS}",
              "A method describes one training step as a *context*: a dataclass of named tensors, each computed the "
              "first time a loss reads it, so a forward pass no loss needs never runs. `Method.produces()` lists "
              "the names; a loss declares the names it `needs`, and a recipe that pairs a loss with a method that "
              "does not produce them is refused when it is loaded, before any training. Each tensor is a batch: "
              "`a` stands for the step's first domain and `b` for its second (domains A and B of a two-domain "
              "recipe; for a method of more domains, the two drawn for the step), and `x_a`, `x_b` are its input "
              "images in [-1, 1]. The descriptions are the docstrings of the contexts' properties; *read by* "
              "lists the losses that read a tensor among those the method can feed (it produces all they need)."]
    for name, obj in methods:
        context, trainable = obj.Context, getattr(obj, "trainable", True)
        intro = f"`{context.__module__}.{context.__qualname__}`."
        if not trainable:
            intro += f" `{name}` trains nothing, so a recipe with it lists no losses."
        rows = ["| tensor | what it is | read by |", "|---|---|---|"]
        for tensor, text in tensor_docs(context).items():
            # the losses this method can train (it produces all they need) that read this tensor
            readers = [loss for loss, wanted in needs.items()
                       if trainable and tensor in wanted and set(wanted) <= produced[name]]
            text = text[:1].upper() + text[1:]
            rows.append(f"| {_code(tensor)} | {_markdown(text, cell=True)} | {_codes(readers)} |")
        blocks += [f"### Tensors of `{name}`", intro, "\n".join(rows)]
    rows = ["| loss | needs | produced by |", "|---|---|---|"]
    for name, obj in losses:
        wanted = needs[name]
        providers = [method for method, obj_m in methods
                     if getattr(obj_m, "trainable", True) and set(wanted) <= produced[method]]
        more = _function(getattr(obj, "needs_for", None)) not in (None, _function(ConstraintLoss.needs_for))
        text = _codes(wanted) + (f"; some options add more (its options in {_link('Loss plugins')})" if more else "")
        rows.append(f"| {_code(name)} | {text} | {_codes(providers)} |")
    blocks += ["### What each loss needs",
               "The tensors each loss reads with its default options, and the methods whose contexts produce all "
               "of them (the methods it can train).", "\n".join(rows)]
    return blocks


def _hook_sections() -> list[str]:
    """One table per base class of a recipe group: the class attributes and methods it declares (with their
    defaults), which are the hooks the engine reads and calls."""
    blocks = ["## Plugin hooks",
              "What the engine reads and calls on a plugin, as each group's base class (in `domadapt.plugin`) "
              "declares it: a plugin subclasses the base class (a recipe naming a class that does not is refused) "
              "and overrides what it needs; everything else keeps the default shown. Attributes first, then "
              "methods, in the order the class declares them."]
    from .recipe.resolve import base_classes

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


def render_reference() -> str:
    """The recipe reference as Markdown (what ``docs/reference.md`` holds).

    Raises:
        PluginError: when entry points are not scanned (``DOMADAPT_NO_PLUGIN_AUTOLOAD`` is set), or a plugin of
            this repository fails to import.
    """
    if not registry.autoload_enabled():
        raise PluginError(f"the reference lists the plugins found through entry points; unset "
                          f"{registry.AUTOLOAD_ENV} to write it")
    recipe_blocks = _recipe_sections()
    plugin_blocks = _plugin_sections() + _context_sections() + _hook_sections()
    headings = [b[3:] for b in recipe_blocks + plugin_blocks if b.startswith("## ")]
    header = (f"<!-- Generated by `{COMMAND}` from the recipe schema and the plugins' Config dataclasses; do not "
              f"edit by hand. Only plugins of the distributions {', '.join(DISTRIBUTIONS)} are listed; a plugin of "
              f"any other distribution is skipped. -->")
    blocks = [
        header,
        "# Recipe schema reference",
        f"*Generated by `{COMMAND}`; do not edit by hand (`tests/test_reference.py` fails when it is stale). "
        f"It lists the plugins of this repository's distributions ({', '.join(f'`{d}`' for d in DISTRIBUTIONS)}); "
        f"plugins of other installed distributions are skipped.*",
        "Every table gives a section's keys in the order the schema declares them: the key, its type (`null`: "
        "the key may be null; `'a' | 'b'`: one of these values), its default (`required`: no default), its "
        "bounds and its description. See [recipes.md](recipes.md) for how a recipe fits together.",
        "\n".join(f"- {_link(h)}" for h in headings),
        *recipe_blocks,
        *plugin_blocks,
    ]
    return "\n\n".join(b for b in blocks if b) + "\n"


def write_reference(path: str | Path) -> Path:
    """Write :func:`render_reference` to ``path`` (UTF-8, ``\\n`` line ends); returns the path."""
    path = Path(path)
    path.write_text(render_reference(), encoding="utf-8", newline="\n")
    return path
