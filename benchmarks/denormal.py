#!/usr/bin/env python
"""Subnormal weights on the CPU: FDN's colored-digit toy step (``recipes/fdn_toy_colored_mnist.yaml`` with the
reference's 64-channel place code: the mnist nets, batch 16, reconstruction + both code adversaries, one thread)
in pairs per second with a share of each weight tensor set to subnormal values (below float32's smallest normal
number, 1.2e-38), with ``torch.set_flush_denormal`` off and on (``train.flush_denormal``).

Weight decay shrinks weights that get no gradient towards zero, through the subnormal range: after 2,500 steps of
that recipe 3,732 of its 231,081 weights (1.6 %) were subnormal, and the trainer's step rate had fallen from about
400 pairs/s to 90. ``--checkpoint PATH`` times a real run's ``last.pt`` of that recipe (with
``--set method.place_channels=64``) instead of the synthetic shares. Usage:

  python benchmarks/denormal.py
  python benchmarks/denormal.py --checkpoint runs/fdn_toy_colored_mnist/checkpoints/last.pt
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from domadapt.recipe import load_recipe  # noqa: E402
from domadapt.train.checkpoint import load_checkpoint  # noqa: E402
from domadapt.train.trainer import GeneratorStep, build_losses, build_method  # noqa: E402

RECIPE = os.path.join(HERE, "..", "recipes", "fdn_toy_colored_mnist.yaml")
SMALLEST_NORMAL = torch.finfo(torch.float32).tiny


def _subnormal_share(method: torch.nn.Module) -> float:
    values = torch.cat([p.detach().flatten() for p in method.parameters()])
    return float(((values != 0) & (values.abs() < SMALLEST_NORMAL)).float().mean())


def _make_subnormal(method: torch.nn.Module, share: float, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in method.parameters():
            mask = torch.rand(p.shape, generator=g) < share
            p[mask] = SMALLEST_NORMAL * torch.rand(int(mask.sum()), generator=g).clamp_min(1e-3)


def _rate(step: GeneratorStep, x_a: torch.Tensor, x_b: torch.Tensor, steps: int) -> float:
    start = time.perf_counter()
    for _ in range(steps):
        total, _, _ = step(x_a, x_b)
        total.backward()
    return steps * x_a.shape[0] / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shares", type=float, nargs="+", default=[0.0, 0.016, 0.1])
    parser.add_argument("--checkpoint", help="a last.pt of recipes/fdn_toy_colored_mnist.yaml")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    from domadapt.hardware import cpu_summary

    print(f"cpu: {cpu_summary()}", flush=True)  # every figure below was measured on it
    torch.set_num_threads(1)
    # The reference's 64-channel place code (the recipe's 1,024-d one), as measured in benchmarks/README.md.
    recipe = load_recipe(RECIPE, ["method.place_channels=64"])
    losses = build_losses(recipe, "cpu")
    g = torch.Generator().manual_seed(0)
    x_a, x_b = (torch.rand(16, 3, 28, 28, generator=g) * 2 - 1 for _ in range(2))
    cases = []
    if args.checkpoint:
        method = build_method(recipe)
        method.load_state_dict(load_checkpoint(args.checkpoint)["method"])
        cases.append(("checkpoint", method))
    else:
        for share in args.shares:
            method = build_method(recipe)
            _make_subnormal(method, share)
            cases.append((f"{100 * share:.1f} % set", method))
    print(f"{'weights':>14} {'subnormal':>10} {'flush off':>14} {'flush on':>14} {'speed-up':>9}   (pairs/s, "
          f"median of {args.rounds} rounds of {args.steps} steps)")
    torch.set_flush_denormal(False)
    shares = [_subnormal_share(method) for _, method in cases]  # read while subnormals are still read as such
    for (label, method), share in zip(cases, shares):
        step = GeneratorStep(method.train(), losses)
        rates = {False: [], True: []}
        for _ in range(args.rounds):
            for flush in (False, True):  # interleaved, so drift in the machine's speed hits both alike
                torch.set_flush_denormal(flush)
                _rate(step, x_a, x_b, 2)
                rates[flush].append(_rate(step, x_a, x_b, args.steps))
                step.zero_grad(set_to_none=True)
        off, on = statistics.median(rates[False]), statistics.median(rates[True])
        print(f"{label:>14} {100 * share:>9.2f}% {off:>14.0f} {on:>14.0f} {on / off:>8.1f}x")
    torch.set_flush_denormal(False)


if __name__ == "__main__":
    main()
