"""Segmentation head training steps in fp32, contiguous against channels_last, per net and thread count.

The segmentation task trains its heads contiguous in fp32 unless ``task.channels_last`` says otherwise; which
layout is faster depends on the CPU, the net and the image size, so it is measured, not assumed. This script
times SGD steps (the MFNet code's optimiser, cross entropy over the nine classes) of each head on random
3-channel inputs of the embedded scenes' size, and prints the median step time of each layout and their ratio,
with the CPU it ran on.

    python benchmarks/head_layout.py                          # mfnet and segnet, 96 x 128, batch 8, 1 and 2 threads
    python benchmarks/head_layout.py --size 480 640 --threads 2
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
import torch.nn.functional as F

from domadapt.hardware import cpu_summary
from domadapt.plugin import registry

LAYOUTS = {"contiguous": torch.contiguous_format, "channels_last": torch.channels_last}


def time_steps(net: str, layout: torch.memory_format, size: tuple[int, int], batch: int, steps: int,
               repeats: int) -> float:
    """The median over ``repeats`` of the mean time of ``steps`` training steps, after two warm-up steps."""
    torch.manual_seed(0)
    head = registry.load("heads", net)(in_channels=3, num_classes=9).to(memory_format=layout)
    opt = torch.optim.SGD(head.parameters(), lr=0.01, momentum=0.9, weight_decay=5e-4)
    x = torch.rand(batch, 3, *size).contiguous(memory_format=layout)
    y = torch.randint(0, 9, (batch, *size))

    def step():
        loss = F.cross_entropy(head(x), y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(2):
        step()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(steps):
            step()
        times.append((time.perf_counter() - t) / steps)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nets", nargs="+", default=["mfnet", "segnet"])
    ap.add_argument("--size", type=int, nargs=2, default=[96, 128], metavar=("H", "W"))
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=6, help="steps per timed repeat")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    print(f"CPU: {cpu_summary()}; torch {torch.__version__}; {a.size[0]} x {a.size[1]}, batch {a.batch}, fp32")
    print(f"{'net':<8} {'threads':>7} {'contiguous s/step':>18} {'channels_last s/step':>21} {'ratio':>6}")
    for threads in a.threads:
        torch.set_num_threads(threads)
        for net in a.nets:
            t = {name: time_steps(net, layout, tuple(a.size), a.batch, a.steps, a.repeats)
                 for name, layout in LAYOUTS.items()}
            print(f"{net:<8} {threads:>7} {t['contiguous']:>18.3f} {t['channels_last']:>21.3f} "
                  f"{t['contiguous'] / t['channels_last']:>6.2f}")


if __name__ == "__main__":
    main()
