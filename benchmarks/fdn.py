#!/usr/bin/env python
"""FDN training-step benchmark: training images per second and GFLOP/s, fp32 eager against the fast path, and
the reference code's own step in the same process where a checkout of it is given.

One step is the trainer's: the autoencoder update on reconstruction (L2) + 0.003 appearance_compat + 0.01
place_domain with the discriminators frozen, then one update of both code discriminators; Adam(0.9, 0.999), weight
decay 1e-5, the reference configs' learning rates. Inputs are random tensors in [-1, 1] (no data loading), a pair
of batches per step, so images per step = 2 x batch.

Modes:
  eager_fp32: fp32, contiguous tensors.
  fast: bf16 autocast where the CPU has native bf16 (AMX / AVX512-BF16; CUDA: AMP bf16) and channels_last.
  reference: the reference code's own nets (``fdn/networks/pr.py``) and its own update functions
    (``FDNTrainer.update_dis_app``, ``update_dis_pla``, ``update_ae``) on the same inputs; needs ``--reference DIR``,
    a checkout of dawnos/fdn-pr kept outside this repository. Its logging-only imports (tensorboardX, toolz,
    hdf5storage, attrdict) are stubbed where missing; nothing they provide is on the timed path. It encodes each
    batch three times per step (once per update), as that code does.

FLOPs are counted with ``torch.utils.flop_counter`` over one step (2 FLOP per multiply-add; convolutions, matrix
products and their backward passes). Usage:

  python benchmarks/fdn.py                                  # 128x128, batch 16, both domadapt modes
  python benchmarks/fdn.py --reference /tmp/fdn-pr --steps 6
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time
import types

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from domadapt.recipe import parse_recipe  # noqa: E402
from domadapt.train.trainer import (DiscriminatorStep, GeneratorStep, build_losses, build_method,  # noqa: E402
                                    make_adam)

LOSSES = {"reconstruction": {"weight": 1.0}, "appearance_compat": {"weight": 0.003},
          "place_domain": {"weight": 0.01}}


def native_bf16() -> bool:
    """CUDA, or a CPU that computes bf16 in hardware (domadapt.hardware's check, as the trainer's ``auto``)."""
    from domadapt.hardware import native_bf16 as cpu_native_bf16

    return torch.cuda.is_available() or cpu_native_bf16().available


def recipe(size: int, batch: int, base: int):
    return parse_recipe({
        "data": {"domains": {"a": {"name": "synthetic_shapes", "size": size},
                             "b": {"name": "synthetic_shapes", "size": size}},
                 "image_size": size, "channels": 3},
        "method": {"name": "fdn", "base": base}, "losses": LOSSES,
        "train": {"batch_size": batch, "lr": 3e-6, "beta1": 0.9, "beta2": 0.999, "weight_decay": 1e-5,
                  "discriminator": {"lr": 1e-5}}})


def ours(size: int, batch: int, base: int, fast: bool, device: torch.device):
    r = recipe(size, batch, base)
    method = build_method(r).to(device)
    fmt = torch.channels_last if fast else torch.contiguous_format
    method = method.to(memory_format=fmt)
    losses = build_losses(r, device)
    g, d = GeneratorStep(method, losses), DiscriminatorStep(method, losses)
    opt_g = make_adam([p for p in g.parameters() if p.requires_grad], device=device, **r.train.adam("generator"))
    opt_d = make_adam([p for p in d.parameters() if p.requires_grad], device=device, **r.train.adam("discriminator"))
    dtype = torch.bfloat16 if fast and native_bf16() else None
    autocast = (lambda: torch.autocast(device.type, dtype=dtype)) if dtype else contextlib.nullcontext
    method.train()

    def step(x_a, x_b):
        x_a, x_b = x_a.contiguous(memory_format=fmt), x_b.contiguous(memory_format=fmt)
        for p in d.parameters():
            p.requires_grad_(False)
        with autocast():
            total, _, ctx = g(x_a, x_b)
        total.backward()
        opt_g.step()
        opt_g.zero_grad(set_to_none=True)
        for p in d.parameters():
            p.requires_grad_(True)
        with autocast():
            d_total, _ = d(ctx)
        d_total.backward()
        opt_d.step()
        opt_d.zero_grad(set_to_none=True)
    return step, ("bf16 + channels_last" if dtype else "fp32 + channels_last") if fast else "fp32 eager"


def reference(path: str, batch: int, device: torch.device):
    for name in ("tensorboardX", "toolz", "hdf5storage", "attrdict"):
        try:
            __import__(name)
        except ImportError:
            stub = types.ModuleType(name)
            stub.SummaryWriter = stub.AttrDict = object
            stub.first = lambda seq: next(iter(seq))
            sys.modules[name] = stub
    sys.path.insert(0, path)
    from fdn.loss import LSAdvLoss  # the reference code's own modules
    from fdn.networks.pr import PlaceRecognitionFDN
    from fdn.trainer import FDNTrainer

    args = types.SimpleNamespace(device=device, smooth_label=False, batch_size=batch, weight_dis_app=0.003,
                                 weight_dis_pla=0.01, weight_recon=1.0, gan_type="lsgan", num_critic=1)
    net = PlaceRecognitionFDN(args).to(device)
    trainer = FDNTrainer.__new__(FDNTrainer)  # its update functions, without its logging set-up
    trainer.fdn = net
    adam = dict(betas=(0.9, 0.999), weight_decay=1e-5)
    trainer.optimizers = {
        "ae": torch.optim.Adam(list(net.enc_s.parameters()) + list(net.enc_a.parameters())
                               + list(net.dec.parameters()), lr=3e-6, **adam),
        "dis_app": torch.optim.Adam(net.dis_app.parameters(), lr=1e-5, **adam),
        "dis_pla": torch.optim.Adam(net.dis_pla.parameters(), lr=1e-5, **adam)}
    trainer.recon_criterion = torch.nn.MSELoss()
    trainer.dis_app_criterion = trainer.dis_pla_criterion = LSAdvLoss(args)
    trainer.log_writer = types.SimpleNamespace(add_scalar=lambda *a, **k: None)
    trainer.global_step = 0
    net.train()

    def step(x_a, x_b):
        trainer.update_dis_app(x_a, x_b, args)
        trainer.update_dis_pla(x_a, x_b, args)
        trainer.update_ae(x_a, x_b, args)
    return step, "reference code, fp32 eager"


def count_flops(step, x_a, x_b) -> float:
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        step(x_a, x_b)
    return counter.get_total_flops()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--base", type=int, default=64)
    ap.add_argument("--steps", type=int, default=5, help="timed steps per mode (after 2 warm-up steps)")
    ap.add_argument("--modes", default="eager_fp32,fast", help="comma-separated: eager_fp32, fast, reference")
    ap.add_argument("--reference", default=None, help="a checkout of dawnos/fdn-pr (outside this repository)")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = ap.parse_args()
    from domadapt.hardware import cpu_summary

    print(f"cpu: {cpu_summary()}", flush=True)  # every figure below was measured on it
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    modes = args.modes.split(",")
    if args.reference and "reference" not in modes:
        modes.append("reference")
    print(f"# FDN step, {args.size}x{args.size}, batch {args.batch} per domain (2 x {args.batch} images a step), "
          f"device {device}, {torch.get_num_threads()} threads, torch {torch.__version__}")
    print(f"{'mode':<12} {'what':<28} {'s/step':>8} {'img/s':>8} {'GFLOP/step':>11} {'GFLOP/s':>8}")
    for mode in modes:
        torch.manual_seed(0)
        if mode == "reference":
            if not args.reference:
                print(f"{mode:<12} skipped: pass --reference DIR (a checkout of dawnos/fdn-pr)")
                continue
            if args.base != 64 or args.size != 128:
                print(f"{mode:<12} skipped: the reference nets are fixed at base 64 and 128x128")
                continue
            step, what = reference(args.reference, args.batch, device)
        else:
            step, what = ours(args.size, args.batch, args.base, mode == "fast", device)
        gen = torch.Generator().manual_seed(1)
        x_a = (torch.rand(args.batch, 3, args.size, args.size, generator=gen) * 2 - 1).to(device)
        x_b = (torch.rand(args.batch, 3, args.size, args.size, generator=gen) * 2 - 1).to(device)
        flops = count_flops(step, x_a, x_b)
        step(x_a, x_b)
        times = []
        for _ in range(args.steps):
            if device.type == "cuda":
                torch.cuda.synchronize()
            t = time.perf_counter()
            step(x_a, x_b)
            if device.type == "cuda":
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t)
        s = statistics.median(times)
        print(f"{mode:<12} {what:<28} {s:>8.3f} {2 * args.batch / s:>8.1f} {flops / 1e9:>11.1f} "
              f"{flops / 1e9 / s:>8.1f}", flush=True)


if __name__ == "__main__":
    main()
