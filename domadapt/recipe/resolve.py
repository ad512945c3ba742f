"""Building plain recipe data into a :class:`~domadapt.recipe.schema.Recipe`: every plugin it names resolved through
the registry, its options built into its ``Config``, and the checks between them (domains, needs, sizes)."""

from __future__ import annotations

from typing import Any

from .. import registry
from ..config import build, check_plain_data, convert, join_key, show
from ..errors import PluginError, RecipeError, deprecated
from .schema import DataConfig, DomainSpec, LossSpec, PluginSpec, Recipe, TrainConfig, _RecipeFile


_SINGULAR = {"methods": "method", "losses": "loss", "datasets": "dataset", "tasks": "task", "transforms": "transform",
             "adaptations": "adaptation"}


def _resolve(kind: str, spec: Any, key_path: str, origin: str | None, spec_cls: type = PluginSpec, **extra: Any):
    """Resolve one plugin mapping. A ``PluginSpec`` / ``DomainSpec`` is named by its ``name`` key; a loss is
    named by its recipe key (``extra["name"]``) and resolves the registered loss ``use`` (default: its key)."""
    if not isinstance(spec, dict):
        raise RecipeError(f"expected a mapping with a 'name' key, got {show(spec)}", key_path, origin)
    params = dict(spec)
    is_loss = spec_cls is LossSpec
    if is_loss:
        name = extra.pop("name")
        lookup = params.pop("use", name)
        if not isinstance(lookup, str):
            raise RecipeError(f"expected the name of a registered loss, got {show(lookup)}", f"{key_path}.use", origin)
        extra["use"] = lookup
        where = f"{key_path}.use" if lookup != name else key_path
    else:
        name = params.pop("name", None)
        if not isinstance(name, str):
            raise RecipeError(f"missing plugin name (a string under 'name'), got {show(name)}", f"{key_path}.name",
                              origin)
        lookup, where = name, f"{key_path}.name"
    what = _SINGULAR.get(kind, kind)
    if not lookup.strip() or len(lookup) > 100 or not lookup.isprintable():
        raise RecipeError(f"unknown {what} {show(lookup)}: not a plugin name", where, origin)
    try:
        lookup = registry.current_name(kind, lookup)  # a renamed plugin's old name: the new one, with a message
        if is_loss:
            extra["use"] = lookup
        else:
            name = lookup
        cls = registry.load(kind, lookup)
    except PluginError as exc:
        raise RecipeError(str(exc), where, origin) from None
    base = base_classes().get(kind)
    if base is not None and not (isinstance(cls, type) and issubclass(cls, base)):
        target = f"{getattr(cls, '__module__', '?')}:{getattr(cls, '__qualname__', type(cls).__name__)}"
        raise RecipeError(f"{what} {lookup!r} resolves to {target}, which is not a subclass of "
                          f"domadapt.plugin.{base.__name__}; a plugin subclasses its group's base class, which "
                          f"declares the hooks the engine calls (docs/plugins.md)", where, origin)
    config_cls = getattr(cls, "Config", None)
    if config_cls is None:
        if params:
            raise RecipeError(f"{what} {lookup!r} takes no options, got {', '.join(sorted(show(k) for k in params))}",
                              key_path, origin)
        config = None
    else:
        config = build(config_cls, params, key_path, origin)
    return spec_cls(name=name, cls=cls, config=config, **extra)


def base_classes() -> dict[str, type]:
    """The base class that each recipe-level group's plugins subclass (its hooks are declared there)."""
    from ..data.augmentations import Transform
    from ..data.base import DomainDataset
    from ..losses.base import ConstraintLoss
    from ..methods.base import Method
    from ..tasks import Task

    return {"methods": Method, "losses": ConstraintLoss, "datasets": DomainDataset, "tasks": Task,
            "transforms": Transform}


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _domain_letters(n: int) -> list[str]:
    return [chr(ord("A") + i) if i < 26 else f"D{i}" for i in range(n)]


def _resolve_domains(data_raw: dict[str, Any], origin: str | None) -> tuple[list[DomainSpec], str, str]:
    """The recipe's domains and the names of the task's source and target domain."""
    domains = data_raw.get("domains")
    if domains is None:
        for key in ("source", "target"):
            if key not in data_raw or data_raw[key] is None:
                raise RecipeError("missing required key (or give data.domains)", f"data.{key}", origin)
            if not isinstance(data_raw[key], dict):
                raise RecipeError(f"expected a dataset (a mapping with a 'name' key), got {show(data_raw[key])}",
                                  f"data.{key}", origin)
        return ([_resolve("datasets", data_raw["source"], "data.source", origin, DomainSpec, domain="A"),
                 _resolve("datasets", data_raw["target"], "data.target", origin, DomainSpec, domain="B")], "A", "B")
    if isinstance(domains, list):
        named = list(zip(_domain_letters(len(domains)), domains))
        paths = [f"data.domains[{i}]" for i in range(len(domains))]
    elif isinstance(domains, dict):
        named = [(str(k), v) for k, v in domains.items()]
        paths = [join_key("data.domains", k) for k in domains]
    else:
        raise RecipeError(f"expected a mapping of domain names to datasets, or a list of datasets, got "
                          f"{show(domains)}", "data.domains", origin)
    if len(named) < 2:
        raise RecipeError(f"at least two domains are needed, got {len(named)}", "data.domains", origin)
    specs = [_resolve("datasets", spec, key_path, origin, DomainSpec, domain=name)
             for (name, spec), key_path in zip(named, paths)]
    names = [s.domain for s in specs]
    chosen = []
    for key, default in (("source", names[0]), ("target", names[1])):
        value = data_raw.get(key)
        if value is None:
            value = default
        if isinstance(value, dict):
            raise RecipeError("with data.domains, data." + key + " names one of the domains (a string), not a data "
                              "origin; put the origin under data.domains", f"data.{key}", origin)
        if value not in names:
            raise RecipeError(f"unknown domain {show(value)}; the recipe's domains: {', '.join(names)}",
                              f"data.{key}", origin)
        chosen.append(value)
    if chosen[0] == chosen[1]:
        raise RecipeError(f"the task's source and target are both domain {show(chosen[0])}; name two different domains",
                          "data.target", origin)
    return specs, chosen[0], chosen[1]


def _check_domain_count(method: PluginSpec, n: int, origin: str | None) -> None:
    low, high = method.cls.domain_count
    if n < low or (high is not None and n > high):
        takes = f"exactly {low}" if low == high else (f"{low} or more" if high is None else f"{low} to {high}")
        raise RecipeError(f"method {method.name!r} takes {takes} domains, the recipe gives {n}; "
                          f"use a method for any number of domains (e.g. 'fdn') or fewer domains", "data.domains"
                          if n != 2 else "method", origin)


def _check_pairing(method: PluginSpec, data: DataConfig, n: int, origin: str | None) -> None:
    if data.paired and n != 2:
        raise RecipeError(f"data.paired aligns the train splits of two domains item by item; the recipe gives {n}",
                          "data.paired", origin)
    if getattr(method.cls, "paired", False) and not data.paired:
        raise RecipeError(f"method {method.name!r} trains on aligned pairs (item i of both domains the same scene), "
                          f"and data.paired is false; set data.paired: true for registered pairs (KAIST, MFNet, "
                          f"the synthetic route's paired thermal pass), or use an unpaired method such as "
                          f"'cyclegan'", "data.paired", origin)


def parse_recipe(data: Any, origin: str | None = None, *, source: str | None = None) -> Recipe:
    """Validate plain recipe data (as from ``yaml.safe_load``) and resolve every plugin it names. ``origin`` (where
    the data came from: a file, ``"--set"``) prefixes error messages; ``source`` is its deprecated name.

    Raises:
        RecipeError: naming the key path of the first problem found.
    """
    if source is not None:
        deprecated("parse_recipe(source=...) is now parse_recipe(origin=...)")
        origin = source if origin is None else origin
    if isinstance(data, dict):
        check_plain_data(data, "", origin)
    raw = build(_RecipeFile, data, "", origin)
    data_raw = dict(raw.data)
    domains, source_domain, target_domain = _resolve_domains(data_raw, origin)
    data_cfg = build(DataConfig, data_raw, "data", origin)
    augment = []
    for i, item in enumerate(data_cfg.augment or []):
        augment.append(_resolve("transforms", item, f"data.augment[{i}]", origin))
    method = _resolve("methods", raw.method, "method", origin)
    _check_domain_count(method, len(domains), origin)
    _check_pairing(method, data_cfg, len(domains), origin)
    losses = []
    for loss_name, params in raw.losses.items():
        key_path = join_key("losses", loss_name)
        params = {} if params is None else params  # `identity:` with no options: its defaults
        if not isinstance(params, dict):
            raise RecipeError(f"expected a mapping of loss options, got {show(params)}", key_path, origin)
        params = dict(params)
        weight = convert(params.pop("weight", 1.0), float, f"{key_path}.weight", origin)  # a finite float
        if weight < 0:
            raise RecipeError(f"expected a non-negative number, got {show(weight)}", f"{key_path}.weight", origin)
        spec = _resolve("losses", params, key_path, origin, spec_cls=LossSpec, name=loss_name, weight=weight)
        spec.cls.check_config(spec.config, key_path, origin)  # e.g. a perceptual loss's backbone weights are at hand
        losses.append(spec)
    for spec in losses:
        made_for = tuple(getattr(spec.cls, "methods", ()) or ())
        if made_for and method.name not in made_for:
            raise RecipeError(f"loss {spec.name!r} is made for method {' or '.join(map(repr, made_for))} (it relies "
                              f"on that method's discriminators), not {method.name!r}", join_key("losses", spec.name),
                              origin)
    unpaired = [s.name for s in losses if getattr(s.cls, "paired", False)] if not data_cfg.paired else []
    if unpaired:
        raise RecipeError(f"loss {unpaired[0]!r} compares translations with the registered images of the other "
                          f"domain and data.paired is false; set data.paired: true for registered pairs, with a "
                          f"paired method such as 'pix2pixhd'", join_key("losses", unpaired[0]), origin)
    if losses and not method.cls.trainable:
        raise RecipeError(f"method {method.name!r} has nothing to train, so it takes no losses; "
                          f"remove {', '.join(s.name for s in losses)}", "losses", origin)
    produces = set(method.cls.produces())
    for spec in losses:
        needs = spec.cls.needs_for(spec.config)
        missing = [t for t in needs if t not in produces]
        if missing:
            what = spec.name if spec.use == spec.name else f"{spec.name} (use: {spec.use})"
            raise RecipeError(
                f"loss {what!r} needs {', '.join(missing)}, which method {method.name!r} does not produce "
                f"(it produces: {', '.join(sorted(produces)) or 'nothing'})", f"losses.{spec.name}", origin)
    try:
        method.cls.check_image_size(data_cfg, method.config)
    except ValueError as exc:
        raise RecipeError(f"{_one_line(exc)} (method {method.name!r})", "data.image_size", origin) from None
    task = _resolve("tasks", raw.task, "task", origin) if raw.task is not None else None
    train = build(TrainConfig, raw.train, "train", origin)
    for spec in losses:
        try:
            spec.cls.check_train(train)
        except ValueError as exc:
            raise RecipeError(f"{_one_line(exc)} (loss {spec.name!r})", "train.batch_size", origin) from None
    if train.convolution != "direct" and getattr(method.config, "checkpoint", None) == "convs":
        raise RecipeError(f"method.checkpoint: convs keeps what direct convolutions compute, so it cannot go with "
                          f"train.convolution: {train.convolution}; choose method.checkpoint: blocks or nets, or "
                          f"train.convolution: direct", "train.convolution", origin)
    return Recipe(name=raw.name, seed=raw.seed, data=data_cfg, domains=domains, method=method,
                  losses=losses, train=train, task=task, origin=origin or "", augment=augment,
                  source_domain=source_domain, target_domain=target_domain)
