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
import types
import typing
from typing import Any, Literal, Union

from .errors import RecipeError

__all__ = ["bounded", "build", "convert", "to_dict"]


def bounded(default: Any = dataclasses.MISSING, *, min: float | None = None, max: float | None = None,
            min_exclusive: bool = False, default_factory: Any = dataclasses.MISSING, doc: str = "") -> Any:
    """A dataclass field whose numeric value must lie within ``[min, max]`` (or ``(min, max]``)."""
    meta = {"min": min, "max": max, "min_exclusive": min_exclusive, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    if origin is list:
        return f"a list of {_type_name(typing.get_args(tp)[0])}" if typing.get_args(tp) else "a list"
    if origin is dict:
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, path: str, source: str | None) -> Any:
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, path, source)
            except RecipeError as exc:
                errors.append(exc)
        raise RecipeError(f"expected {_type_name(tp)}, got {value!r}", path, source)
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise RecipeError(f"{value!r} is not accepted; expected one of "
                              + ", ".join(repr(a) for a in allowed), path, source)
        return value
    if dataclasses.is_dataclass(tp):
        return build(tp, value, path, source)
    if origin is list:
        if not isinstance(value, list):
            raise RecipeError(f"expected {_type_name(tp)}, got {value!r}", path, source)
        (item_tp,) = typing.get_args(tp) or (Any,)
        return [_convert(v, item_tp, f"{path}[{i}]", source) for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise RecipeError(f"expected a mapping, got {value!r}", path, source)
        args = typing.get_args(tp)
        val_tp = args[1] if len(args) == 2 else Any
        return {str(k): _convert(v, val_tp, f"{path}.{k}" if path else str(k), source) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise RecipeError(f"expected true or false, got {value!r}", path, source)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise RecipeError(f"expected an integer, got {value!r}", path, source)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            # YAML 1.1 reads "2e-4" as a string; accept numeric strings so recipes can use the natural spelling.
            if isinstance(value, str):
                try:
                    return float(value)
                except ValueError:
                    pass
            raise RecipeError(f"expected a number, got {value!r}", path, source)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise RecipeError(f"expected a string, got {value!r}", path, source)
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # a programming error, not user input


def convert(value: Any, tp: Any, path: str, source: str | None = None) -> Any:
    """Convert one plain value to the type ``tp`` (as a config field of that type would).

    Raises:
        RecipeError: naming ``path`` when the value does not fit.
    """
    value = _convert(value, tp, path, source)
    _check_bounds(value, {}, path, source)
    return value


def _check_bounds(value: Any, meta: typing.Mapping[str, Any], path: str, source: str | None) -> None:
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if not math.isfinite(value):
        raise RecipeError(f"{value!r} is not a finite number", path, source)
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None:
        if meta.get("min_exclusive") and not value > lo:
            raise RecipeError(f"{value!r} is out of range; must be greater than {lo}", path, source)
        if not meta.get("min_exclusive") and value < lo:
            raise RecipeError(f"{value!r} is out of range; must be at least {lo}", path, source)
    if hi is not None and value > hi:
        raise RecipeError(f"{value!r} is out of range; must be at most {hi}", path, source)


def build(cls: type, data: Any, path: str = "", source: str | None = None) -> Any:
    """Build the dataclass ``cls`` from a plain mapping.

    Args:
        cls: the config dataclass.
        data: a mapping (or ``None`` for all defaults).
        path: the key path of ``data`` inside the whole recipe, used in error messages.
        source: where the data came from (recipe file), used in error messages.

    Raises:
        RecipeError: on an unknown key, a missing required key, a wrong type or an out-of-range value.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise RecipeError(f"expected a mapping, got {data!r}", path, source)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        key = unknown[0]
        raise RecipeError(f"unknown key {key!r}; accepted keys: {', '.join(sorted(fields))}",
                          f"{path}.{key}" if path else str(key), source)
    kwargs = {}
    for name, f in fields.items():
        sub = f"{path}.{name}" if path else name
        if name in data:
            value = _convert(data[name], hints[name], sub, source)
            _check_bounds(value, f.metadata, sub, source)
            kwargs[name] = value
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise RecipeError("missing required key", sub, source)
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if callable(check):
        # A config may validate relations between its own fields; it raises ValueError with a message.
        try:
            check()
        except ValueError as exc:
            raise RecipeError(str(exc), path, source) from None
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
