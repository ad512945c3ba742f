"""What this CPU offers domadapt's fast paths, and what each costs or saves here.

Prints the CPU (model, flags, the SIMD level of PyTorch's kernels), every capability that :mod:`domadapt.hardware`
probes with its reason, what ``train.precision: auto`` picks, and times in the same run:

* a 3x3 convolution (64 -> 64 channels, 8 x 64 x 32 x 32, the digits recipe's width doubled), forward and backward
  as in training, in fp32 and under bf16 autocast: what ``train.precision: bf16`` costs on a CPU without native bf16,
  where autocast converts in software;
* the same convolution and its ReLU at inference, fp32 channels_last, plain (``conv2d`` then ``relu_``) and as
  oneDNN's fused primitive, and the same two in bf16 where oneDNN accepts bf16 (AMX, AVX-512 BW / VL / DQ or
  AVX-NE-CONVERT); the segmentation heads' prepared copies take the fused path where it runs.

Median milliseconds over interleaved rounds, with the min–max spread. Usage::

    python benchmarks/cpu_paths.py                 # torch's default thread count
    python benchmarks/cpu_paths.py --threads 1 --rounds 7
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch
import torch.nn.functional as F

from domadapt.hardware import cpu_summary, fused_conv, fused_conv_op, native_bf16
from domadapt.train.precision import resolve_precision


def _time(fn, rounds: int, min_seconds: float = 0.3) -> list[float]:
    fn()  # warm-up: oneDNN picks and caches its kernel on the first call
    out = []
    for _ in range(rounds):
        n, t0 = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            if time.perf_counter() - t0 >= min_seconds:
                break
        out.append((time.perf_counter() - t0) / n * 1e3)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own)")
    ap.add_argument("--rounds", type=int, default=5, help="timed rounds per configuration (default 5)")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"cpu: {cpu_summary()}", flush=True)
    print(f"torch {torch.__version__} | threads {torch.get_num_threads()} | load average at start "
          f"{os.getloadavg()[0]:.2f}")
    for cap in (native_bf16(), fused_conv(torch.float32), fused_conv(torch.bfloat16)):
        print(f"  {cap.name}: {'yes' if cap else 'no'} ({cap.reason})")
    auto = resolve_precision("auto", torch.device("cpu"))
    print(f"  train.precision auto -> {auto.name} ({auto.reason})")

    g = torch.Generator().manual_seed(0)
    x = torch.randn(8, 64, 32, 32, generator=g)
    w = (torch.randn(64, 64, 3, 3, generator=g) * 0.05).requires_grad_()
    b = torch.zeros(64, requires_grad=True)

    def train_step(bf16: bool):
        def run():
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                y = F.conv2d(x, w, b, padding=1)
            y.float().square().mean().backward()
            w.grad = b.grad = None
        return run

    cl = torch.channels_last
    xi = {d: x.to(d).contiguous(memory_format=cl) for d in (torch.float32, torch.bfloat16)}
    wi = {d: w.detach().to(d).contiguous(memory_format=cl) for d in xi}
    bi = {d: b.detach().to(d) for d in xi}
    op = fused_conv_op()

    def plain(dtype):
        def run():
            with torch.no_grad():
                F.conv2d(xi[dtype], wi[dtype], bi[dtype], padding=1).relu_()
        return run

    def fused(dtype):
        def run():
            op(xi[dtype], wi[dtype], bi[dtype], [1, 1], [1, 1], [1, 1], 1, "relu", [], "")
        return run

    configs = {"training fp32": train_step(False), "training bf16 autocast": train_step(True),
               "inference fp32 plain": plain(torch.float32)}
    if fused_conv(torch.float32):
        configs["inference fp32 fused"] = fused(torch.float32)
    configs["inference bf16 plain"] = plain(torch.bfloat16)
    if fused_conv(torch.bfloat16):
        configs["inference bf16 fused"] = fused(torch.bfloat16)
    times: dict[str, list[float]] = {k: [] for k in configs}
    for _ in range(args.rounds):  # interleaved, so drifts of the machine's speed fall on every configuration
        for name, fn in configs.items():
            times[name] += _time(fn, 1)
    print(f"\n3x3 conv 64->64, 8x64x32x32 ({2 * 8 * 64 * 64 * 9 * 32 * 32 / 1e9:.2f} GFLOP forward), median ms "
          f"(min-max) over {args.rounds} rounds:")
    ref = {"training": statistics.median(times["training fp32"]),
           "inference": statistics.median(times["inference fp32 plain"])}
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"  {name:<24} {med:8.2f} ({min(ts):.2f}-{max(ts):.2f})  x{med / ref[name.split()[0]]:.2f} of fp32"
              f"{' plain' if name.startswith('inference') else ''}")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
