"""Digit classification head training speed: one epoch of the `se` head in fp32 and under bf16 autocast.

The classification task trains its heads under the run's precision (``task.mixed_precision``, on by default):
bf16 autocast with channels_last on CPUs with AMX / AVX-512 BF16, AMP on CUDA. This script times what that buys
for the embedded default's head (32x32 grey digits, batch 64, Adam) on random inputs, one epoch per repeat, and
prints the median epoch time and images/s of each variant.

    python benchmarks/head_step.py                # 4,000 images, 3 repeats
    python benchmarks/head_step.py --images 1300  # the optdigits train split's size
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "plugins" / "digits"))

from domadapt.train.precision import cpu_has_native_bf16, skip_unusable_triton  # noqa: E402
from domadapt.train.trainer import make_adam  # noqa: E402
from domadapt_digits.nets import create_classifier  # noqa: E402

VARIANTS = {
    "fp32": (None, torch.contiguous_format),
    "bf16": (torch.bfloat16, torch.contiguous_format),
    "bf16 channels_last": (torch.bfloat16, torch.channels_last),
}


def epoch_seconds(dtype, layout, x: torch.Tensor, y: torch.Tensor, batch: int, net: str, device: torch.device,
                  seed: int) -> float:
    torch.manual_seed(seed)
    head = create_classifier(net, in_channels=x.shape[1], num_classes=10, image_size=x.shape[-1])
    head = head.to(device).to(memory_format=layout)
    opt = make_adam(head.parameters(), 1e-3, (0.9, 0.999), device)  # as the classification task builds it
    order = torch.randperm(x.shape[0], generator=torch.Generator().manual_seed(seed))
    if device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    for idx in order.split(batch):
        xb = x[idx].to(device).contiguous(memory_format=layout)
        with torch.autocast(device.type, dtype=dtype, enabled=dtype is not None):
            logits = head(xb)
        loss = F.cross_entropy(logits.float(), y[idx].to(device))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=4000, help="images per epoch (default 4,000: the source split)")
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--net", choices=["se", "lenet"], default="se")
    ap.add_argument("--repeats", type=int, default=3, help="timed epochs per variant, after one warm-up epoch")
    ap.add_argument("--device", choices=["cpu", "cuda", "auto"], default="auto")
    args = ap.parse_args()
    from domadapt.hardware import cpu_summary

    print(f"cpu: {cpu_summary()}", flush=True)  # every figure below was measured on it
    device = torch.device("cuda" if args.device == "auto" and torch.cuda.is_available() else
                          "cpu" if args.device == "auto" else args.device)
    skip_unusable_triton()
    print(f"torch {torch.__version__} | device {device} | threads {torch.get_num_threads()} | "
          f"native bf16 on this CPU: {cpu_has_native_bf16()}")
    g = torch.Generator().manual_seed(0)
    x = torch.rand(args.images, 1, args.size, args.size, generator=g) * 2 - 1
    y = torch.randint(0, 10, (args.images,), generator=g)
    base = None
    for name, (dtype, layout) in VARIANTS.items():
        epoch_seconds(dtype, layout, x, y, args.batch, args.net, device, seed=0)  # warm-up
        times = [epoch_seconds(dtype, layout, x, y, args.batch, args.net, device, seed=r + 1)
                 for r in range(args.repeats)]
        med = statistics.median(times)
        base = base or med
        print(f"{name:>20}: {med:6.2f} s per epoch of {args.images} (median of {args.repeats}; "
              f"{args.images / med:7.0f} images/s; {base / med:4.2f}x fp32)")


if __name__ == "__main__":
    main()
