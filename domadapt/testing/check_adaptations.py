"""``check_adaptation``: the conformance check of a head adaptation method (its contracts are listed in
:mod:`domadapt.testing.conformance`)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Iterator

import torch
from torch import nn

from .check_common import ConformanceResult, _Check, _create, _example, _finite, _refuses_unknown_key, _workdir


class _SplitHead(nn.Module):
    """A tiny split head: ``features`` (conv, batch norm, ReLU, pool) and ``classifier`` (dropout, linear)."""

    def __init__(self, classes: int):
        super().__init__()
        self.features = nn.Sequential(nn.Conv2d(1, 4, 3, padding=1), nn.BatchNorm2d(4), nn.ReLU(),
                                      nn.AdaptiveAvgPool2d(2))
        self.classifier = nn.Sequential(nn.Flatten(), nn.Dropout(0.5), nn.Linear(16, classes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.classifier(self.features(x))


CLASSES, BATCH, SIZE, STEPS = 3, 8, 8, 6


def _batches(seed: int) -> Iterator[Any]:
    """Two epochs of three steps: class k brightens quadrant k; the target is the source flipped, shifted and
    rescaled (never labelled)."""
    from ..adaptation import HeadBatch

    g = torch.Generator().manual_seed(seed)
    for step in range(STEPS):
        y = torch.randint(0, CLASSES, (BATCH,), generator=g)
        x = -torch.ones(BATCH, 1, SIZE, SIZE)
        for i, k in enumerate(y.tolist()):
            r, c = (k // 2) * 4, (k % 2) * 4
            x[i, 0, r:r + 4, c:c + 4] = 1.0
        x = x + 0.1 * torch.randn(x.shape, generator=g)
        target = 0.5 * x.flip(0) + 0.3
        yield HeadBatch(x, y, target, step, STEPS, 1 + step * 2 // STEPS, g)


def _spec() -> Any:
    from ..adaptation import HeadSpec

    return HeadSpec.cross_entropy(CLASSES, task="conformance", lr=1e-2)


def check_adaptation(name: str, options: dict[str, Any] | None = None, *,
                     workdir: str | Path | None = None) -> ConformanceResult:
    """Checks the registered head adaptation method ``name`` (see :mod:`domadapt.testing.conformance`)."""
    from .. import registry
    from ..adaptation import HeadAdaptation, train_adapted_head
    from ..head_training import HeadTraining

    check = _Check("adaptation", name)
    cls = registry.load("adaptations", name)
    check.require(isinstance(cls, type) and issubclass(cls, HeadAdaptation),
                  f"it is {cls!r}, not a HeadAdaptation subclass")
    options = dict(options) if options is not None else _example(cls, _workdir(workdir))
    _refuses_unknown_key(check, lambda o: registry.create("adaptations", name, o), options, f"adaptations.{name}")

    def train(seed: int) -> tuple[Any, nn.Module, nn.Module, list[dict[str, float]], list[Any]]:
        method = _create(check, "adaptations", name, options)
        torch.manual_seed(seed)
        head = _SplitHead(CLASSES)
        batches = list(_batches(seed))
        with HeadTraining(f"{name} head", STEPS, "cpu", seed=seed) as run:
            net, history = train_adapted_head(run, method, head, _spec(), batches)
            groups = dict(run.optimizers)
        return method, head, net, history, [groups]

    method, head, net, history, [groups] = train(0)
    seen: dict[int, str] = {}
    for group, opt in groups.items():
        for pg in opt.param_groups:
            for p in pg["params"]:
                check.require(id(p) not in seen, f"a parameter is in optimiser groups {seen.get(id(p))!r} and "
                                                 f"{group!r}: it would be stepped twice")
                seen[id(p)] = group
    check.require(groups, "it made no optimiser group")
    check.passed(f"trains a split head through train_adapted_head; optimiser groups {sorted(groups)} are disjoint")
    x = next(_batches(9)).target
    check.require(isinstance(net, nn.Module) and not net.training, "its predictor is not a module in eval mode")
    with torch.no_grad():
        out = net(x)
    check.require(isinstance(out, torch.Tensor) and out.shape == (BATCH, CLASSES) and _finite(out),
                  f"its predictor gave {tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__}"
                  f" for a batch of {BATCH}, not finite ({BATCH}, {CLASSES}) logits")
    check.passed("its predictor gives finite (N, classes) logits in eval mode")
    source_net = method.source_predictor(head)
    source_net.eval()
    with torch.no_grad():
        source_out = source_net(next(_batches(9)).source)
    check.require(isinstance(source_out, torch.Tensor) and source_out.shape == (BATCH, CLASSES)
                  and _finite(source_out),
                  f"its source_predictor gave "
                  f"{tuple(source_out.shape) if isinstance(source_out, torch.Tensor) else type(source_out).__name__}"
                  f" for a batch of {BATCH} source images, not finite ({BATCH}, {CLASSES}) logits")
    check.passed("its source_predictor gives finite (N, classes) logits")
    check.require([h.get("epoch") for h in history] == [1, 2] and
                  all(isinstance(v, float) and v == v for h in history for k, v in h.items() if k != "epoch"),
                  f"its per-epoch logs are {history!r}, not one dict of finite floats per epoch (1, 2)")
    check.passed("its logged figures are floats, averaged per epoch")
    _, _, net2, history2, _ = train(0)
    with torch.no_grad():
        check.require(torch.equal(net2(x), out) and history2 == history,
                      "the same seed gave a different predictor or different logs")
    check.passed("the same seed gives the same head and logs (in a fresh instance)")
    state = method.state_dict()
    again = copy.deepcopy(method)
    again.load_state_dict(state)
    check.require(all(torch.equal(a, b) for a, b in zip(state.values(), again.state_dict().values())),
                  "its state_dict does not round-trip")
    check.passed("its state survives a state_dict round trip")
    return check.result
