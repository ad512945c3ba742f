"""The conformance kit: one call per extension point that checks a plugin against domadapt's contracts.

``check_method``, ``check_loss``, ``check_dataset``, ``check_task`` and ``check_transform`` each build the plugin
from a tiny configuration, run it on tiny data and check what the engine relies on. A check that fails raises
:class:`ConformanceError` (an ``AssertionError``, so pytest shows it as a failed test) naming the plugin and what
went wrong; one that passes returns a :class:`ConformanceReport` listing what it checked.

The tiny configuration is, in order: the ``options`` passed to the check, else the plugin's
``conformance_example(workdir)`` classmethod (a task's ``conformance_recipe(workdir)``), else the plugin's
defaults. ``workdir`` is an empty folder for files the example writes (a data source's tiny copy of its published
layout); pytest's ``tmp_path`` is the natural one, and a fresh temporary folder is used when none is given.

What each check covers:

* every kind: the plugin is created through :func:`domadapt.registry.create`, the recipe's own config builder,
  and an unknown option is a :class:`~domadapt.errors.RecipeError` at its key path;
* ``check_transform``: a (C, H, W) image in [0, 1] comes back (C, H', W'), float32, in [0, 1], for C = 1 and 3
  and a non-square input; the input is not modified; the same seed gives the same output; no global random state
  (torch, Python, NumPy) is touched;
* ``check_dataset``: a description; ``num_classes`` and ``class_names`` agree; every split loads, is not empty,
  and its items are ``(image, target)`` with a floating (C, H, W) image in [0, 1] and a target that is a class id
  (within ``num_classes``, or -1), a tensor or a dict; ``target(i)``, where offered, equals the item's target;
  loading twice gives the same items; an unknown split is an error that names it;
* ``check_method``: the smallest usual image size its ``check_data`` accepts is found; seeded construction is
  deterministic; generator and discriminator nets are disjoint and own every trainable parameter; the context is
  lazy (no net runs before a tensor is read); every tensor of ``produces()`` is finite; gradients of the context
  tensors reach every generator net and no discriminator net; ``encode`` returns (N, ``encoded_channels()``, h, w)
  within the declared ``output_range``; ``visuals`` rows are image batches; the state dict survives a
  weights-only save and load into a differently seeded instance;
* ``check_loss``: a tiny recipe with a method that produces what the loss needs (the first registered one, or
  the one named) is accepted; the loss reads only the context tensors it declares; its terms are finite scalars;
  with the discriminators frozen (as in the generator step) its gradient reaches the generators and not the
  discriminators; its discriminator terms (``uses_discriminators``) train the discriminators only; it is
  deterministic under a seed; its extra state survives a weights-only checkpoint round trip; and a tiny run
  interrupted and resumed ends exactly where the uninterrupted run does;
* ``check_task``: its tiny recipe is accepted and an unknown ``task`` option is refused at its key path; a tiny
  ``fit`` gives a :class:`~domadapt.tasks.TaskResult` whose rows are numbers, which ``metrics.json`` holds and
  which survives ``to_dict`` / ``from_dict``; its table renders; running the task again with the same seed gives
  the same rows; its report sections hold captioned PNG figures.
"""

from __future__ import annotations

import copy
import dataclasses
import io
import json
import math
import random
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from ..data.transforms import size_hw

__all__ = ["ConformanceError", "ConformanceReport", "check_method", "check_loss", "check_dataset", "check_task",
           "check_transform", "UNKNOWN_KEY", "IMAGE_SIZES"]

# The option every check adds to a plugin's config to see it refused at its key path.
UNKNOWN_KEY = "conformance_unknown_key"
# Image sizes tried, smallest first, when a method's check is not given one (its ``check_data`` decides).
IMAGE_SIZES = (16, 28, 32, 64, 128, 256)
_NO_SUCH = "conformance-no-such-split"
_INPUTS = ("x_a", "x_b")


class ConformanceError(AssertionError):
    """A plugin broke one of domadapt's contracts; the message names the plugin and the contract."""


@dataclass
class ConformanceReport:
    """What a check verified: ``kind`` and ``name`` of the plugin and one line per contract checked."""

    kind: str
    name: str
    checked: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        return f"{self.kind} {self.name!r}: {len(self.checked)} checks passed\n" + "\n".join(
            f"  - {line}" for line in self.checked)


class _Check:
    def __init__(self, kind: str, name: str):
        self.report = ConformanceReport(kind, name)

    def fail(self, message: str) -> None:
        raise ConformanceError(f"{self.report.kind} {self.report.name!r}: {message}")

    def require(self, condition: Any, message: str) -> None:
        if not condition:
            self.fail(message)

    def passed(self, what: str) -> None:
        self.report.checked.append(what)


# ---------------------------------------------------------------------------------------------------------- helpers


def _workdir(workdir: str | Path | None) -> Path:
    if workdir is None:
        return Path(tempfile.mkdtemp(prefix="domadapt-conformance-"))
    path = Path(workdir)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _example(obj: Any, workdir: Path, hook: str = "conformance_example") -> dict[str, Any]:
    make = getattr(obj, hook, None)
    return copy.deepcopy(dict(make(workdir))) if callable(make) else {}


def _rng_states() -> tuple[Any, ...]:
    return torch.random.get_rng_state(), random.getstate(), np.random.get_state()


def _same_rng(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    return (torch.equal(a[0], b[0]) and a[1] == b[1] and a[2][0] == b[2][0] and np.array_equal(a[2][1], b[2][1])
            and a[2][2:] == b[2][2:])


def _same(a: Any, b: Any) -> bool:
    """Deep equality of plain data and tensors (NaN equals NaN)."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.shape == b.shape
                and a.dtype == b.dtype and torch.equal(torch.nan_to_num(a), torch.nan_to_num(b))
                and torch.equal(a.isnan() if a.is_floating_point() else a == a,
                                b.isnan() if b.is_floating_point() else b == b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=np.asarray(a).dtype.kind == "f")
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _weights_only_round_trip(state: Any) -> Any:
    buffer = io.BytesIO()
    torch.save(state, buffer)
    buffer.seek(0)
    return torch.load(buffer, map_location="cpu", weights_only=True)


def _refuses_unknown_key(check: _Check, build: Callable[[dict[str, Any]], Any], options: dict[str, Any],
                         where: str) -> None:
    from ..errors import DomadaptError, RecipeError

    try:
        build({**options, UNKNOWN_KEY: 1})
    except RecipeError as exc:
        check.require(str(exc.path or "").endswith(UNKNOWN_KEY) or UNKNOWN_KEY in exc.message,
                      f"an unknown option was refused at {exc.path!r} without naming it ({where}.{UNKNOWN_KEY})")
    except DomadaptError as exc:
        check.require(UNKNOWN_KEY in str(exc), f"an unknown option was refused without naming it: {exc}")
    except Exception as exc:  # noqa: BLE001 - the contract is a DomadaptError
        check.fail(f"an unknown option raised {type(exc).__name__}: {exc}, not a DomadaptError naming the key")
    else:
        check.fail(f"an unknown option {UNKNOWN_KEY!r} was accepted; options are a Config dataclass, checked by "
                   "the recipe's builder")
    check.passed(f"an unknown option is refused, named ({where}.{UNKNOWN_KEY})")


def _create(check: _Check, kind: str, name: str, options: dict[str, Any], **extra: Any) -> Any:
    from .. import registry
    from ..errors import DomadaptError

    try:
        return registry.create(kind, name, options, **extra)
    except DomadaptError as exc:
        check.fail(f"cannot be created from its tiny options {options!r}: {exc}")


def _finite(t: torch.Tensor) -> bool:
    return bool(torch.isfinite(t.detach().float()).all())


def _input_batch(seed: int, batch: int, channels: int, size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    shape = (batch, channels, *size)
    return torch.rand(shape, generator=g) * 2 - 1, torch.rand(shape, generator=g) * 2 - 1


def _recipe_data(method: str, method_options: dict[str, Any], size: int, channels: int,
                 losses: dict[str, Any] | None = None, seed: int = 0) -> dict[str, Any]:
    from . import tiny_recipe_data

    shapes = {"name": "synthetic_shapes", "size": size, "count": 8, "channels": channels}
    return tiny_recipe_data(
        seed=seed,
        data={"source": {**shapes, "domain": "A"}, "target": {**shapes, "domain": "B"}, "image_size": size,
              "load_size": size, "flip": False, "channels": channels},
        method={"name": method, **method_options}, losses=losses or {},
        train={"epochs": 2, "decay_epochs": 1, "batch_size": 2, "steps_per_epoch": 2, "device": "cpu",
               "checkpoint_every": 2, "sample_every": 0, "log_every": 1, "report": False})


def _tiny_recipe(check: _Check, method: str, method_options: dict[str, Any], channels: int,
                 image_size: int | None, losses: dict[str, Any] | None = None) -> Any:
    """The recipe of the smallest usual size the method accepts (``image_size`` when given)."""
    from ..errors import RecipeError
    from ..recipe import parse_recipe

    problems = []
    for size in (image_size,) if image_size else IMAGE_SIZES:
        try:
            return parse_recipe(_recipe_data(method, method_options, size, channels, losses))
        except RecipeError as exc:
            if exc.path and not str(exc.path).startswith(("data", "method")):
                check.fail(f"its tiny recipe is refused: {exc}")
            problems.append(f"{size}: {exc}")
    check.fail(f"method {method!r} with options {method_options!r} accepts none of the image sizes tried "
               f"({'; '.join(problems)})")


def _nets(check: _Check, method: nn.Module) -> tuple[dict[str, nn.Module], dict[str, nn.Module]]:
    gen, disc = method.generator_nets(), method.discriminator_nets()
    for what, nets in (("generator_nets", gen), ("discriminator_nets", disc)):
        check.require(isinstance(nets, dict) and all(isinstance(m, nn.Module) for m in nets.values()),
                      f"{what}() must return a dict of nn.Module, got {nets!r}")
    return gen, disc


def _grad_nets(nets: dict[str, nn.Module]) -> list[str]:
    """The nets with at least one parameter whose gradient is not zero."""
    return [n for n, m in nets.items()
            if any(p.grad is not None and bool(p.grad.ne(0).any()) for p in m.parameters())]


def _zero_grads(module: nn.Module) -> None:
    for p in module.parameters():
        p.grad = None


# ---------------------------------------------------------------------------------------------------------- checks


def check_transform(name: str, options: dict[str, Any] | None = None, *,
                    workdir: str | Path | None = None) -> ConformanceReport:
    """Checks the registered augmentation transform ``name`` (see the module docstring)."""
    from .. import registry

    check = _Check("transform", name)
    cls = registry.load("transforms", name)
    options = dict(options) if options is not None else _example(cls, _workdir(workdir))
    transform = _create(check, "transforms", name, options)
    _refuses_unknown_key(check, lambda o: registry.create("transforms", name, o), options, f"transforms.{name}")
    size = (16, 16)
    for channels in (1, 3):
        x = torch.rand(channels, 20, 24, generator=torch.Generator().manual_seed(channels))
        before, states = x.clone(), _rng_states()
        y = transform(x, torch.Generator().manual_seed(7), size)
        check.require(_same_rng(states, _rng_states()),
                      "it touched the global random state (torch, Python or NumPy); draw from the generator given")
        check.require(torch.equal(x, before), "it modified its input image in place")
        check.require(isinstance(y, torch.Tensor) and y.ndim == 3 and y.shape[0] == channels,
                      f"a ({channels}, 20, 24) image came back as "
                      f"{tuple(y.shape) if isinstance(y, torch.Tensor) else type(y).__name__}, not ({channels}, H, W)")
        check.require(y.dtype == torch.float32, f"it returned {y.dtype}, not float32")
        check.require(_finite(y) and float(y.min()) >= 0.0 and float(y.max()) <= 1.0,
                      f"its output is not in [0, 1] (min {float(y.min()):.4g}, max {float(y.max()):.4g})")
        again = _create(check, "transforms", name, options)(x, torch.Generator().manual_seed(7), size)
        check.require(torch.equal(y, again), "the same image and seed gave different outputs")
    check.passed("(C, H, W) float32 in [0, 1] back for C = 1 and 3 from a non-square image")
    check.passed("the input is left as it was; no global random state is touched")
    check.passed("the same seed gives the same output (in a fresh instance too)")
    return check.report


def check_dataset(name: str, options: dict[str, Any] | None = None, *, workdir: str | Path | None = None,
                  splits: tuple[str, ...] | None = None, items: int = 3) -> ConformanceReport:
    """Checks the registered data source ``name`` on ``splits`` (default: all it declares; see the module
    docstring). ``items`` items of each split are looked at: the first, the last and the middle one."""
    from .. import registry

    check = _Check("dataset", name)
    cls = registry.load("datasets", name)
    options = dict(options) if options is not None else _example(cls, _workdir(workdir))
    source = _create(check, "datasets", name, options)
    _refuses_unknown_key(check, lambda o: registry.create("datasets", name, o), options, f"datasets.{name}")
    check.require(isinstance(source.description, str) and source.description.strip(),
                  "it has no description (a stand-in or synthetic source says so there)")
    n_cls, names = source.num_classes, source.class_names
    check.require(n_cls is None or (isinstance(n_cls, int) and n_cls >= 1), f"num_classes {n_cls!r} is not >= 1")
    if names is not None:
        check.require(all(isinstance(s, str) for s in names), f"class_names {names!r} are not all strings")
        check.require(n_cls is None or len(names) == n_cls,
                      f"{len(names)} class_names for num_classes = {n_cls}")
    check.passed("a description; num_classes and class_names agree")
    splits = tuple(splits or source.splits)
    check.require(splits and all(isinstance(s, str) for s in splits), f"splits {splits!r} are not names")
    for split in splits:
        dataset = source.load(split)
        n = len(dataset)
        check.require(n > 0, f"split {split!r} is empty")
        again = _create(check, "datasets", name, options).load(split)
        check.require(len(again) == n, f"split {split!r} has {n} items, then {len(again)} when loaded again")
        for i in sorted({0, n // 2, n - 1})[:items]:
            item = dataset[i]
            check.require(isinstance(item, (tuple, list)) and len(item) == 2,
                          f"item {i} of {split!r} is {type(item).__name__}, not (image, target)")
            image, target = item
            where = f"item {i} of {split!r}"
            check.require(isinstance(image, torch.Tensor) and image.ndim == 3 and image.is_floating_point(),
                          f"{where}: the image is not a floating (C, H, W) tensor")
            check.require(_finite(image) and float(image.min()) >= 0.0 and float(image.max()) <= 1.0,
                          f"{where}: the image is not in [0, 1] (min {float(image.min()):.4g}, max "
                          f"{float(image.max()):.4g}); read images by their mode (domadapt.plugin.read_image)")
            check.require(isinstance(target, (int, torch.Tensor, dict)) and not isinstance(target, bool),
                          f"{where}: the target is a {type(target).__name__}, not a class id, a tensor or a dict")
            if isinstance(target, int) and n_cls is not None:
                check.require(-1 <= target < n_cls, f"{where}: class id {target} is outside [-1, {n_cls})")
            if hasattr(dataset, "target"):
                check.require(_same(dataset.target(i), target), f"{where}: target({i}) differs from the item's")
            check.require(_same(again[i], item), f"{where} differs when the split is loaded again")
    check.passed(f"splits {', '.join(splits)} load, are not empty and give (image in [0, 1], target) items")
    check.passed("target(i) agrees with the items; loading again gives the same items")
    try:
        source.load(_NO_SUCH)
    except Exception as exc:  # noqa: BLE001 - any error that names the split
        check.require(_NO_SUCH in str(exc), f"an unknown split raised {type(exc).__name__} without naming it: {exc}")
    else:
        check.fail(f"an unknown split {_NO_SUCH!r} loaded; use domadapt.plugin.check_split")
    check.passed("an unknown split is an error that names it")
    return check.report


def check_method(name: str, options: dict[str, Any] | None = None, *, workdir: str | Path | None = None,
                 channels: int = 3, image_size: int | None = None, batch: int = 2) -> ConformanceReport:
    """Checks the registered method ``name`` (see the module docstring) on ``batch`` random images of
    ``channels`` channels at ``image_size`` (default: the smallest of :data:`IMAGE_SIZES` it accepts)."""
    from .. import registry
    from ..methods.base import NONNEGATIVE, UNBOUNDED, VisualRow, check_value_range
    from ..train.trainer import build_method
    from ..train.visuals import to_unit_range

    check = _Check("method", name)
    cls = registry.load("methods", name)
    options = dict(options) if options is not None else _example(cls, _workdir(workdir))
    _create(check, "methods", name, options, channels=channels)
    _refuses_unknown_key(check, lambda o: registry.create("methods", name, o, channels=channels), options,
                         f"methods.{name}")
    lo, hi = cls.domain_count
    check.require(isinstance(lo, int) and lo >= 1 and (hi is None or hi >= lo),
                  f"domain_count {cls.domain_count!r} is not (at least, at most)")
    check.require(lo <= 2 and (hi is None or hi >= 2), "the kit checks methods on two domains")
    recipe = _tiny_recipe(check, name, options, channels, image_size)
    size = size_hw(recipe.data.image_size)
    method = build_method(recipe)
    twin = build_method(recipe)
    check.require(_same(method.state_dict(), twin.state_dict()), "two builds with the same seed differ")
    check.passed(f"built at {size[0]}x{size[1]}; seeded construction is deterministic")

    gen, disc = _nets(check, method)
    check.require(not set(gen) & set(disc), f"nets {sorted(set(gen) & set(disc))} are both generator and "
                                            "discriminator nets")
    owned = {id(p) for m in (*gen.values(), *disc.values()) for p in m.parameters()}
    orphans = [n for n, p in method.named_parameters() if p.requires_grad and id(p) not in owned]
    if method.trainable:
        check.require(not orphans, f"trainable parameters {orphans[:5]} belong to no generator or discriminator "
                                   "net, so no optimiser trains them")
    check.passed("generator and discriminator nets are disjoint and own every trainable parameter")

    produces = cls.produces()
    check.require(all(isinstance(t, str) for t in produces) and set(_INPUTS) <= set(produces),
                  f"produces() {produces!r} must name its tensors, x_a and x_b included")
    x_a, x_b = _input_batch(0, batch, channels, size)
    calls = []
    hooks = [m.register_forward_hook(lambda *_: calls.append(1)) for m in gen.values()]
    method.train()
    ctx = method.context(x_a, x_b, recipe.domain_names[:2])
    check.require(not calls, "making the context ran a net; context tensors are computed when first read")
    for hook in hooks:
        hook.remove()
    check.passed("the context is lazy")
    values = {}
    for tensor in produces:
        value = getattr(ctx, tensor)
        check.require(isinstance(value, torch.Tensor), f"context tensor {tensor!r} is a {type(value).__name__}")
        check.require(_finite(value), f"context tensor {tensor!r} has values that are not finite")
        values[tensor] = value
    check.passed(f"every produced tensor is finite: {', '.join(produces)}")
    if method.trainable:
        graph = [v.float().mean() for v in values.values() if v.requires_grad]
        check.require(graph, "no context tensor depends on a generator net")
        torch.stack(graph).sum().backward()
        reached = _grad_nets(gen)
        check.require(set(reached) == set(gen), f"generator nets {sorted(set(gen) - set(reached))} get no gradient "
                                                "from any context tensor")
        check.require(not _grad_nets(disc), f"discriminator nets {_grad_nets(disc)} get gradient from the context "
                                            "tensors; the losses run the discriminators, not the context")
        _zero_grads(method)
        check.passed("the context's gradients reach every generator net and no discriminator net")

    rows = method.visuals(ctx)
    check.require(isinstance(rows, list) and rows, "visuals() returned no rows")
    for i, row in enumerate(rows):
        images = row.images if isinstance(row, VisualRow) else row
        check.require(isinstance(images, torch.Tensor) and images.ndim == 4 and images.shape[1] in (1, 3),
                      f"visuals row {i} is not an (N, 1 or 3, H, W) batch")
        shown = to_unit_range(images.detach(), row.value_range if isinstance(row, VisualRow) else None)
        check.require(_finite(shown) and float(shown.min()) >= 0 and float(shown.max()) <= 1,
                      f"visuals row {i} does not map into [0, 1]")
    check.passed(f"visuals() gives {len(rows)} image rows")

    value_range = check_value_range(cls.output_range)
    check.require(value_range is not None, "output_range is not declared (MODEL_RANGE, NONNEGATIVE or UNBOUNDED)")
    method.eval()
    with torch.no_grad():
        encoded = {}
        for domain in recipe.domain_names:
            z = method.encode(x_a, domain)
            check.require(isinstance(z, torch.Tensor) and z.ndim == 4 and z.shape[0] == batch
                          and z.shape[1] == method.encoded_channels(),
                          f"encode(x, {domain!r}) gave {tuple(z.shape)}, not (N={batch}, "
                          f"encoded_channels()={method.encoded_channels()}, h, w)")
            check.require(_finite(z), f"encode(x, {domain!r}) has values that are not finite")
            if value_range == NONNEGATIVE:
                check.require(float(z.min()) >= -1e-6, f"encode(x, {domain!r}) is negative; output_range says "
                                                       "nonnegative")
            elif value_range != UNBOUNDED:
                low, high = value_range
                check.require(float(z.min()) >= low - 1e-4 and float(z.max()) <= high + 1e-4,
                              f"encode(x, {domain!r}) spans [{float(z.min()):.4g}, {float(z.max()):.4g}], outside "
                              f"its output_range {value_range}")
            encoded[domain] = z
        towards = method.encode_towards(x_a, recipe.domain_names[0], recipe.domain_names[1])
        check.require(isinstance(towards, torch.Tensor) and towards.shape[0] == batch,
                      "encode_towards() did not return a batch")
    check.passed(f"encode() gives (N, {method.encoded_channels()}, h, w) within output_range {value_range}")

    state = _weights_only_round_trip(method.state_dict())
    other = build_method(dataclasses.replace(recipe, seed=recipe.seed + 1))
    other.load_state_dict(state)
    other.eval()
    with torch.no_grad():
        for domain, z in encoded.items():
            check.require(_same(other.encode(x_a, domain), z),
                          f"after a state-dict round trip encode(x, {domain!r}) differs")
    check.passed("the state dict loads weights-only into a differently seeded instance and encodes the same")
    return check.report


class _DeclaredOnly:
    """A context that lets a loss read only the tensors it declares (plus the method, the domains and the
    discriminators)."""

    def __init__(self, ctx: Any, needs: tuple[str, ...], check: _Check):
        self._ctx, self._allowed, self._check = ctx, set(needs) | {"method", "domains", "discriminators"}, check

    def __getattr__(self, item: str) -> Any:
        if item.startswith("__"):
            raise AttributeError(item)
        if item not in self._allowed:
            self._check.fail(f"it read context tensor {item!r}, which it does not declare in needs "
                             f"{tuple(sorted(self._allowed - {'method', 'domains', 'discriminators'}))}")
        return getattr(self._ctx, item)


def _pick_method(check: _Check, needs: tuple[str, ...]) -> str:
    from .. import registry

    for candidate in sorted(registry.list_names("methods"), key=lambda n: (n not in ("mdi", "cyclegan", "fdn"), n)):
        cls = registry.load("methods", candidate)
        if cls.trainable and set(needs) <= set(cls.produces()):
            return candidate
    check.fail(f"no registered method produces all of {needs}; name one with method=")


def _terms(check: _Check, terms: Any, what: str) -> dict[str, torch.Tensor]:
    check.require(isinstance(terms, dict) and all(isinstance(k, str) for k in terms),
                  f"{what} returned {type(terms).__name__}, not a dict of named terms")
    for key, value in terms.items():
        check.require(isinstance(value, torch.Tensor) and value.numel() == 1 and value.is_floating_point(),
                      f"{what} term {key!r} is not a floating scalar tensor")
        if not _finite(value):
            check.fail(f"{what} term {key!r} is not finite ({float(value.detach())})")
    return terms


def check_loss(name: str, options: dict[str, Any] | None = None, *, method: str | None = None,
               method_options: dict[str, Any] | None = None, workdir: str | Path | None = None,
               channels: int = 3, image_size: int | None = None) -> ConformanceReport:
    """Checks the registered constraint loss ``name`` (see the module docstring) under ``method`` (default: the
    first registered method that produces what it needs) with ``method_options`` (default: the method's
    ``conformance_example``)."""
    from .. import registry
    from ..rundir import RunDir, prepare_run_dir
    from ..train.checkpoint import load_checkpoint
    from ..train.trainer import Trainer, build_losses, build_method

    check = _Check("loss", name)
    wd = _workdir(workdir)
    cls = registry.load("losses", name)
    options = dict(options) if options is not None else _example(cls, wd)
    loss = _create(check, "losses", name, options)
    _refuses_unknown_key(check, lambda o: registry.create("losses", name, o), options, f"losses.{name}")
    needs = tuple(cls.needs_for(loss.config))
    check.require(all(isinstance(t, str) for t in needs), f"needs {needs!r} are not tensor names")
    method_name = method or _pick_method(check, needs)
    method_cls = registry.load("methods", method_name)
    if method_options is None:
        method_options = _example(method_cls, wd)
    recipe = _tiny_recipe(check, method_name, method_options, channels, image_size,
                          losses={name: {"weight": 1.0, **options}})
    check.passed(f"a recipe with method {method_name!r} accepts it (needs {', '.join(needs) or 'nothing'})")
    size = size_hw(recipe.data.image_size)

    def forward(seed: int) -> tuple[nn.Module, nn.Module, Any, dict[str, torch.Tensor]]:
        torch.manual_seed(seed)
        m = build_method(recipe).train()
        (_, _, l), = build_losses(recipe, "cpu")
        x_a, x_b = _input_batch(1, 2, channels, size)
        ctx = m.context(x_a, x_b, recipe.domain_names[:2])
        for p in (q for net in m.discriminator_nets().values() for q in net.parameters()):
            p.requires_grad_(False)  # as in the generator step
        torch.manual_seed(seed + 1)
        return m, l, ctx, _terms(check, l(_DeclaredOnly(ctx, needs, check)), "forward()")

    m, loss, ctx, terms = forward(0)
    check.require(terms, "forward() returned no terms")
    check.passed(f"it reads only what it declares; terms {', '.join(terms)} are finite scalars")
    gen, disc = _nets(check, m)
    total = torch.stack([v.float().reshape(()) for v in terms.values()]).sum()
    uses_nets = set(needs) - set(_INPUTS)
    if uses_nets and m.trainable:
        check.require(total.requires_grad, "its terms carry no gradient, though it reads generated tensors")
        total.backward()
        check.require(_grad_nets(gen) or any(p.grad is not None for p in loss.parameters()),
                      "its gradient reaches no generator net")
        check.require(not _grad_nets(disc), f"with the discriminators frozen it still sends gradient into "
                                            f"{_grad_nets(disc)}")
        check.passed(f"its gradient reaches generator nets {', '.join(_grad_nets(gen))} and no discriminator")
    _zero_grads(m)
    for p in (q for net in disc.values() for q in net.parameters()):
        p.requires_grad_(True)
    # A fresh context of the same inputs: the generator's backward above has freed the first one's graph.
    fresh_ctx = m.context(ctx.x_a, ctx.x_b, ctx.domains)
    d_terms = _terms(check, loss.discriminator_loss(_DeclaredOnly(fresh_ctx, needs, check)), "discriminator_loss()")
    if cls.uses_discriminators:
        check.require(d_terms, "uses_discriminators is set but discriminator_loss() returned no terms")
        torch.stack([v.float().reshape(()) for v in d_terms.values()]).sum().backward()
        check.require(_grad_nets(disc), "its discriminator terms train no discriminator net")
        check.require(not _grad_nets(gen), f"its discriminator terms send gradient into generator nets "
                                           f"{_grad_nets(gen)}; detach the generated images")
        check.passed(f"discriminator terms {', '.join(d_terms)} train the discriminators only")
    else:
        check.require(not d_terms, f"discriminator_loss() returned terms {sorted(d_terms)} but "
                                   "uses_discriminators is not set")
    _zero_grads(m)

    _, _, _, again = forward(0)
    check.require(_same({k: v.detach() for k, v in terms.items()}, {k: v.detach() for k, v in again.items()}),
                  "the same seed gave different terms")
    check.passed("deterministic under a seed")
    extra = loss.extra_state_dict()
    check.require(isinstance(extra, dict), "extra_state_dict() is not a dict")
    try:
        restored = _weights_only_round_trip({"extra": extra, "state": loss.state_dict()})
    except Exception as exc:  # noqa: BLE001 - checkpoints are loaded weights-only
        check.fail(f"its state does not survive a weights-only checkpoint ({type(exc).__name__}: {exc})")
    (_, _, fresh), = build_losses(recipe, "cpu")
    fresh.load_state_dict(restored["state"])
    fresh.load_extra_state_dict(restored["extra"])
    check.require(_same(fresh.extra_state_dict(), extra), "its extra state differs after a checkpoint round trip")
    check.passed("its state survives a weights-only checkpoint round trip")

    if m.trainable:
        runs = {}
        for label, stops in (("full", [None]), ("resumed", [2, None])):
            run_dir = wd / f"loss-{name}-{label}"
            prepare_run_dir(run_dir, recipe)
            for i, stop in enumerate(stops):
                Trainer(recipe, run_dir, resume=i > 0, show_progress=False, stop_at_step=stop,
                        log=lambda *_: None).fit()
            runs[label] = load_checkpoint(RunDir(run_dir).last_checkpoint)
        for key in ("step", "method", "losses", "loss_params", "opt_g", "opt_d"):
            check.require(_same(runs["full"].get(key), runs["resumed"].get(key)),
                          f"a run interrupted at step 2 and resumed ends with a different {key!r} than the "
                          "uninterrupted run")
        check.passed("a run interrupted and resumed ends exactly where the uninterrupted run does")
    return check.report


def check_task(name: str, options: dict[str, Any] | None = None, *, workdir: str | Path | None = None,
               recipe: dict[str, Any] | None = None) -> ConformanceReport:
    """Checks the registered task ``name`` (see the module docstring) by fitting ``recipe`` (plain recipe data;
    default: the task's ``conformance_recipe(workdir)``, else a tiny identity recipe on ``synthetic_shapes``) with
    the task section set to ``name`` and ``options``."""
    from rich.console import Console

    from .. import registry
    from ..api import fit, run_task
    from ..errors import DomadaptError
    from ..recipe import parse_recipe
    from ..tasks import ReportSection, TaskResult
    from . import report_figure_size, saved_task_result, tiny_recipe_data

    check = _Check("task", name)
    wd = _workdir(workdir)
    cls = registry.load("tasks", name)
    if recipe is None:
        recipe = _example(cls, wd, "conformance_recipe") or tiny_recipe_data(
            method={"name": "identity"}, losses={}, train={"device": "cpu", "epochs": 1, "decay_epochs": 0})
    data = copy.deepcopy(recipe)
    task_options = dict(options) if options is not None else {
        k: v for k, v in (data.get("task") or {}).items() if k != "name"}
    data["task"] = {"name": name, **task_options}
    data.setdefault("train", {})["report"] = False

    def parse(opts: dict[str, Any]) -> Any:
        return parse_recipe({**data, "task": {"name": name, **opts}})

    try:
        parsed = parse(task_options)
    except DomadaptError as exc:
        check.fail(f"its tiny recipe is refused: {exc}")
    _refuses_unknown_key(check, parse, task_options, "task")
    try:
        fitted = fit(parsed, wd / f"task-{name}", show_progress=False, log=lambda *_: None)
    except DomadaptError as exc:
        check.fail(f"a tiny fit failed: {exc}")
    result = fitted.task
    check.require(isinstance(result, TaskResult), f"run() returned {type(result).__name__}, not a TaskResult")
    check.require(isinstance(result.rows, dict) and result.rows, "its result has no rows")
    for row, metrics in result.rows.items():
        check.require(isinstance(row, str) and isinstance(metrics, dict) and metrics,
                      f"row {row!r} is not a name with a mapping of metrics")
        for metric, value in metrics.items():
            check.require(isinstance(value, (int, float)) and not isinstance(value, bool)
                          and not math.isinf(float(value)),
                          f"row {row!r} metric {metric!r} is {value!r}, not a finite number (or NaN)")
    try:
        text = json.dumps(result.to_dict(), default=float)
    except (TypeError, ValueError) as exc:
        check.fail(f"its result is not JSON-serialisable: {exc}")
    check.require(_same(TaskResult.from_dict(json.loads(text)).rows, result.rows),
                  "its rows change through to_dict / from_dict")
    check.require(_same(saved_task_result(fitted.run_dir).rows, result.rows), "metrics.json holds other rows")
    Console(file=io.StringIO(), width=80).print(result.table(parsed.method.name))
    check.passed(f"a tiny fit gives rows {', '.join(result.rows)} of numbers, in metrics.json, JSON round trip and "
                 "table")
    again_dir = wd / f"task-{name}-again"
    again_dir.mkdir()
    again = run_task(parsed, fitted.method, torch.device("cpu"), again_dir, log=lambda *_: None)
    check.require(_same(again.rows, result.rows), "running the task again with the same seed gave other rows")
    check.passed("running it again with the same seed gives the same rows")
    sections = cls(parsed.task.config).report_sections(result, fitted.run_dir)
    check.require(isinstance(sections, list) and all(isinstance(s, ReportSection) for s in sections),
                  "report_sections() must return a list of ReportSection")
    n_figures = 0
    for section in sections:
        for figure in section.figures:
            try:
                width, height = report_figure_size(figure)
            except (AssertionError, OSError, ValueError) as exc:
                check.fail(f"report figure {figure.caption!r} is not a captioned PNG: {exc}")
            check.require(width > 0 and height > 0, f"report figure {figure.caption!r} is empty")
            n_figures += 1
    check.passed(f"{len(sections)} report section(s) with {n_figures} captioned PNG figure(s)")
    return check.report
