"""``check_method``: the conformance check of a method (its contracts are listed in
:mod:`domadapt.testing.conformance`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from ..data.transforms import size_hw
from .check_common import (_INPUTS, ConformanceResult, _Check, _create, _example, _finite, _grad_nets, _input_batch,
                           _nets, _refuses_unknown_key, _same, _tiny_recipe, _weights_only_round_trip, _workdir,
                           _zero_grads)


def check_method(name: str, options: dict[str, Any] | None = None, *, workdir: str | Path | None = None,
                 channels: int = 3, image_size: int | None = None, batch: int = 2) -> ConformanceResult:
    """Checks the registered method ``name`` (see :mod:`domadapt.testing.conformance`) on ``batch`` random images of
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
    return check.result
