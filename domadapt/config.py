"""Typed configuration objects built from plain YAML data.

Every configurable piece of domadapt (the recipe itself, and each plugin's own ``Config``) is a dataclass. This
module turns the plain dicts that ``yaml.safe_load`` gives into those dataclasses, rejecting unknown keys, wrong
types and out-of-range values with the dotted key path of the offending value.

Bounds are declared on a field with :func:`bounded`::

    @dataclass
    class Config:
        weight: float = bounded(1.0, min=0.0)
        mode: Literal["lsgan", "vanilla"] = "lsgan"
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from typing import Any, Literal, Union

from .errors import RecipeError

__all__ = ["bounded", "build", "convert", "to_dict", "show", "join_key", "check_plain_data", "MAX_DEPTH",
           "MAX_VALUES"]

# Plain recipe data is small: a recipe nested deeper than this, or holding more values than this once YAML aliases
# are expanded, is refused before anything walks it (an alias bomb, a runaway generator, a self-referring alias).
MAX_DEPTH = 64
MAX_VALUES = 100_000
_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1


class _Shown(reprlib.Repr):
    """``repr`` cut to a readable size: short strings and containers, no huge integers, no deep nesting."""

    def __init__(self):
        super().__init__()
        self.maxlevel, self.maxdict, self.maxlist, self.maxtuple = 3, 6, 8, 8
        self.maxset = self.maxfrozenset = self.maxdeque = 8
        self.maxstring, self.maxother, self.maxlong = 80, 80, 40

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 128:  # repr() of an int of over 4,300 digits raises; a long one is unreadable anyway
            return f"{'-' if x < 0 else ''}<an integer of about {int(x.bit_length() * math.log10(2)) + 1} digits>"
        return super().repr_int(x, level)

    def repr1(self, x: Any, level: int) -> str:
        text = super().repr1(x, level)
        # One line whatever the object's own repr does (a repr is cut by length, not by lines).
        return text if text.isprintable() else repr(text)[1:-1]


_shown = _Shown()


def show(value: Any) -> str:
    """``repr(value)`` for an error message: one line of bounded length, whatever plain data ``value`` is."""
    try:
        return _shown.repr(value)
    except Exception:  # a broken __repr__ of a foreign object
        return f"<{type(value).__name__}>"


def join_key(prefix: str, key: Any) -> str:
    """The dotted key path of ``key`` inside the key path ``prefix``; a key that is not a short printable string is
    shown as its repr, so a key path is always one readable line."""
    name = key if isinstance(key, str) else str(key) if isinstance(key, (int, float, type(None))) else None
    if name is None or not name or len(name) > 80 or not name.isprintable() or name != name.strip():
        name = show(key)
    return f"{prefix}.{name}" if prefix else name


def check_plain_data(data: Any, key_path: str = "", origin: str | None = None) -> None:
    """Refuse plain data nested deeper than :data:`MAX_DEPTH` or holding more than :data:`MAX_VALUES` values with
    every shared (aliased) value counted each time it appears; walks at most that many values.

    Raises:
        RecipeError: naming the key path where the limit was passed.
    """
    stack = [(data, key_path, 0)]
    count = 0
    while stack:
        value, where, depth = stack.pop()
        count += 1
        if count > MAX_VALUES:
            raise RecipeError(f"more than {MAX_VALUES} values once YAML aliases are expanded; a recipe is much "
                              f"smaller (an alias that refers to itself, or an alias bomb?)", where, origin)
        if isinstance(value, dict):
            items = list(value.items())
        elif isinstance(value, (list, tuple, set, frozenset)):
            items = [(f"[{i}]", v) for i, v in enumerate(value)]
        else:
            continue
        if depth >= MAX_DEPTH:
            raise RecipeError(f"nested more than {MAX_DEPTH} levels deep (or an alias that refers to itself)",
                              where, origin)
        for key, child in items:
            if isinstance(value, dict):
                sub = join_key(where, key)
            else:
                sub = f"{where}{key}"
            stack.append((child, sub, depth + 1))


def bounded(default: Any = dataclasses.MISSING, *, min: float | None = None, max: float | None = None,
            min_exclusive: bool = False, default_factory: Any = dataclasses.MISSING, doc: str = "") -> Any:
    """A dataclass field whose numeric value must lie within ``[min, max]`` (or ``(min, max]``)."""
    meta = {"min": min, "max": max, "min_exclusive": min_exclusive, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_name(tp: Any) -> str:
    form = typing.get_origin(tp)
    if form is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if form in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    if form is list:
        return f"a list of {_type_name(typing.get_args(tp)[0])}" if typing.get_args(tp) else "a list"
    if form is dict:
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, key_path: str, origin: str | None) -> Any:
    form = typing.get_origin(tp)
    if tp is Any:
        return value
    if form in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, key_path, origin)
            except RecipeError:
                pass
        raise RecipeError(f"expected {_type_name(tp)}, got {show(value)}", key_path, origin)
    if form is Literal:
        allowed = typing.get_args(tp)
        # Compared with their types: `true` is not the 1 of Literal[1, 2], nor 1.0 the 1.
        if not any(type(value) is type(a) and value == a for a in allowed):
            raise RecipeError(f"{show(value)} is not accepted; expected one of "
                              + ", ".join(repr(a) for a in allowed), key_path, origin)
        return value
    if dataclasses.is_dataclass(tp):
        return build(tp, value, key_path, origin)
    if form is list:
        if not isinstance(value, list):
            raise RecipeError(f"expected {_type_name(tp)}, got {show(value)}", key_path, origin)
        (item_tp,) = typing.get_args(tp) or (Any,)
        return [_convert(v, item_tp, f"{key_path}[{i}]", origin) for i, v in enumerate(value)]
    if form is dict:
        if not isinstance(value, dict):
            raise RecipeError(f"expected a mapping, got {show(value)}", key_path, origin)
        args = typing.get_args(tp)
        val_tp = args[1] if len(args) == 2 else Any
        return {str(k): _convert(v, val_tp, join_key(key_path, k), origin) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise RecipeError(f"expected true or false, got {show(value)}", key_path, origin)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise RecipeError(f"expected an integer, got {show(value)}", key_path, origin)
        if not _INT_MIN <= value <= _INT_MAX:  # every count, size and seed ends in torch or numpy as an int64
            raise RecipeError(f"{show(value)} is out of range; an integer must lie within -2**63 and 2**63 - 1",
                              key_path, origin)
        return value
    if tp is float:
        number = value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            # YAML 1.1 reads "2e-4" as a string; accept numeric strings so recipes can use the natural spelling.
            number = None
            if isinstance(value, str) and len(value) <= 100:
                try:
                    number = float(value)
                except ValueError:
                    pass
            if number is None:
                raise RecipeError(f"expected a number, got {show(value)}", key_path, origin)
        try:
            number = float(number)
        except OverflowError:
            raise RecipeError(f"{show(value)} is too large a number", key_path, origin) from None
        if not math.isfinite(number):
            raise RecipeError(f"{show(value)} is not a finite number", key_path, origin)
        return number
    if tp is str:
        if not isinstance(value, str):
            raise RecipeError(f"expected a string, got {show(value)}", key_path, origin)
        return value
    raise TypeError(f"unsupported config type {tp!r} at {key_path}")  # a programming error, not user input


def convert(value: Any, tp: Any, key_path: str, origin: str | None = None) -> Any:
    """Convert one plain value to the type ``tp`` (as a config field of that type would).

    Raises:
        RecipeError: naming ``key_path`` when the value does not fit.
    """
    value = _convert(value, tp, key_path, origin)
    _check_bounds(value, {}, key_path, origin)
    return value


def _check_bounds(value: Any, meta: typing.Mapping[str, Any], key_path: str, origin: str | None) -> None:
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    # An int is compared exactly (a huge one is no float); a float must be finite.
    if isinstance(value, float) and not math.isfinite(value):
        raise RecipeError(f"{show(value)} is not a finite number", key_path, origin)
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None:
        if meta.get("min_exclusive") and not value > lo:
            raise RecipeError(f"{show(value)} is out of range; must be greater than {lo}", key_path, origin)
        if not meta.get("min_exclusive") and not value >= lo:
            raise RecipeError(f"{show(value)} is out of range; must be at least {lo}", key_path, origin)
    if hi is not None and not value <= hi:
        raise RecipeError(f"{show(value)} is out of range; must be at most {hi}", key_path, origin)


def build(cls: type, data: Any, key_path: str = "", origin: str | None = None) -> Any:
    """Build the dataclass ``cls`` from a plain mapping.

    Args:
        cls: the config dataclass.
        data: a mapping (or ``None`` for all defaults).
        key_path: the key path of ``data`` inside the whole recipe, used in error messages.
        origin: where the data came from (recipe file), used in error messages.

    Raises:
        RecipeError: on an unknown key, a missing required key, a wrong type or an out-of-range value.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise RecipeError(f"expected a mapping, got {show(data)}", key_path, origin)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if not isinstance(k, str) or k not in fields]
    if unknown:
        key = unknown[0]
        raise RecipeError(f"unknown key {show(key)}; accepted keys: {', '.join(sorted(fields))}",
                          join_key(key_path, key), origin)
    kwargs = {}
    for name, f in fields.items():
        sub = join_key(key_path, name)
        if name in data:
            value = _convert(data[name], hints[name], sub, origin)
            _check_bounds(value, f.metadata, sub, origin)
            kwargs[name] = value
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise RecipeError("missing required key", sub, origin)
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if callable(check):
        # A config may validate relations between its own fields; it raises ValueError with a message.
        try:
            check()
        except ValueError as exc:
            raise RecipeError(" ".join(str(exc).split()), key_path, origin) from None
        except RecipeError as exc:  # a check that builds a nested config names its key path, not the file
            if exc.origin is not None or origin is None:
                raise
            raise RecipeError(exc.message, exc.key_path or key_path, origin) from None
    return obj


def to_dict(obj: Any) -> Any:
    """The plain-data form of a config (what is written back to YAML)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return obj
