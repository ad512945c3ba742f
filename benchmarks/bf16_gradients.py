"""How far bf16 autocast moves the gradients of domadapt's nets from fp32.

For each net (the invariant model M, the CycleGAN generator, the PatchGAN discriminator) at the digits recipe's
size, builds it with the official N(0, 0.02) initialisation, runs one forward and backward pass of a fixed random
linear loss on its output in fp32 and under bf16 autocast (channels_last in both), and prints the relative error
``||g_bf16 - g_fp32|| / ||g_fp32||`` of all parameter gradients together, then per weight from the output layer
back to the input layer.

    python benchmarks/bf16_gradients.py
    python benchmarks/bf16_gradients.py --size 128 --channels 3 --batch 1 --ngf 64 --blocks 9
"""

from __future__ import annotations

import argparse
import copy


def relative_errors(net, x, torch) -> tuple[float, list[tuple[str, float]]]:
    weight = None  # the fixed loss weights, drawn once the output shape is known
    grads = {}
    for bf16 in (False, True):
        model = copy.deepcopy(net).to(memory_format=torch.channels_last)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = model(x.contiguous(memory_format=torch.channels_last))
        out = out[0] if isinstance(out, tuple) else out
        if weight is None:
            weight = torch.randn(out.shape, generator=torch.Generator().manual_seed(1))
        (out.float() * weight).sum().backward()
        grads[bf16] = {n: p.grad.detach().clone() for n, p in model.named_parameters()}
    ref, low = grads[False], grads[True]
    flat_ref = torch.cat([g.flatten() for g in ref.values()])
    flat_low = torch.cat([g.flatten() for g in low.values()])
    total = float((flat_low - flat_ref).norm() / flat_ref.norm())
    per = [(n, float((low[n] - ref[n]).norm() / ref[n].norm())) for n in ref if n.endswith("weight")]
    return total, per[::-1]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--channels", type=int, default=1)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--ngf", type=int, default=32)
    ap.add_argument("--blocks", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from domadapt.hardware import cpu_summary

    print(f"cpu: {cpu_summary()}", flush=True)  # every figure below was measured on it

    import torch

    from domadapt.nets import InvariantModel, NLayerDiscriminator, ResnetGenerator, init_weights

    torch.manual_seed(args.seed)
    c = args.channels
    nets = {
        "invariant model M": (InvariantModel(c, 1, args.ngf, args.blocks), c),
        "generator G": (ResnetGenerator(1, c, args.ngf, n_blocks=args.blocks), 1),
        "discriminator D": (NLayerDiscriminator(c, args.ngf, 3), c),
    }
    print(f"bf16 autocast against fp32, channels_last, {args.size}x{args.size}, batch {args.batch}, "
          f"{args.ngf} filters, {args.blocks} blocks; relative error of the gradients")
    for name, (net, in_ch) in nets.items():
        init_weights(net)
        x = torch.rand(args.batch, in_ch, args.size, args.size, generator=torch.Generator().manual_seed(2)) * 2 - 1
        total, per = relative_errors(net, x, torch)
        print(f"{name}: all parameters {total:.3f}")
        print("  per weight, output layer first: " + ", ".join(f"{n} {e:.3f}" for n, e in per))


if __name__ == "__main__":
    main()
