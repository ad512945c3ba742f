"""Types, values and bounds of config fields as the catalog's table cells show them: a field's type by a readable
name, a default in YAML's flow style, the range of a :func:`~domadapt.config.bounded` field."""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from typing import Any, Literal, Union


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
