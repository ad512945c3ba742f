"""Segmentation network speed: MFNet and SegNet images/s, ours beside the official MFNet-pytorch code.

    python benchmarks/segmentation.py                                   # MFNet + SegNet, 480x640 and 96x128
    python benchmarks/segmentation.py --official /tmp/mfnet-official    # the official models in the same run
    python benchmarks/segmentation.py --nets mfnet --sizes 480x640 --tasks inference --repeats 9 --json out.json

Prints numbers; asserts nothing. For each net (``mfnet``: :class:`MFNet` with 4 input channels; ``segnet``: the
narrow :class:`SegNet` with the official code's 4 input channels; ``segnet_vgg16`` on request), each size and each
task it times:

* inference (eval mode, ``torch.no_grad``):
  - ``fp32``: the module as built, fp32, contiguous (NCHW) tensors — what the official code runs;
  - ``fp32 prepared``: ``prepare_for_inference(net, channels_last=True)`` in fp32 (ours only);
  - ``fast``: the official module under bf16 autocast with channels_last weights and inputs; ours as
    ``prepare_for_inference(net, dtype=torch.bfloat16, channels_last=True)`` (bf16 weights, no autocast). On CUDA
    the same with fp16 where bf16 is unsupported (the official module under AMP). On a CPU without native bf16
    (AMX or AVX-512 BF16) there is no bf16 row: the official fast row is fp32 channels_last, ours is ``fp32
    prepared``;
  - ``compiled`` (``--compile``, ours only): ``torch.compile`` with inductor freezing of the ``fast`` model.
* training (one SGD step, momentum 0.9, weight decay 5e-4 as the official ``train.py``, cross-entropy on random
  labels): ``fp32`` eager NCHW, and ``fast`` = bf16 autocast (AMP on CUDA) with channels_last, for both codes.

Inputs are random images of the size given, ``--batch`` at a time. Every configuration is warmed up, then timed in
``--repeats`` rounds that interleave all the models and modes of one net, size and task (so a burst of load from
other processes on a shared machine hits them all alike); each round calls its model until ``--round-seconds``
have passed (at least once). The table shows the median images/s over the rounds with the min-max spread.

FLOPs come from ``torch.utils.flop_counter.FlopCounterMode`` on the meta device (shapes only), which counts 2 FLOPs
per multiply-accumulate and only convolutions (norms, activations, pooling, additions are not counted): MFNet is
16.6 GFLOP per 480x640 image. Training FLOPs are counted the same way over one forward and backward pass (the
backward convolutions' input and weight gradients; the first convolution needs no input gradient), so they come
to just under 3x the forward; the optimiser step is not counted. GFLOP/s = FLOPs per image x images/s.

Result (MFNet 480x640 inference, batch 1, 2 shared AMX cores, quiet machine, two runs): official 4.5-5.4 images/s
in fp32 and 17-20 under bf16 autocast + channels_last; ours 11 prepared in fp32 and 33 on the fast path (550
GFLOP/s; goal 10, moonshot 20). Training matches the official code (4.2 images/s fast, 2.0 fp32).

What makes ours fast, each measured on MFNet 480x640, batch 1, 2 shared AMX cores (images/s, variants timed in
the same run; the machine's load moved single numbers by 10-30%, so gains under ~5% were checked with paired,
interleaved rounds):

* kept: batch norm folded into the convolutions, in-place activations (bf16 autocast 16.2 -> 20.3; fp32 NCHW 4.5 ->
  5.2); channels_last in fp32 (folded: 4.3 -> 6.8; with all that follows, 9.7-11.6); bf16 weights instead of
  autocast (about +4%; needed for the next); each convolution fused with its (leaky) ReLU as one oneDNN primitive
  (``mkldnn._convolution_pointwise``, the kernel ``torch.compile`` emits; 20.1 -> 24.7), 2x2 max-pools as maxima of
  strided views (2.2 -> 0.8 ms for the 16x480x640 map; with the fused conv 26.3 against 24.7) and conv1's pooling
  before its activation; the upsampled decoder map added through a broadcasting view into the concatenated shortcut
  (2.5 -> 2.0 ms at 1/2 resolution; exact; inference only, as autograd through it made training 15% slower, 3.6
  against 4.3); decode1 in sub-pixel form (3.4 -> 2.3 ms; paired +6%); conv1_rgb and conv1_inf as one 4 -> 32
  convolution (2.3 + 1.9-2.4 ms on channel slices -> 2.7 ms; paired +2% at 480x640, +5% at 96x128). SegNet gains
  most from the fused ReLU (bf16 10.4 -> 15.4): its separate bf16 ReLUs cost a third of its time.
* dropped: ``torch.jit.trace`` + ``freeze`` (within noise of eager, 20.9 against 19.8, and it cannot trace the
  fused kernel's arguments); ``torch.jit.optimize_for_inference`` in fp32 (4.2 against 4.3); the oneDNN graph
  fuser (``torch.jit.enable_onednn_fusion``, fails with "could not set attribute to the op" under bf16);
  ``torch.compile`` with inductor freezing (compiled 28.8 against eager 16.7 before the eager fusions above, but
  against the final eager fast path 19.5-22.4 compiled against 23.1-30.0 eager, and 194 against 187 at 96x128,
  after 7-30 s of compiling: kept only as ``--compile``); prepacked oneDNN weights (3.2 against 3.1 ms per conv);
  pooling through ``amax`` of a reshaped view (13 ms against 2.2); writing the decoder sum into slices with ``out=``
  (5.7 against 2.5 ms); batches at 480x640 (batch 4: 21-22 against 23-30 at batch 1). At 96x128, by contrast,
  batches pay: 651 images/s at batch 8 against 185 at batch 1 in the final runs (``--batch 8``).

``--official PATH`` takes a checkout of haqishen/MFNet-pytorch outside this repository (e.g. ``git worktree add``
or ``git archive`` of a fetched copy); its ``model/MFNet.py`` and ``model/SegNet.py`` are imported by file path.
They are Python 3 compatible; for a torch without ``F.upsample`` (deprecated since 0.4) the script aliases it to
``F.interpolate`` at run time, and it never modifies their files. With them loaded the script also checks that our
model, given the official model's state dict, computes the same outputs (max |difference| printed).
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import json
import logging
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

import torch
import torch.nn.functional as F

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "plugins" / "segmentation"))

from domadapt.hardware import cpu_summary  # noqa: E402
from domadapt.train.precision import cpu_has_native_bf16, skip_unusable_triton  # noqa: E402
from domadapt_segmentation.nets import MFNet, SegNet, SegNetVGG16, prepare_for_inference  # noqa: E402

NETS = {"mfnet": (MFNet, 4, "MFNet"), "segnet": (SegNet, 4, "SegNet"), "segnet_vgg16": (SegNetVGG16, 3, None)}
NUM_CLASSES = 9
# The figures for this kind of machine (2 shared cores, AMX), not measured here.
QUOTED = {"official fp32": 1.7, "official bf16 autocast + channels_last": 6.0, "target": 10.0, "moonshot": 20.0}


def load_official(root: Path, name: str):
    """The official code's model class ``name`` (``MFNet`` or ``SegNet``), imported from ``root/model/name.py``."""
    path = root / "model" / f"{name}.py"
    if not path.is_file():
        raise SystemExit(f"--official {root}: no {path.relative_to(root)} there; expected a haqishen/MFNet-pytorch "
                         "checkout")
    if not hasattr(F, "upsample"):  # removed in some future torch: the official MFNet calls it
        F.upsample = F.interpolate
    spec = importlib.util.spec_from_file_location(f"mfnet_official_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, name)


def build_official(cls, net: str, in_channels: int):
    return cls(NUM_CLASSES) if net == "mfnet" else cls(NUM_CLASSES, in_channels=in_channels)


def flops_per_image(make, in_channels: int, h: int, w: int, training: bool) -> float:
    """Convolution FLOPs (2 per multiply-add) of one image, forward only or forward + backward, on the meta device."""
    from torch.utils.flop_counter import FlopCounterMode

    with torch.device("meta"):
        model = make().train(training)
        x = torch.empty(1, in_channels, h, w)
        labels = torch.zeros(1, h, w, dtype=torch.long)
    with FlopCounterMode(display=False) as counter:
        if training:
            F.cross_entropy(model(x), labels).backward()
        else:
            with torch.no_grad():
                model(x)
    return float(counter.get_total_flops())


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def fast_dtype(device: torch.device) -> torch.dtype | None:
    """bf16 where the hardware computes it natively (CUDA: fp16 otherwise); None (fp32) on other CPUs."""
    if device.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    return torch.bfloat16 if cpu_has_native_bf16() else None


class Runner:
    """One timed configuration: ``step()`` processes one batch."""

    def __init__(self, model: str, mode: str, step, batch: int):
        self.model, self.mode, self.step, self.batch = model, mode, step, batch
        self.rates: list[float] = []
        self.calls = 1


def inference_runner(module, x: torch.Tensor, autocast_dtype, device, model: str, mode: str) -> Runner:
    def step():
        with torch.no_grad(), torch.autocast(device.type, dtype=autocast_dtype or torch.float32,
                                             enabled=autocast_dtype is not None):
            module(x)
    return Runner(model, mode, step, x.shape[0])


def training_runner(module, x: torch.Tensor, labels: torch.Tensor, autocast_dtype, device, model: str,
                    mode: str) -> Runner:
    module.train()
    opt = torch.optim.SGD(module.parameters(), lr=0.01, momentum=0.9, weight_decay=5e-4)
    scaler = torch.amp.GradScaler(device.type) if autocast_dtype == torch.float16 else None

    def step():
        opt.zero_grad(set_to_none=True)
        with torch.autocast(device.type, dtype=autocast_dtype or torch.float32, enabled=autocast_dtype is not None):
            logits = module(x)
        loss = F.cross_entropy(logits.float(), labels)
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.step(opt)
            scaler.update()
        else:
            loss.backward()
            opt.step()
    return Runner(model, mode, step, x.shape[0])


def time_rounds(runners: list[Runner], device: torch.device, repeats: int, round_seconds: float) -> None:
    """Warm up every runner (two calls), then time ``repeats`` interleaved rounds; each round calls its runner
    until ``round_seconds`` have passed (at least once), so a stall of a shared machine lengthens no round much."""
    for r in runners:
        for _ in range(2):
            r.step()
        sync(device)
    for _ in range(repeats):
        for r in runners:
            sync(device)
            t = time.perf_counter()
            calls = 0
            while True:
                r.step()
                calls += 1
                sync(device)
                elapsed = time.perf_counter() - t
                if elapsed >= round_seconds:
                    break
            r.rates.append(calls * r.batch / elapsed)
            r.calls = max(r.calls, calls)


def check_same_outputs(ours_cls, official_cls, net: str, in_channels: int, device: torch.device) -> float:
    """Max |ours - official| in eval mode with the official model's (randomised) state dict loaded into ours."""
    torch.manual_seed(0)
    official = build_official(official_cls, net, in_channels).to(device)
    with torch.no_grad():
        for m in official.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
    ours = ours_cls(in_channels, NUM_CLASSES).to(device)
    ours.load_state_dict(official.state_dict())
    x = torch.randn(2, in_channels, 64, 96, device=device)
    with torch.no_grad():
        return float((ours.eval()(x) - official.eval()(x)).abs().max())


def run_config(net: str, h: int, w: int, task: str, args, device: torch.device, official_cls) -> list[dict]:
    cls, in_channels, _ = NETS[net]
    dtype = fast_dtype(device)
    cl = torch.channels_last
    g = torch.Generator().manual_seed(0)
    x = torch.randn(args.batch, in_channels, h, w, generator=g).to(device)
    x_cl = x.contiguous(memory_format=cl)
    torch.manual_seed(0)
    ours = cls(in_channels, NUM_CLASSES).to(device).eval()
    official = build_official(official_cls, net, in_channels).to(device).eval() if official_cls else None
    runners: list[Runner] = []
    if task == "inference":
        if official is not None:
            runners.append(inference_runner(official, x, None, device, "official", "fp32"))
            runners.append(inference_runner(copy.deepcopy(official).to(memory_format=cl), x_cl, dtype, device,
                                            "official", "fast"))
        runners.append(inference_runner(ours, x, None, device, "ours", "fp32"))
        runners.append(inference_runner(prepare_for_inference(ours, channels_last=True), x, None, device, "ours",
                                        "fp32 prepared"))
        fast = prepare_for_inference(ours, dtype=dtype, channels_last=True)
        if dtype is not None:
            runners.append(inference_runner(fast, x, None, device, "ours", "fast"))
        if args.compile:
            import torch._inductor.config as inductor_config

            inductor_config.freezing = True
            compiled = torch.compile(copy.deepcopy(fast))
            t = time.perf_counter()
            try:
                with torch.no_grad():
                    compiled(x)
            except Exception as exc:  # no C++ compiler, an unsupported CPU or backend: no compiled row, said why
                print(f"  torch.compile of {net} {h}x{w} failed, no compiled row: {type(exc).__name__}: "
                      f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''}", flush=True)
            else:
                print(f"  torch.compile of {net} {h}x{w}: {time.perf_counter() - t:.1f} s", flush=True)
                runners.append(inference_runner(compiled, x, None, device, "ours", "compiled"))
    else:
        labels = torch.randint(0, NUM_CLASSES, (args.batch, h, w), generator=g).to(device)
        pairs = [("ours", ours)] + ([("official", official)] if official is not None else [])
        for name, module in pairs:
            runners.append(training_runner(copy.deepcopy(module), x, labels, None, device, name, "fp32"))
            runners.append(training_runner(copy.deepcopy(module).to(memory_format=cl), x_cl, labels, dtype, device,
                                           name, "fast"))
    time_rounds(runners, device, args.repeats, args.round_seconds)
    flops = flops_per_image(lambda: cls(in_channels, NUM_CLASSES), in_channels, h, w, task == "training")
    rows = []
    for r in runners:
        rates = sorted(r.rates)
        med = statistics.median(rates)
        rows.append({"net": net, "size": f"{h}x{w}", "task": task, "model": r.model, "mode": r.mode,
                     "batch": r.batch, "images_per_s": med, "min": rates[0], "max": rates[-1], "rounds": rates,
                     "max_calls_per_round": r.calls, "gflop_per_image": flops / 1e9, "gflop_per_s": flops * med / 1e9})
    return rows


def describe_fast(device: torch.device) -> str:
    dtype = fast_dtype(device)
    if dtype is None:
        return "fp32 + channels_last (this CPU has no native bf16)"
    name = str(dtype).split(".")[-1]
    return (f"{name} + channels_last (inference: official under autocast, ours prepared with {name} weights; "
            f"training: autocast for both)")


def report(rows: list[dict], header: str, fast: str) -> None:
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    table = Table(title=Text(f"Segmentation nets, images/s: median of the rounds, [min-max]; fast = {fast}"))
    for col in ("net", "size", "task", "model", "mode", "batch", "images/s", "spread", "ms/image", "GFLOP/image",
                "GFLOP/s", "vs official fp32", "vs official fast"):
        table.add_column(col, justify="left" if col in ("net", "size", "task", "model", "mode") else "right")
    for r in rows:
        same = [o for o in rows if (o["net"], o["size"], o["task"], o["model"]) ==
                (r["net"], r["size"], r["task"], "official")]
        ref = {o["mode"]: o["images_per_s"] for o in same}
        cells = [r["net"], r["size"], r["task"], r["model"], r["mode"], str(r["batch"]),
                 f"{r['images_per_s']:.2f}", f"[{r['min']:.2f}-{r['max']:.2f}]", f"{1e3 / r['images_per_s']:.1f}",
                 f"{r['gflop_per_image']:.1f}", f"{r['gflop_per_s']:.0f}",
                 f"{r['images_per_s'] / ref['fp32']:.2f}x" if "fp32" in ref else "",
                 f"{r['images_per_s'] / ref['fast']:.2f}x" if "fast" in ref else ""]
        table.add_row(*(Text(c) for c in cells))
    console = Console(width=200)
    print(header)
    console.print(table)
    print("QUOTED in the issue (not measured here), MFNet 480x640 inference on 2 cores: official fp32 "
                  f"{QUOTED['official fp32']} images/s, official bf16 autocast + channels_last "
                  f"{QUOTED['official bf16 autocast + channels_last']}; goal >= {QUOTED['target']:.0f} "
                  f"(moonshot {QUOTED['moonshot']:.0f}).")


def parse_sizes(items: list[str]) -> list[tuple[int, int]]:
    sizes = []
    for item in ",".join(items).split(","):
        if not item:
            continue
        try:
            h, w = (int(v) for v in item.lower().split("x"))
        except ValueError:
            raise SystemExit(f"--sizes: {item!r} is not HxW (e.g. 480x640)") from None
        sizes.append((h, w))
    return sizes


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's own)")
    ap.add_argument("--batch", type=int, default=1, help="images per call (default 1)")
    ap.add_argument("--repeats", type=int, default=5, help="timed rounds per configuration (default 5)")
    ap.add_argument("--round-seconds", type=float, default=0.5, help="about how long one round runs (default 0.5)")
    ap.add_argument("--sizes", nargs="+", default=["480x640,96x128"], help="HxW list (default 480x640,96x128)")
    ap.add_argument("--nets", nargs="+", default=["mfnet,segnet"], help="of mfnet, segnet, segnet_vgg16")
    ap.add_argument("--tasks", nargs="+", default=["inference,training"], help="inference and/or training")
    ap.add_argument("--official", type=Path, help="a haqishen/MFNet-pytorch checkout to time beside ours")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile of our fast model")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    nets = [n for item in args.nets for n in item.split(",") if n]
    tasks = [t for item in args.tasks for t in item.split(",") if t]
    for n in nets:
        if n not in NETS:
            raise SystemExit(f"--nets: unknown net {n!r}; expected {', '.join(NETS)}")
    for t in tasks:
        if t not in ("inference", "training"):
            raise SystemExit(f"--tasks: unknown task {t!r}; expected inference, training")
    sizes = parse_sizes(args.sizes)
    if args.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: no CUDA device is available")
    device = torch.device("cuda" if args.device == "auto" and torch.cuda.is_available() else
                          "cpu" if args.device == "auto" else args.device)
    if args.threads:
        torch.set_num_threads(args.threads)
    if not args.compile:
        skip_unusable_triton()
        logging.getLogger("torch.utils.flop_counter").setLevel(logging.ERROR)  # "triton not found": as intended
    warnings.filterwarnings("ignore", message=r".*upsample.* is deprecated")
    official = {}
    if args.official:
        for n in nets:
            if NETS[n][2]:
                official[n] = load_official(args.official.resolve(), NETS[n][2])
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else cpu_summary()
    header = (f"torch {torch.__version__} | {device} ({name}) | threads {torch.get_num_threads()} | native bf16 CPU: "
              f"{cpu_has_native_bf16()} | load average at start {os.getloadavg()[0]:.2f}")
    print(header, flush=True)
    for n, cls in official.items():
        diff = check_same_outputs(NETS[n][0], cls, n, NETS[n][1], device)
        print(f"{n}: official state dict loaded into ours; eval outputs max |ours - official| = {diff:.3g}",
              flush=True)
    rows = []
    for n in nets:
        for h, w in sizes:
            for task in tasks:
                t = time.perf_counter()
                new = run_config(n, h, w, task, args, device, official.get(n))
                rows += new
                best = max(new, key=lambda r: r["images_per_s"])
                print(f"  {n} {h}x{w} {task}: {len(new)} runs in {time.perf_counter() - t:.0f} s; best "
                      f"{best['model']} {best['mode']} {best['images_per_s']:.2f} images/s", flush=True)
    header += f" | load average at end {os.getloadavg()[0]:.2f}"
    report(rows, header, describe_fast(device))
    if args.json:
        args.json.write_text(json.dumps({"header": header, "fast": describe_fast(device), "rows": rows}, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
