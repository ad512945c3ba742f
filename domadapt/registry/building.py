"""Building a plugin from its options: :func:`create` (``registry.create``) loads a plugin and builds its ``Config``
the way a recipe does, so a bad option is the recipe's one-line error."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Mapping
from typing import Any

from domadapt.config import build, join_key, show, to_dict
from domadapt.errors import PluginError, RecipeError
from domadapt.registry import GROUPS, _group, _kind, _noun, load

_NAMED = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)  # can be passed by keyword
_POSITIONAL = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)


def create(kind: str, name: str, config: Any = None, **options: Any) -> Any:
    """Loads plugin ``name`` of ``kind``, builds its ``Config`` as a recipe would and returns ``cls(config)``.

    :func:`domadapt.config.build` builds it from ``config`` (a mapping, or a ``Config`` instance, checked again)
    with the ``options`` that name ``Config`` fields laid over it, so a bad option (and a loss's ``check_config``)
    raises the recipe's :class:`~domadapt.errors.RecipeError` at ``<kind>.<name>.<key>``. Other options go to the
    constructor where it takes them: ``create("methods", "mdi", ngf=32, channels=1)`` is
    ``MDIMethod(Config(ngf=32), channels=1)``. A plugin without ``Config`` takes no options from a mapping
    ``config`` (a non-empty one is the recipe's "takes no options" :class:`~domadapt.errors.RecipeError`) and is
    called with the keyword options (and ``config=config`` for any other ``config``), checked against its
    signature; a mismatch, or a plugin that is not callable, is a :class:`~domadapt.errors.PluginError`.
    """
    group = _group(kind)
    obj, what = load(group, name), _noun(group, name)
    if not callable(obj):
        raise PluginError(f"{what} is a {type(obj).__name__} instance, not callable; use load() to get it", group, name)
    try:
        signature: inspect.Signature | None = inspect.signature(obj)
    except (TypeError, ValueError):
        signature = None
    parameters = [] if signature is None else list(signature.parameters.values())
    config_cls = getattr(obj, "Config", None)
    if config_cls is None:
        if isinstance(config, Mapping):
            # Options as a recipe gives them: a plugin without a Config takes none, as the recipe loader says.
            if config:
                raise RecipeError(f"{what} takes no options, got {', '.join(sorted(show(k) for k in config))}",
                                  join_key(_kind(group), name))
            config = None
        options = options if config is None else {"config": config, **options}
        try:
            if signature is not None:
                signature.bind(**options)
        except TypeError as exc:
            accepted = ", ".join(p.name for p in parameters if p.kind in _NAMED) or "(none)"
            raise PluginError(f"cannot create {what} with options {sorted(options)}: {exc}; accepted options: "
                              f"{accepted}", group, name) from exc
        return obj(**options)
    if not (isinstance(config_cls, type) and dataclasses.is_dataclass(config_cls)):
        raise PluginError(f"{what} has a Config that is not a dataclass ({show(config_cls)}); "
                          "see docs/plugins.md for how options are declared", group, name)

    key_path = join_key(_kind(group), name)
    build_cls = type(config) if isinstance(config, config_cls) else config_cls
    fields = {f.name for f in dataclasses.fields(build_cls) if f.init}
    if isinstance(config, config_cls):  # as plain data, to be checked again as a recipe's would
        data = {k: v for k, v in to_dict(config).items() if k in fields}
    elif config is None or isinstance(config, Mapping):
        data = dict(config or {})
    else:
        raise RecipeError(f"expected a {config_cls.__qualname__} or a mapping of its options, got {show(config)}",
                          key_path)
    # The constructor's keyword arguments beside the config (its first positional parameter); None: it takes any.
    extra_names = None
    if signature is not None and not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        first = next((p for p in parameters if p.kind in _POSITIONAL), None)
        extra_names = [p.name for p in parameters if p is not first and p.kind in _NAMED]
    extras, unknown = {}, []
    for key, value in options.items():
        if key in fields:
            data[key] = to_dict(value)
        elif extra_names is None or key in extra_names:
            extras[key] = value
        else:
            unknown.append(key)
            data[key] = value  # the builder names it, as in a recipe
    try:
        built = build(build_cls, data, key_path)
    except RecipeError as exc:
        if extra_names and exc.key_path in {join_key(key_path, k) for k in unknown}:
            raise RecipeError(f"{exc.message}; the constructor of {what} also takes {', '.join(extra_names)}",
                              exc.key_path) from None
        raise
    check_config = getattr(obj, "check_config", None) if group == GROUPS["losses"] else None
    if callable(check_config):
        check_config(built, key_path, None)
    return obj(built, **extras)
