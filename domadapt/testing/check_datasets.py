"""``check_dataset``: the conformance check of a dataset (its contracts are listed in
:mod:`domadapt.testing.conformance`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from .check_common import ConformanceResult, _Check, _create, _example, _finite, _refuses_unknown_key, _same, _workdir

_NO_SUCH = "conformance-no-such-split"


def check_dataset(name: str, options: dict[str, Any] | None = None, *, workdir: str | Path | None = None,
                  splits: tuple[str, ...] | None = None, items: int = 3) -> ConformanceResult:
    """Checks the registered dataset ``name`` on ``splits`` (default: all it declares; see
    :mod:`domadapt.testing.conformance`). ``items`` items of each split are looked at: the first, the last and the
    middle one."""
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
    return check.result
