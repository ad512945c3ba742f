"""Can a segmentation head fit a handful of training scenes? A capacity and optimisation check, not a benchmark.

    python benchmarks/head_overfit.py --net segnet --images 16 --steps 400
    python benchmarks/head_overfit.py --net mfnet --images 16 --steps 100
    python benchmarks/head_overfit.py --net segnet --activation leaky     # the MFNet code's first SegNet (slope 0.1)
    python benchmarks/head_overfit.py --net segnet --activation linear    # class scores without batch norm and ReLU
    python benchmarks/head_overfit.py --net segnet --version v2 --size 96 128 --optimizer adam   # other scenes, Adam

Prints numbers; asserts nothing. The first ``--images`` scenes of the synthetic driving scenes' train split
(``--modality``, default thermal, repeated to three channels as the recipes do) are the whole training set; the
head trains with the MFNet code's optimiser (SGD, learning rate 0.01, momentum 0.9, weight decay 5e-4; no decay,
no augmentation; ``--optimizer adam``: Adam at 0.001) on random batches of 8 of them, one thread by default.
Every ``--every`` steps it prints the training loss of the batch and the recall (%) of each class over the same
scenes in eval mode: a head that can learn the task drives every class's recall up here, where it has seen every
pixel many times.

``--activation`` changes the head's activations before training (``segnet`` only): ``official`` as the MFNet
code's current SegNet (ReLU everywhere, batch norm and ReLU on the class scores too), ``leaky`` leaky ReLU with
slope 0.1 everywhere (the code's first version of the file), ``linear`` the last convolution's batch norm and
ReLU removed (class scores as the SegNet paper's classifier gives them).
"""
from __future__ import annotations

import argparse
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

from domadapt_segmentation.data import CLASS_NAMES
from domadapt_segmentation.nets import ConvBNAct, MFNet, SegNet
from domadapt_segmentation.synthetic import SyntheticDrivingDataset


def build(net: str, activation: str) -> nn.Module:
    head = (SegNet if net == "segnet" else MFNet)(3, len(CLASS_NAMES))
    if activation != "official" and net != "segnet":
        raise SystemExit(f"--activation {activation} applies to segnet only")
    if activation == "leaky":
        for m in head.modules():
            if isinstance(m, ConvBNAct):
                m.negative_slope = 0.1
    elif activation == "linear":
        head.up1[-1].bn = nn.Identity()
        head.up1[-1].negative_slope = None
    return head


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--net", choices=["mfnet", "segnet"], default="segnet")
    p.add_argument("--activation", choices=["official", "leaky", "linear"], default="official")
    p.add_argument("--images", type=int, default=16)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--every", type=int, default=25)
    p.add_argument("--modality", choices=["rgb", "thermal"], default="thermal")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", type=int, nargs=2, default=[96, 128], metavar=("H", "W"),
                   help="the scenes' rendering size (the source's `size`), default 96 128")
    p.add_argument("--version", default=None, help="the source's `version` (default: the source's default)")
    p.add_argument("--optimizer", choices=["sgd", "adam"], default="sgd",
                   help="sgd: the MFNet code's (momentum 0.9, weight decay 5e-4); adam: Adam without weight decay")
    p.add_argument("--lr", type=float, default=None, help="learning rate (default: 0.01 for sgd, 0.001 for adam)")
    a = p.parse_args()
    from domadapt.hardware import cpu_summary
    print(f"cpu: {cpu_summary()}", flush=True)  # every figure below was measured on it
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    config = SyntheticDrivingDataset.Config(modality=a.modality, size=list(a.size))
    if a.version:
        config.version = a.version
    scenes = SyntheticDrivingDataset(config).load("train")
    x = torch.stack([scenes[i][0] for i in range(a.images)])
    y = torch.stack([scenes[i][1] for i in range(a.images)])
    if x.shape[1] == 1:
        x = x.expand(-1, 3, -1, -1).contiguous()
    head = build(a.net, a.activation)
    if a.optimizer == "sgd":
        lr = 0.01 if a.lr is None else a.lr
        opt = torch.optim.SGD(head.parameters(), lr=lr, momentum=0.9, weight_decay=5e-4)
    else:
        lr = 0.001 if a.lr is None else a.lr
        opt = torch.optim.Adam(head.parameters(), lr=lr)
    print(f"{a.net} ({a.activation}), {a.images} {a.modality} scenes of {tuple(x.shape[-2:])} "
          f"(version {config.version}), batch 8, {a.optimizer} lr {lr:g}, "
          f"{torch.get_num_threads()} thread(s)")
    print("step  loss   recall % per class: " + " ".join(CLASS_NAMES))
    start = time.perf_counter()
    for step in range(1, a.steps + 1):
        idx = torch.randint(0, a.images, (8,))
        loss = F.cross_entropy(head(x[idx]), y[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % a.every == 0 or step == a.steps:
            head.eval()
            with torch.no_grad():
                pred = torch.cat([head(x[i:i + 8]).argmax(1) for i in range(0, a.images, 8)])
            head.train()
            recall = [100.0 * ((pred == c) & (y == c)).sum().item() / max(1, (y == c).sum().item())
                      for c in range(len(CLASS_NAMES))]
            print(f"{step:4d}  {loss.item():.3f}  " + " ".join(f"{r:5.1f}" for r in recall)
                  + f"  ({time.perf_counter() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
