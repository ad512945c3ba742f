"""``check_transform``: the conformance check of an augmentation transform (its contracts are listed in
:mod:`domadapt.testing.conformance`)."""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .check_common import ConformanceResult, _Check, _create, _example, _finite, _refuses_unknown_key, _workdir


def _rng_states() -> tuple[Any, ...]:
    return torch.random.get_rng_state(), random.getstate(), np.random.get_state()


def _same_rng(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    return (torch.equal(a[0], b[0]) and a[1] == b[1] and a[2][0] == b[2][0] and np.array_equal(a[2][1], b[2][1])
            and a[2][2:] == b[2][2:])


def check_transform(name: str, options: dict[str, Any] | None = None, *,
                    workdir: str | Path | None = None) -> ConformanceResult:
    """Checks the registered augmentation transform ``name`` (see :mod:`domadapt.testing.conformance`)."""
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
    return check.result
