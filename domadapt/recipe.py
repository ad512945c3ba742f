"""Recipes: one YAML file that names a data source per domain, a method, its constraint losses and a task.

A recipe is read with ``yaml.safe_load``, dotted overrides (``train.epochs=2``) are applied to the plain data, and
the result is built into typed objects. Every plugin a recipe names is resolved through the registry and its own
options are built into that plugin's ``Config`` dataclass, so a typo anywhere is reported with its key path before
any data is loaded or any net is built. A loss that needs a tensor the method does not produce is rejected here too.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from . import registry
from .config import MAX_DEPTH, MAX_VALUES, bounded, build, check_plain_data, convert, key_path, show, to_dict
from .data.transforms import size_hw
from .errors import PluginError, RecipeError

__all__ = ["Recipe", "PluginSpec", "LossSpec", "DomainSpec", "OptimGroup", "DataConfig", "TrainConfig", "load_recipe", "parse_recipe",
           "apply_overrides", "dump_recipe"]


@dataclass
class DataConfig:
    """Where the domains come from and how training images are prepared.

    Two spellings name the domains. The two-domain one: ``source`` is domain A (labelled for the task) and
    ``target`` domain B, each a data source (a mapping with ``name``). The general one: ``domains``, a mapping of
    domain names to data sources (or a list of sources, named ``A``, ``B``, ``C``, ...), for methods that take any
    number of domains; then ``source`` and ``target`` may name the domains the task uses as its source and target
    (default: the first two).

    Training images are resized to ``load_size``, randomly cropped to ``image_size`` and (if ``flip``) randomly
    flipped, as in CycleGAN's ``resize_and_crop`` preprocessing; ``augment`` (a list of registered transforms,
    ``[{name: flip}, {name: perspective}, ...]``) replaces the crop and flip with its own list, applied after the
    resize to ``load_size`` and identically to every domain (images not at ``image_size`` after it are resized to
    it). Evaluation images are resized to ``image_size`` unless the task asks for another size (the nets are fully
    convolutional). Sizes are one int (a square) or ``[height, width]``. Resizing is antialiased ``bilinear`` (the
    default) or ``bicubic`` (the official CycleGAN code's PIL resize).
    """

    source: dict[str, Any] | str | None = None
    target: dict[str, Any] | str | None = None
    domains: dict[str, dict[str, Any]] | list[dict[str, Any]] | None = None
    augment: list[dict[str, Any]] | None = None
    image_size: int | list[int] = bounded(128, min=8)
    load_size: int | list[int] | None = None
    flip: bool = True
    channels: int = bounded(3, min=1, max=3)
    interpolation: Literal["bilinear", "bicubic"] = "bilinear"

    def check(self) -> None:
        for name in ("image_size", "load_size"):
            value = getattr(self, name)
            if isinstance(value, list):
                if len(value) != 2 or not all(v >= 8 for v in value):
                    raise ValueError(f"{name} {show(value)} must be one int or [height, width], each at least 8")
                if value[0] == value[1]:
                    setattr(self, name, value[0])  # [s, s] is the square s: one spelling, one saved recipe
        if self.load_size is not None:
            (lh, lw), (h, w) = size_hw(self.load_size), size_hw(self.image_size)
            if lh < h or lw < w:
                raise ValueError(f"load_size {self.load_size} is smaller than image_size {self.image_size}")

    @property
    def hw(self) -> tuple[int, int]:
        """``image_size`` as (height, width)."""
        return size_hw(self.image_size)


@dataclass
class OptimGroup:
    """Adam settings of one group of nets; an unset field takes the ``train`` section's value."""

    lr: float | None = bounded(None, min=0.0, min_exclusive=True)
    beta1: float | None = bounded(None, min=0.0, max=1.0)
    beta2: float | None = bounded(None, min=0.0, max=1.0)
    weight_decay: float | None = bounded(None, min=0.0)


@dataclass
class TrainConfig:
    """The invariance learner's optimisation, after CycleGAN: Adam(2e-4, 0.5), constant then linear decay.

    ``generator`` and ``discriminator`` override the Adam settings (``lr``, ``beta1``, ``beta2``,
    ``weight_decay``) for the method's generator nets (generators, encoders, decoder, invariant model) and for its
    discriminators. ``critic_steps``: discriminator updates per generator update (the generator steps on every
    ``critic_steps``-th step; the discriminators on every step).
    """

    epochs: int = bounded(200, min=1, doc="total epochs (constant + decay)")
    decay_epochs: int = bounded(100, min=0, doc="the last epochs over which the learning rate decays linearly")
    steps_per_epoch: int | None = bounded(None, min=1, doc="steps in one epoch; default max(|A|, |B|) / batch")
    batch_size: int = bounded(1, min=1)
    lr: float = bounded(2e-4, min=0.0, min_exclusive=True)
    beta1: float = bounded(0.5, min=0.0, max=1.0)
    beta2: float = bounded(0.999, min=0.0, max=1.0)
    weight_decay: float = bounded(0.0, min=0.0)
    generator: OptimGroup = field(default_factory=OptimGroup)
    discriminator: OptimGroup = field(default_factory=OptimGroup)
    critic_steps: int = bounded(1, min=1)
    device: Literal["auto", "cpu", "cuda"] = "auto"
    precision: Literal["fp32", "bf16", "fp16", "auto"] = "fp32"
    channels_last: bool = False
    checkpoint_every: int = bounded(500, min=1)
    sample_every: int = bounded(500, min=0)
    log_every: int = bounded(25, min=1)
    num_workers: int = bounded(0, min=0)
    threads: int | None = bounded(None, min=1)
    flush_denormal: bool = field(default=False, metadata={"doc": (
        "on the CPU, compute subnormal floats (below 1.2e-38) as zero (torch.set_flush_denormal): weights that "
        "weight decay shrinks towards zero otherwise slow every step (FDN's colored digits after 2,500 steps: 97 "
        "pairs/s, 425 with this on, on a 2-core AMX CPU; benchmarks/denormal.py); false: IEEE subnormals, as the recipes' reported "
        "figures were measured unless they set it")})
    val_fraction: float = bounded(0.0, min=0.0, max=0.5, doc=(
        "the share of each domain's train split held out for the learner's validation criterion (the last images "
        "of the split; 0: none). The criterion is the weighted sum, over those images, of the generator terms of "
        "every loss that trains no discriminator and keeps no state (cycle, domain, SSIM discrepancy, triplet, "
        "identity, reconstruction: the adversarial terms are left out, as a GAN's own loss says little about "
        "convergence), lower is better; each validation writes a val record to metrics.jsonl"))
    validate_every: int = bounded(1, min=1, doc="epochs between validations (with val_fraction)")
    patience: int = bounded(0, min=0, doc=(
        "with val_fraction, stop once the criterion has not improved for this many validations (0: train every "
        "epoch); a stopped run is finished: --resume does not continue it"))
    report: bool = True
    loggers: list[Literal["jsonl", "tensorboard"]] = field(default_factory=lambda: ["jsonl"])

    def check(self) -> None:
        if self.decay_epochs > self.epochs:
            raise ValueError(f"decay_epochs {self.decay_epochs} is larger than epochs {self.epochs}")
        if self.patience and not self.val_fraction:
            raise ValueError(f"patience {self.patience} needs a held-out share of the train split; set val_fraction "
                             f"(now 0)")
        self._check_loggers()

    def _check_loggers(self) -> None:
        """``jsonl`` listed once (metrics.jsonl is always written: the report and ``--resume`` read it), no logger
        twice, and the package of each other logger importable (checked without importing it)."""
        import importlib.util

        key = "train.loggers"
        twice = sorted({name for name in self.loggers if self.loggers.count(name) > 1})
        if twice:
            raise RecipeError(f"{', '.join(twice)} listed more than once; name each logger once", key)
        if "jsonl" not in self.loggers:
            raise RecipeError(f"{show(self.loggers)} leaves out 'jsonl', which is always on (metrics.jsonl feeds the "
                              "report and --resume); list it with the others, e.g. [jsonl, tensorboard]", key)
        if "tensorboard" in self.loggers and importlib.util.find_spec("tensorboard") is None:
            raise RecipeError("the tensorboard logger needs the tensorboard package, which is not installed; "
                              "pip install tensorboard (or pip install 'domadapt[tensorboard]'), or remove it", key)

    def adam(self, group: str) -> dict[str, Any]:
        """``lr``, ``betas`` and ``weight_decay`` of ``group`` (``generator`` or ``discriminator``)."""
        g: OptimGroup = getattr(self, group)
        pick = lambda name: getattr(self, name) if getattr(g, name) is None else getattr(g, name)  # noqa: E731
        return {"lr": pick("lr"), "betas": (pick("beta1"), pick("beta2")), "weight_decay": pick("weight_decay")}


@dataclass
class PluginSpec:
    """A resolved plugin: its registered name, the class the registry gave, and its built ``Config``."""

    name: str
    cls: Any = field(repr=False)
    config: Any

    def build(self, **kwargs: Any) -> Any:
        """A new instance of the plugin with the recipe's options (``kwargs``: what its group's constructor takes
        besides the config, such as a method's ``channels``)."""
        return self.cls(self.config, **kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **(to_dict(self.config) or {})}


@dataclass
class LossSpec(PluginSpec):
    """A resolved constraint loss with its weight in the objective; ``use`` is the registered loss it is an
    instance of (its own ``name`` unless the recipe says ``use:``, so one loss class can appear under several
    names)."""

    weight: float = 1.0
    use: str = ""

    def __post_init__(self):
        self.use = self.use or self.name

    def to_dict(self) -> dict[str, Any]:
        head = {"weight": self.weight} if self.use == self.name else {"use": self.use, "weight": self.weight}
        return {**head, **(to_dict(self.config) or {})}


@dataclass
class DomainSpec(PluginSpec):
    """A resolved domain: its ``domain`` name in the recipe and its data source (``name``, ``cls``, ``config``)."""

    domain: str = ""


@dataclass
class Recipe:
    """A validated recipe. Build one with :func:`load_recipe` or :func:`parse_recipe`."""

    name: str
    seed: int
    data: DataConfig
    domains: list[DomainSpec]
    method: PluginSpec
    losses: list[LossSpec]
    train: TrainConfig
    task: PluginSpec | None
    origin: str = ""
    augment: list[PluginSpec] = field(default_factory=list)
    source_domain: str = "A"
    target_domain: str = "B"

    def domain(self, name: str) -> DomainSpec:
        """The domain called ``name``."""
        for spec in self.domains:
            if spec.domain == name:
                return spec
        raise KeyError(f"unknown domain {name!r}; the recipe's domains: {', '.join(self.domain_names)}")

    @property
    def domain_names(self) -> tuple[str, ...]:
        return tuple(spec.domain for spec in self.domains)

    @property
    def source(self) -> DomainSpec:
        """The task's source domain (domain A of the two-domain spelling)."""
        return self.domain(self.source_domain)

    @property
    def target(self) -> DomainSpec:
        """The task's target domain (domain B of the two-domain spelling)."""
        return self.domain(self.target_domain)

    def to_dict(self) -> dict[str, Any]:
        data = to_dict(self.data)
        if self.data.domains is None:
            # The two-domain spelling stays as it was written (and as runs saved before ``domains`` existed).
            data["source"] = self.source.to_dict()
            data["target"] = self.target.to_dict()
            del data["domains"]
        else:
            data["domains"] = {spec.domain: spec.to_dict() for spec in self.domains}
            data["source"], data["target"] = self.source_domain, self.target_domain
        if data.get("augment") is None:
            del data["augment"]
        else:
            data["augment"] = [spec.to_dict() for spec in self.augment]
        return {
            "name": self.name,
            "seed": self.seed,
            "data": data,
            "method": self.method.to_dict(),
            "losses": {spec.name: spec.to_dict() for spec in self.losses},
            "train": to_dict(self.train),
            "task": self.task.to_dict() if self.task else None,
        }


@dataclass
class _RecipeFile:
    name: str = "recipe"
    seed: int = bounded(0, min=0, max=2**32 - 1)
    data: dict[str, Any] = field(default_factory=dict)
    method: dict[str, Any] = field(default_factory=lambda: {"name": "mdi"})
    losses: dict[str, Any] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)
    task: dict[str, Any] | None = None


_SINGULAR = {"methods": "method", "losses": "loss", "datasets": "dataset", "tasks": "task", "transforms": "transform"}


def _resolve(kind: str, spec: Any, path: str, source: str | None, spec_cls: type = PluginSpec, **extra: Any):
    """Resolve one plugin mapping. A ``PluginSpec`` / ``DomainSpec`` is named by its ``name`` key; a loss is
    named by its recipe key (``extra["name"]``) and resolves the registered loss ``use`` (default: its key)."""
    if not isinstance(spec, dict):
        raise RecipeError(f"expected a mapping with a 'name' key, got {show(spec)}", path, source)
    params = dict(spec)
    is_loss = spec_cls is LossSpec
    if is_loss:
        name = extra.pop("name")
        lookup = params.pop("use", name)
        if not isinstance(lookup, str):
            raise RecipeError(f"expected the name of a registered loss, got {show(lookup)}", f"{path}.use", source)
        extra["use"] = lookup
        where = f"{path}.use" if lookup != name else path
    else:
        name = params.pop("name", None)
        if not isinstance(name, str):
            raise RecipeError(f"missing plugin name (a string under 'name'), got {show(name)}", f"{path}.name", source)
        lookup, where = name, f"{path}.name"
    what = _SINGULAR.get(kind, kind)
    if not lookup.strip() or len(lookup) > 100 or not lookup.isprintable():
        raise RecipeError(f"unknown {what} {show(lookup)}: not a plugin name", where, source)
    try:
        cls = registry.load(kind, lookup)
    except PluginError as exc:
        raise RecipeError(str(exc), where, source) from None
    base = _base_classes().get(kind)
    if base is not None and not (isinstance(cls, type) and issubclass(cls, base)):
        target = f"{getattr(cls, '__module__', '?')}:{getattr(cls, '__qualname__', type(cls).__name__)}"
        raise RecipeError(f"{what} {lookup!r} resolves to {target}, which is not a subclass of "
                          f"domadapt.plugin.{base.__name__}; a plugin subclasses its group's base class, which "
                          f"declares the hooks the engine calls (docs/plugins.md)", where, source)
    config_cls = getattr(cls, "Config", None)
    if config_cls is None:
        if params:
            raise RecipeError(f"{what} {lookup!r} takes no options, got {', '.join(sorted(show(k) for k in params))}",
                              path, source)
        config = None
    else:
        config = build(config_cls, params, path, source)
    return spec_cls(name=name, cls=cls, config=config, **extra)


def _base_classes() -> dict[str, type]:
    """The base class that each recipe-level group's plugins subclass (its hooks are declared there)."""
    from .data.augmentations import Transform
    from .data.base import DataSource
    from .losses.base import ConstraintLoss
    from .methods.base import Method
    from .tasks import Task

    return {"methods": Method, "losses": ConstraintLoss, "datasets": DataSource, "tasks": Task,
            "transforms": Transform}


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _domain_letters(n: int) -> list[str]:
    return [chr(ord("A") + i) if i < 26 else f"D{i}" for i in range(n)]


def _resolve_domains(data_raw: dict[str, Any], source: str | None) -> tuple[list[DomainSpec], str, str]:
    """The recipe's domains and the names of the task's source and target domain."""
    domains = data_raw.get("domains")
    if domains is None:
        for key in ("source", "target"):
            if key not in data_raw or data_raw[key] is None:
                raise RecipeError("missing required key (or give data.domains)", f"data.{key}", source)
            if not isinstance(data_raw[key], dict):
                raise RecipeError(f"expected a data source (a mapping with a 'name' key), got {show(data_raw[key])}",
                                  f"data.{key}", source)
        return ([_resolve("datasets", data_raw["source"], "data.source", source, DomainSpec, domain="A"),
                 _resolve("datasets", data_raw["target"], "data.target", source, DomainSpec, domain="B")], "A", "B")
    if isinstance(domains, list):
        named = list(zip(_domain_letters(len(domains)), domains))
        paths = [f"data.domains[{i}]" for i in range(len(domains))]
    elif isinstance(domains, dict):
        named = [(str(k), v) for k, v in domains.items()]
        paths = [key_path("data.domains", k) for k in domains]
    else:
        raise RecipeError(f"expected a mapping of domain names to data sources, or a list of data sources, got "
                          f"{show(domains)}", "data.domains", source)
    if len(named) < 2:
        raise RecipeError(f"at least two domains are needed, got {len(named)}", "data.domains", source)
    specs = [_resolve("datasets", spec, path, source, DomainSpec, domain=name)
             for (name, spec), path in zip(named, paths)]
    names = [s.domain for s in specs]
    chosen = []
    for key, default in (("source", names[0]), ("target", names[1])):
        value = data_raw.get(key)
        if value is None:
            value = default
        if isinstance(value, dict):
            raise RecipeError("with data.domains, data." + key + " names one of the domains (a string), not a data "
                              "source; put the source under data.domains", f"data.{key}", source)
        if value not in names:
            raise RecipeError(f"unknown domain {show(value)}; the recipe's domains: {', '.join(names)}",
                              f"data.{key}", source)
        chosen.append(value)
    if chosen[0] == chosen[1]:
        raise RecipeError(f"the task's source and target are both domain {show(chosen[0])}; name two different domains",
                          "data.target", source)
    return specs, chosen[0], chosen[1]


def _check_domain_count(method: PluginSpec, n: int, source: str | None) -> None:
    low, high = method.cls.domain_count
    if n < low or (high is not None and n > high):
        takes = f"exactly {low}" if low == high else (f"{low} or more" if high is None else f"{low} to {high}")
        raise RecipeError(f"method {method.name!r} takes {takes} domains, the recipe gives {n}; "
                          f"use a method for any number of domains (e.g. 'fdn') or fewer domains", "data.domains"
                          if n != 2 else "method", source)


def parse_recipe(data: Any, source: str | None = None) -> Recipe:
    """Validate plain recipe data (as from ``yaml.safe_load``) and resolve every plugin it names.

    Raises:
        RecipeError: naming the key path of the first problem found.
    """
    if isinstance(data, dict):
        check_plain_data(data, "", source)
    raw = build(_RecipeFile, data, "", source)
    data_raw = dict(raw.data)
    domains, source_domain, target_domain = _resolve_domains(data_raw, source)
    data_cfg = build(DataConfig, data_raw, "data", source)
    augment = []
    for i, item in enumerate(data_cfg.augment or []):
        augment.append(_resolve("transforms", item, f"data.augment[{i}]", source))
    method = _resolve("methods", raw.method, "method", source)
    _check_domain_count(method, len(domains), source)
    losses = []
    for loss_name, params in raw.losses.items():
        path = key_path("losses", loss_name)
        params = {} if params is None else params  # `identity:` with no options: its defaults
        if not isinstance(params, dict):
            raise RecipeError(f"expected a mapping of loss options, got {show(params)}", path, source)
        params = dict(params)
        weight = convert(params.pop("weight", 1.0), float, f"{path}.weight", source)  # a finite float
        if weight < 0:
            raise RecipeError(f"expected a non-negative number, got {show(weight)}", f"{path}.weight", source)
        spec = _resolve("losses", params, path, source, spec_cls=LossSpec, name=loss_name, weight=weight)
        spec.cls.check_config(spec.config, path, source)  # e.g. a perceptual loss's backbone weights are at hand
        losses.append(spec)
    if losses and not method.cls.trainable:
        raise RecipeError(f"method {method.name!r} has nothing to train, so it takes no losses; "
                          f"remove {', '.join(s.name for s in losses)}", "losses", source)
    produces = set(method.cls.produces())
    for spec in losses:
        needs = spec.cls.needs_for(spec.config)
        missing = [t for t in needs if t not in produces]
        if missing:
            what = spec.name if spec.use == spec.name else f"{spec.name} (use: {spec.use})"
            raise RecipeError(
                f"loss {what!r} needs {', '.join(missing)}, which method {method.name!r} does not produce "
                f"(it produces: {', '.join(sorted(produces)) or 'nothing'})", f"losses.{spec.name}", source)
    try:
        method.cls.check_data(data_cfg, method.config)
    except ValueError as exc:
        raise RecipeError(f"{_one_line(exc)} (method {method.name!r})", "data.image_size", source) from None
    task = _resolve("tasks", raw.task, "task", source) if raw.task is not None else None
    train = build(TrainConfig, raw.train, "train", source)
    for spec in losses:
        try:
            spec.cls.check_train(train)
        except ValueError as exc:
            raise RecipeError(f"{_one_line(exc)} (loss {spec.name!r})", "train.batch_size", source) from None
    return Recipe(name=raw.name, seed=raw.seed, data=data_cfg, domains=domains, method=method,
                  losses=losses, train=train, task=task, origin=source or "", augment=augment,
                  source_domain=source_domain, target_domain=target_domain)


class _Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that turns every problem of the text into a ``yaml.YAMLError`` with a line and column:
    nesting deeper than plain recipe data ever is, merges (``<<``) that include themselves or grow past
    ``MAX_VALUES`` keys, a key given twice in one mapping, and a value that cannot be built (a date that does not
    exist, an integer of thousands of digits)."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0
        self._flattening: set[int] = set()
        self._flat: set[int] = set()

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH + 1:
                raise yaml.composer.ComposerError(None, None, f"nested more than {MAX_DEPTH} levels deep",
                                                  self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def flatten_mapping(self, node):
        if id(node) in self._flattening:
            raise yaml.constructor.ConstructorError(None, None, "a merge (<<) that includes its own mapping",
                                                    node.start_mark)
        if id(node) in self._flat:  # merged into another mapping before: checked, and holds merged keys now
            return
        self._flat.add(id(node))
        seen: dict[tuple[str, str], Any] = {}
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
                first = seen.setdefault((key_node.tag, key_node.value), key_node)
                if first is not key_node:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {show(key_node.value)} appears twice in one mapping (first at line "
                                    f"{first.start_mark.line + 1})", key_node.start_mark)
        self._flattening.add(id(node))
        try:
            super().flatten_mapping(node)
        finally:
            self._flattening.discard(id(node))
        if len(node.value) > MAX_VALUES:
            raise yaml.constructor.ConstructorError(None, None, f"merges (<<) to more than {MAX_VALUES} keys",
                                                    node.start_mark)

    def construct_object(self, node, deep=False):
        try:
            return super().construct_object(node, deep)
        except yaml.YAMLError:
            raise
        except Exception as exc:  # noqa: BLE001 - any failure to build a value of the text is the text's
            kind = str(node.tag).rsplit(":", 1)[-1]
            value = node.value if isinstance(node, yaml.ScalarNode) else "..."
            reason = " ".join(str(exc).split())[:200]
            raise yaml.constructor.ConstructorError(None, None, f"cannot read {show(value)} as {kind}: {reason}",
                                                    node.start_mark) from None


def _load_yaml(text: str) -> Any:
    loader = _Loader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def _yaml_problem(exc: Exception, text: str) -> tuple[str, str]:
    """Where in the text (`` at line L, column C`` or nothing) and what is wrong, each on one line."""
    if isinstance(exc, yaml.reader.ReaderError):
        pos = exc.position
        line, column = text.count("\n", 0, pos) + 1, pos - (text.rfind("\n", 0, pos) + 1) + 1
        char = exc.character if isinstance(exc.character, int) else ord(exc.character or "\0")
        return f" at line {line}, column {column}", f"character U+{char:04X} is not allowed ({exc.reason})"
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        what = " ".join(part for part in (exc.context, exc.problem) if part) or str(exc)
        return where, " ".join(what.split())
    if isinstance(exc, yaml.YAMLError):
        return "", " ".join(str(exc).split())
    return "", " ".join(f"{type(exc).__name__}: {exc}".split())[:300]


def _parse_value(text: str) -> Any:
    try:
        return _load_yaml(text)
    except Exception:  # noqa: BLE001 - a value that is not YAML is the text itself
        return text


def apply_overrides(data: dict[str, Any], overrides: list[str], source: str = "--set") -> dict[str, Any]:
    """Apply ``key.path=value`` overrides (values parsed as YAML) to a copy of plain recipe data.

    Raises:
        RecipeError: when an override is not of the form ``key=value`` or walks through a non-mapping.
    """
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise RecipeError(f"override {show(item)} is not of the form key.path=value", "", source)
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise RecipeError(f"override {show(item)} has an empty key", "", source)
        node = data
        for i, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise RecipeError(f"cannot set {show(key)}: {'.'.join(parts[:i + 1])} is {show(child)}, not a mapping",
                                  key, source)
            node = child
        node[parts[-1]] = _parse_value(text)
    return data


# A recipe or study file is a small text file; a larger one is read no further (a device, a wrong file).
MAX_FILE_BYTES = 16 << 20

_MAGIC = ((b"\xff\xfe\x00\x00", "UTF-32 text"), (b"\x00\x00\xfe\xff", "UTF-32 text"), (b"\xff\xfe", "UTF-16 text"),
          (b"\xfe\xff", "UTF-16 text"), (b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"),
          (b"\x1f\x8b", "gzip data"), (b"PK\x03\x04", "a zip archive"))


def _decode(raw: bytes, src: str) -> str:
    """``raw`` as text, or a RecipeError saying that the file is not UTF-8 text and where the first bad byte is."""
    looks = next((f" (it looks like {what}{'; save it as UTF-8' if 'text' in what else ''})"
                  for magic, what in _MAGIC if raw.startswith(magic)), "")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RecipeError(f"not a UTF-8 text (YAML) file{looks}: byte 0x{raw[exc.start]:02x} at byte offset "
                          f"{exc.start} is not UTF-8", "", src) from None
    nul = raw.find(b"\0")
    if nul >= 0:
        raise RecipeError(f"not a UTF-8 text (YAML) file{looks}: a NUL byte at byte offset {nul}", "", src)
    return text


def read_recipe_file(path: str | Path, what: str = "recipe") -> dict[str, Any]:
    """Read a recipe file (or another YAML file of domadapt's, a study: ``what``) into plain data.

    Raises:
        RecipeError: naming the file, in one line, when it is missing or unreadable, not UTF-8 text, not YAML
            (with the line and column), nested too deeply, or not a mapping.
    """
    path = Path(path)
    src = str(path)
    try:
        with path.open("rb") as f:
            size = os.fstat(f.fileno()).st_size  # a device or a pipe says 0: read it up to the limit
            raw = b"" if size > MAX_FILE_BYTES else f.read(size + 1 if size else MAX_FILE_BYTES + 1)
    except (OSError, ValueError) as exc:  # ValueError: a path with a NUL character
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise RecipeError(f"cannot read {what}: {reason}", "", src) from None
    if size > MAX_FILE_BYTES or len(raw) > MAX_FILE_BYTES:
        raise RecipeError(f"larger than {MAX_FILE_BYTES >> 20} MiB; a {what} file is a small YAML text file", "", src)
    text = _decode(raw, src)
    try:
        data = _load_yaml(text)
    except Exception as exc:  # noqa: BLE001 - whatever the text is, it is one error naming the file
        where, problem = _yaml_problem(exc, text)
        raise RecipeError(f"not valid YAML{where}: {problem}", "", src) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise RecipeError(f"a {what} must be a mapping, got {type(data).__name__}", "", src)
    check_plain_data(data, "", src)
    return data


def load_recipe(path: str | Path, overrides: list[str] | None = None) -> Recipe:
    """Read, override and validate a recipe file."""
    data = apply_overrides(read_recipe_file(path), overrides or [])
    return parse_recipe(data, source=str(path))


def dump_recipe(recipe: Recipe) -> str:
    """The resolved recipe as YAML: every default filled in, loadable again with :func:`load_recipe`."""
    return yaml.safe_dump(recipe.to_dict(), sort_keys=False)

