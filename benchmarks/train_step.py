#!/usr/bin/env python
"""MDI training-step benchmark: throughput (image pairs/s), peak memory and FLOPs, `released` vs `fast` mode.

released: fp32 eager, contiguous, plus the released MDII code's extra forward passes (x_aa, x_bb and M on them,
    in the loss with weight 0 so their backward runs too); M still sees A and B in one batch, unlike that code.
fast: bf16 autocast where the CPU has native bf16 (CUDA: AMP), the layout train.channels_last: auto measures
    (channels_last or contiguous, whichever runs the generator update faster here), only the passes the losses read.
fast_ckpt_norms / _convs / _blocks / _nets: fast plus activation checkpointing (method.checkpoint:
    norms / convs / blocks / nets); their FLOP counts include the recomputed forward passes (norms and convs
    recompute none).
Both: the paper's losses and the trainer's step (G update with D frozen, then D update, Adam). Inputs are random
tensors in [-1, 1]. Each (size, mode) runs in a fresh subprocess, so its ru_maxrss is its own. See README.md.
--released-code PATH also times the released MDII code itself in the same run (benchmarks/released_mdii.py).
--isa avx2 runs every process (the released code's too) as on an AVX2-only x86 CPU: oneDNN, PyTorch's kernels and
MKL limited to AVX2 (ONEDNN_MAX_CPU_ISA, ATEN_CPU_CAPABILITY, MKL_ENABLE_INSTRUCTIONS), so `auto` picks fp32.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import resource
import statistics
import subprocess
import sys
import time

MARK = "@@RESULT "
DEFAULT_SIZES = ["128:3:1", "32:1:16:recipe=recipes/digits_embedded.yaml"]
PAPER_LOSSES = {"adversarial": {"weight": 1.0, "mode": "lsgan"}, "cycle": {"weight": 10.0},
                "domain": {"weight": 1.0}, "ssim_disc": {"weight": 0.1}, "triplet_divs": {"weight": 0.1}}
# Quoted in the issue for the released MDII code at 128x128, batch 1, fp32, on this machine: NOT measured here.
REFERENCE = {"s_per_step": 7.0, "pairs_per_s": 0.14, "gflop_per_step": 791.0, "peak_gb": 4.7}
# method.checkpoint of each mode
CHECKPOINT = {"released": "none", "fast": "none", "fast_ckpt_norms": "norms", "fast_ckpt_convs": "convs",
              "fast_ckpt_blocks": "blocks", "fast_ckpt_nets": "nets"}
TARGET = {"pairs_per_s": 3 * REFERENCE["pairs_per_s"], "peak_gb": 1.5}
# --isa LEVEL: the environment that limits every library's instructions to LEVEL, read at their start-up
ISA_ENV = {"avx2": {"ONEDNN_MAX_CPU_ISA": "AVX2", "ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"},
           "avx512": {"ONEDNN_MAX_CPU_ISA": "AVX512_CORE", "ATEN_CPU_CAPABILITY": "avx512",
                      "MKL_ENABLE_INSTRUCTIONS": "AVX512"}}


def parse_size(text: str) -> dict:
    """SIZE:CHANNELS:BATCH[:key=val,...]: MDI method options, or recipe=PATH for a recipe's method section (plus
    any key=val after it); none given means the full-size nets."""
    import yaml  # option values as YAML scalars: 32, 0.02, instance
    parts = text.split(":", 3)
    if len(parts) < 3:
        raise argparse.ArgumentTypeError(f"size {text!r} is not SIZE:CHANNELS:BATCH[:key=val,...]")
    nets = {}
    for key, value in (kv.split("=", 1) for kv in (parts[3].split(",") if len(parts) > 3 else []) if kv):
        if key == "recipe":
            path = value if os.path.exists(value) else os.path.join(os.path.dirname(__file__), "..", value)
            with open(path) as fh:
                nets.update({k: v for k, v in yaml.safe_load(fh)["method"].items() if k != "name"})
        else:
            nets[key] = yaml.safe_load(value)
    return {"size": int(parts[0]), "channels": int(parts[1]), "batch": int(parts[2]), "nets": nets, "spec": text}


def rss_kib() -> int:  # the current RSS
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def rss_split_kib() -> dict:
    """Resident memory by kind from /proc/self/status: file-backed (shared libraries) and anonymous."""
    out = {}
    with contextlib.suppress(OSError), open("/proc/self/status") as fh:
        for ln in fh:
            if ln.startswith(("RssAnon:", "RssFile:")):
                out[ln.split(":")[0]] = int(ln.split()[1])
    return out


@functools.lru_cache(maxsize=1)
def _mallinfo2():
    """glibc's ``mallinfo2`` as a ctypes function (looked up once: it is sampled every millisecond), or None."""
    import ctypes

    class MallInfo2(ctypes.Structure):
        _fields_ = [(n, ctypes.c_size_t) for n in
                    "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()]

    try:
        fn = ctypes.CDLL(None).mallinfo2
    except (OSError, AttributeError):
        return None
    fn.restype = MallInfo2
    return fn


def heap_in_use():
    """glibc's bytes in use (mallinfo2: arenas + mmapped chunks), or None where there is no mallinfo2 or another
    allocator serves malloc (one preloaded with LD_PRELOAD: glibc's arenas then hold next to nothing)."""
    fn = _mallinfo2()
    if fn is None:
        return None
    m = fn()
    if m.arena + m.hblkhd < 1 << 20:
        return None
    return m.uordblks + m.hblkhd


def peak_heap_in_use(run) -> int:
    """The peak of :func:`heap_in_use` during ``run()``, sampled every millisecond from a thread."""
    import threading
    state = {"peak": heap_in_use(), "run": True}

    def loop():
        while state["run"]:
            state["peak"] = max(state["peak"], heap_in_use())
            time.sleep(0.001)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        run()
    finally:
        state["run"] = False
        thread.join()
    return state["peak"]


# --------------------------------------------------------------------------------------------- workers
_TORCH_IMPORT: dict = {}  # the RSS right after `import torch`, and the build


def setup_torch(args):
    first = "torch" not in sys.modules
    import torch
    if first:  # what torch's libraries and their start-up hold before anything of ours is built
        _TORCH_IMPORT.update(rss_kib=rss_kib(), version=torch.__version__, cuda=torch.version.cuda)
    from domadapt.train.precision import resolve_device, skip_unusable_triton
    torch.set_num_threads(args.threads)
    skip_unusable_triton()  # as the trainer does (a no-op where a GPU is visible)
    return torch, resolve_device(args.device)


def sync(torch, device):
    return torch.cuda.synchronize(device) if device.type == "cuda" else None


def step_worker(args, cfg: dict, mode: str) -> dict:
    torch, device = setup_torch(args)
    from domadapt.recipe import parse_recipe
    from domadapt.testing import tiny_recipe_data
    from domadapt.train.precision import resolve_precision
    from domadapt.nets.winograd import computes_winograd
    from domadapt.train.layout import measure_channels_last
    from domadapt.train.trainer import DiscriminatorStep, GeneratorStep, build_method, make_adam

    fast = mode.startswith("fast")
    s, c, b = cfg["size"], cfg["channels"], cfg["batch"]
    shapes = {"name": "synthetic_shapes", "size": s, "count": 4, "channels": min(c, 3)}
    data = tiny_recipe_data(
        method={"name": "mdi", **cfg["nets"], "checkpoint": CHECKPOINT[mode]}, losses=PAPER_LOSSES,
        data={"source": {**shapes, "domain": "A"}, "target": {**shapes, "domain": "B"}, "image_size": s,
              "channels": c, "flip": False},
        train={"batch_size": b, "device": args.device, "precision": "auto" if fast else "fp32",
               "channels_last": "auto" if fast else False,
               "convolution": cfg.get("convolution", "direct") if fast else "direct"})
    recipe = parse_recipe(data, origin="benchmarks/train_step.py")
    precision = resolve_precision(recipe.train.precision, device)
    method = build_method(recipe).to(device)
    losses = [(spec.name, spec.weight, spec.cls(spec.config)) for spec in recipe.losses]
    for i, (_, _, loss) in enumerate(losses):  # seeded as the trainer seeds them
        for j, pool in enumerate(getattr(loss, "pools", {}).values()):
            pool.generator.manual_seed(recipe.seed * 1000 + i * 10 + j)
    gen_step, disc_step = GeneratorStep(method, losses), DiscriminatorStep(method, losses)
    t = recipe.train
    def adam(params):  # fast: the trainer's optimiser (fused Adam); released: torch's default kernel, as that code
        betas = (t.beta1, t.beta2)
        return make_adam(params, t.lr, betas, device) if fast else torch.optim.Adam(params, lr=t.lr, betas=betas)

    opt_g, opt_d = adam(gen_step.parameters()), adam(disc_step.parameters())
    scaler_g = torch.amp.GradScaler(device.type, enabled=precision.uses_scaler)
    scaler_d = torch.amp.GradScaler(device.type, enabled=precision.uses_scaler)
    method.train()
    sync(torch, device)
    base_rss, base_split, base_heap = rss_kib(), rss_split_kib(), heap_in_use()
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
        base_cuda = torch.cuda.memory_allocated(device)
    layout = None
    if fast:  # train.channels_last: auto, as the trainer resolves it before the first step (in the peak memory)
        t_layout = time.perf_counter()
        layout = measure_channels_last(method, losses, ((b, c, s, s),) * 2, device, precision)
        layout_s = time.perf_counter() - t_layout
    fmt = torch.channels_last if layout and layout.channels_last else torch.contiguous_format
    method.to(memory_format=fmt)  # in place: the optimisers keep their parameters
    g = torch.Generator().manual_seed(0)
    n_steps = args.steps or (5 if s >= 64 else 10)
    pairs = [tuple((torch.rand(b, c, s, s, generator=g) * 2 - 1).to(device).contiguous(memory_format=fmt)
                   for _ in range(2)) for _ in range(min(n_steps + args.warmup, 8))]

    def set_d(flag):
        for p in disc_step.parameters():
            p.requires_grad_(flag)

    def update(opt, scaler, loss):
        if not fast:  # the released code zeroes before backward: gradients live on until the next one
            opt.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
        if fast:  # the trainer drops spent gradients at once
            opt.zero_grad(set_to_none=True)

    def step(x_a, x_b, autocast=True):
        amp = precision.autocast() if autocast else contextlib.nullcontext()
        set_d(False)
        with amp:
            total, _, ctx = gen_step(x_a, x_b)
            if not fast:  # the released code's unused forward passes, in the graph with weight 0
                M = method.M
                extra = ctx.x_aa.mean() + ctx.x_bb.mean() + M(ctx.x_aa)[0].mean() + M(ctx.x_bb)[0].mean()
                total = total + 0 * extra.float()
        float(total.detach())  # the trainer's finiteness check (a device sync)
        update(opt_g, scaler_g, total)
        set_d(True)
        with amp:
            d_total, _ = disc_step(ctx)
        float(d_total.detach())
        update(opt_d, scaler_d, d_total)

    for i in range(args.warmup):
        step(*pairs[i % len(pairs)])
    times = []
    sync(torch, device)
    t_all = time.perf_counter()
    for i in range(n_steps):
        t0 = time.perf_counter()
        step(*pairs[(args.warmup + i) % len(pairs)])
        sync(torch, device)
        times.append(time.perf_counter() - t0)
    wall = time.perf_counter() - t_all
    out = {"size": cfg["spec"], "nets": cfg["nets"], "mode": mode, "precision": precision.name,
           "layout": "channels_last" if fmt == torch.channels_last else "contiguous", "steps": n_steps, "batch": b,
           # what the 3x3 stride-1 convolutions computed by: Winograd only in fp32 on the CPU (else direct)
           "convolution": "winograd" if computes_winograd(recipe.train.convolution, device.type, precision.name)
           else "direct",
           "convolution_asked": recipe.train.convolution,
           "median_s": statistics.median(times), "mean_s": wall / n_steps, "times": times, "base_rss_kib": base_rss,
           "peak_rss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}  # KiB on Linux
    out["growth_rss_kib"] = out["peak_rss_kib"] - base_rss
    if layout is not None:
        out["layout_measured_s"] = layout.seconds  # seconds per generator update of each layout
        out["layout_measure_wall_s"] = layout_s
    out["pairs_per_s"] = b / out["mean_s"]
    if device.type == "cuda":
        out["cuda_peak_bytes"] = torch.cuda.max_memory_allocated(device)
        out["cuda_growth_bytes"] = out["cuda_peak_bytes"] - base_cuda
    out["base_rss_split_kib"] = base_split
    from domadapt.hardware import cpu_summary
    out["cpu"] = cpu_summary()  # as this process sees it: with --isa, the limit and PyTorch's kernel level
    if _TORCH_IMPORT:
        out["torch_import"] = dict(_TORCH_IMPORT)
    if base_heap is not None and device.type == "cpu":
        # What the allocator maps against what is in use: one more step (untimed, after the peak reading) with
        # glibc's bytes in use sampled.
        out["base_heap_in_use_bytes"] = base_heap
        out["heap_in_use_peak_bytes"] = peak_heap_in_use(lambda: step(*pairs[0]))
    # FLOPs of one whole step (G and D, forward and backward), in fp32, after timing and the memory reading (the
    # counter's import would load triton where skip_unusable_triton did not keep it out).
    from torch.utils.flop_counter import FlopCounterMode
    with FlopCounterMode(display=False) as counter:
        step(*pairs[0], autocast=False)
    out["gflop_per_step"] = counter.get_total_flops() / 1e9
    out["gflop_per_s"] = out["gflop_per_step"] / out["mean_s"]
    if args.profile:
        out["profile"] = profile_step(torch, lambda: step(*pairs[0]))
    return out


def _conv_call(name: str, shapes: list, args: list) -> dict | None:
    """The input and weight shapes and the arguments of one profiled ``aten::convolution`` (forward) or
    ``aten::convolution_backward`` call (``mask``: which gradients it computes; None for a forward call). None for
    other ops or calls whose arguments were not recorded."""
    try:
        if name == "aten::convolution":
            (x, w), (stride, padding, dilation, transposed, _, groups), mask = shapes[:2], args[3:9], None
        elif name == "aten::convolution_backward":
            (x, w), (stride, padding, dilation, transposed, _, groups, mask) = shapes[1:3], args[4:11]
        else:
            return None
    except (TypeError, ValueError, IndexError):
        return None
    return {"x": list(x), "w": list(w), "stride": list(stride), "padding": padding, "dilation": dilation,
            "transposed": bool(transposed), "groups": groups, "mask": mask}


def conv_flops(name: str, shapes: list, args: list) -> tuple[str, float] | None:
    """(direction, FLOPs) of one profiled ``aten::convolution`` (forward) or ``aten::convolution_backward`` call
    from its recorded input shapes and arguments; direction is ``fwd``, ``grad input``, ``grad weight`` or
    ``grad input+weight``. None for other ops or calls whose arguments were not recorded."""
    call = _conv_call(name, shapes, args)
    if call is None:
        return None
    x, w, mask = call["x"], call["w"], call["mask"]
    try:
        n, c_in, *spatial = x
        k = 1
        for d in w[2:]:
            k *= d
        if call["transposed"]:  # every input pixel meets the whole kernel: 2 * N * Cin * H * W * Cout/g * kh * kw
            per = 2 * n * c_in
            for d in spatial:
                per *= d
            flops = per * w[1] * k
        else:
            out = [(size + 2 * p - dil * (kd - 1) - 1) // st + 1
                   for size, p, dil, kd, st in zip(spatial, call["padding"], call["dilation"], w[2:], call["stride"])]
            per = 2 * n * w[0]
            for d in out:
                per *= d
            flops = per * (c_in // call["groups"]) * k
    except (TypeError, ValueError, IndexError):
        return None
    if mask is None:
        return "fwd", float(flops)
    parts = [part for part, on in zip(("input", "weight"), mask[:2]) if on]
    if not parts:
        return None
    return "grad " + "+".join(parts), float(flops * len(parts))


def conv_table(events) -> list[dict]:
    """The step's convolutions grouped by direction and shape: calls, inclusive ms, GFLOP and GFLOP/s each."""
    groups: dict[tuple, dict] = {}
    for e in events:
        args = list(getattr(e, "concrete_inputs", []) or [])
        found = conv_flops(e.name, e.input_shapes, args)
        if found is None:
            continue
        direction, flops = found
        call = _conv_call(e.name, e.input_shapes, args)
        key = (direction, tuple(call["x"]), tuple(call["w"]), tuple(call["stride"]), call["transposed"])
        g = groups.setdefault(key, {"direction": direction, "input": call["x"], "weight": call["w"],
                                    "stride": call["stride"], "transposed": call["transposed"], "calls": 0,
                                    "ms": 0.0, "gflop": 0.0})
        g["calls"] += 1
        g["ms"] += e.cpu_time_total / 1e3
        g["gflop"] += flops / 1e9
    rows = sorted(groups.values(), key=lambda g: -g["ms"])
    for g in rows:
        g["gflop_per_s"] = g["gflop"] / (g["ms"] / 1e3) if g["ms"] else 0.0
    return rows


def profile_step(torch, run) -> dict:
    from torch.profiler import ProfilerActivity, profile
    acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if torch.cuda.is_available() else [])
    with profile(activities=acts, record_shapes=True) as prof:
        run()
    convs = conv_table(prof.events())
    events = [(e.key, e.self_cpu_time_total / 1e3) for e in prof.key_averages()]
    total = sum(ms for _, ms in events) or 1e-9
    top = sorted(events, key=lambda e: -e[1])[:8]

    def share(*words):
        return sum(ms for k, ms in events if any(w in k for w in words)) / total

    return {"total_self_ms": total, "top": [{"op": k, "self_ms": ms, "share": ms / total} for k, ms in top],
            "convs": convs,
            "conv_share": share("conv"), "copy_share": share("aten::copy_", "aten::to", "contiguous"),
            "pad_share": share("reflection_pad"), "norm_share": share("batch_norm", "instance_norm")}


def conv_worker(args) -> dict:
    torch, device = setup_torch(args)
    from torch.utils.flop_counter import FlopCounterMode
    from domadapt.train.precision import resolve_precision
    fast_prec = resolve_precision("auto", device)
    out = {}
    for name, fmt, prec in (("fp32 contiguous", torch.contiguous_format, None),
                            (f"{fast_prec.name} channels_last", torch.channels_last, fast_prec)):
        conv = torch.nn.Conv2d(64, 64, 3, padding=1).to(device).to(memory_format=fmt)
        x = torch.randn(2, 64, 128, 128, device=device).contiguous(memory_format=fmt).requires_grad_(True)
        amp = prec.autocast if prec else contextlib.nullcontext

        def run():
            with amp():
                y = conv(x)
            y.backward(torch.ones_like(y))

        with FlopCounterMode(display=False) as counter:
            run()
        times = []
        for _ in range(13):  # 3 warm-up calls, then 10 timed
            sync(torch, device)
            t0 = time.perf_counter()
            run()
            sync(torch, device)
            times.append(time.perf_counter() - t0)
        times = times[3:]
        ms, best = statistics.median(times), min(times)
        out[name] = {"gflop": counter.get_total_flops() / 1e9, "median_s": ms, "best_s": best,
                     "tflop_per_s": counter.get_total_flops() / ms / 1e12,
                     "best_tflop_per_s": counter.get_total_flops() / best / 1e12}
    return out


def worker_main(args):
    job = json.loads(args.worker)
    res = conv_worker(args) if job["kind"] == "conv" else step_worker(args, job["cfg"], job["mode"])
    print(MARK + json.dumps(res), flush=True)


# ---------------------------------------------------------------------------------------------- parent
def spawn(args, job: dict) -> dict:
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", json.dumps(job), "--threads", str(args.threads),
           "--device", args.device, "--warmup", str(args.warmup)]
    cmd += (["--steps", str(args.steps)] if args.steps else []) + (["--profile"] if args.profile else [])
    proc = subprocess.run(cmd, capture_output=True, text=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(MARK)]
    if proc.returncode or not lines:
        sys.stderr.write(proc.stdout + proc.stderr)
        return {"error": f"worker exited with {proc.returncode}", **job}
    return json.loads(lines[-1][len(MARK):])


def short(spec: str) -> str:
    nets = spec.split(":", 3)[3] if spec.count(":") > 2 else ""
    name = os.path.basename(nets.split("recipe=")[1].split(",")[0]).rsplit(".", 1)[0] if "recipe=" in nets else "own"
    return ":".join(spec.split(":")[:3]) + (f" ({name} nets)" if nets else " (full nets)")


def label(r: dict) -> str:
    """A result's mode, with the convolution algorithm where it is not the direct one."""
    asked = r.get("convolution_asked", r.get("cfg", {}).get("convolution", "direct"))
    ran = r.get("convolution", asked)
    return r["mode"] + ("" if asked == "direct" else f" ({asked})" if ran == asked else f" ({asked} asked: {ran})")


def peak_bytes(r: dict) -> float:
    return r.get("cuda_peak_bytes", r["peak_rss_kib"] * 1024)


def report(header: dict, conv: dict, results: list[dict]) -> None:
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:  # plain text
        Table = None
    cols = ["size:ch:batch", "mode", "precision / layout", "pairs/s", "s/step med", "s/step mean", "GFLOP/step",
            "GFLOP/s", "peak growth", "peak abs"]
    rows = []
    for r in results:
        if "error" in r:
            rows.append([r["cfg"]["spec"], r["mode"], "FAILED: " + r["error"]] + [""] * 7)
            continue
        star = "*" if "cuda_peak_bytes" in r else ""
        growth = f"{r.get('cuda_growth_bytes', r['growth_rss_kib'] * 1024) / 1e9:.2f} GB{star}"
        peak = f"{peak_bytes(r) / 1e9:.2f} GB{star}"
        layout = r["layout"] + (" (auto)" if "layout_measured_s" in r else "")
        rows.append([short(r["size"]), label(r), f"{r['precision']} / {layout}", f"{r['pairs_per_s']:.3f}",
                     f"{r['median_s']:.3f}", f"{r['mean_s']:.3f}", f"{r['gflop_per_step']:.1f}",
                     f"{r['gflop_per_s']:.1f}", growth, peak])
    rows.append(["128:3:1", "QUOTED ref: released MDII", "fp32 (not measured here)", f"{REFERENCE['pairs_per_s']}",
                 f"~{REFERENCE['s_per_step']}", "", f"{REFERENCE['gflop_per_step']:.0f}",
                 f"{REFERENCE['gflop_per_step'] / REFERENCE['s_per_step']:.0f}", "", f"{REFERENCE['peak_gb']} GB"])
    rows.append(["128:3:1", "QUOTED target: fast", "(not measured here)", f">= {TARGET['pairs_per_s']:.2f}", "", "",
                 "", "", "", f"< {TARGET['peak_gb']} GB"])
    by = {(r["size"], label(r)): r for r in results if "error" not in r}
    conv_line = "; ".join(f"{k}: {v['tflop_per_s']:.2f} TFLOP/s at the median {v['median_s'] * 1e3:.1f} ms, best "
                          f"{v['best_tflop_per_s']:.2f} ({v['gflop']:.2f} GFLOP)" for k, v in conv.items())
    if Table:
        table = Table(title="MDI training step (G + D update), random inputs in [-1, 1]")
        for c in cols:
            table.add_column(c, justify="left" if c in cols[:3] else "right")
        for row in rows:
            table.add_row(*row)
        Console(width=200).print(table)
    else:
        print("\t".join(cols))
        for row in rows:
            print("\t".join(row))
    print("peak growth = peak RSS during warm-up + timed steps minus RSS right after the nets and optimisers were "
          "built (* = CUDA max_memory_allocated); pairs/s = batch / mean s/step; released keeps the library's "
          "batching of A and B through M (the released code calls M on each)")
    own = {short(r["size"]): r["nets"] for r in by.values() if r["size"].count(":") > 2}
    print("nets: " + "; ".join(f"{k} = {v}" for k, v in own.items()) if own else "nets: full size only")
    print(f"standalone conv 64->64 3x3 on (2,64,128,128), forward+backward: {conv_line}")
    for (size, mode), r in by.items():
        rel = by.get((size, "released"))
        if mode.startswith("fast") and rel:
            print(f"[{short(size)}] {mode} vs released: {r['pairs_per_s'] / rel['pairs_per_s']:.2f}x "
                  f"pairs/s, {peak_bytes(r) / peak_bytes(rel):.2f}x peak memory, "
                  f"{r['gflop_per_step'] / rel['gflop_per_step']:.2f}x FLOPs")
        if size == "128:3:1" and mode.startswith("fast"):
            print(f"[{size}] {mode} vs QUOTED reference: {r['pairs_per_s'] / REFERENCE['pairs_per_s']:.2f}x pairs/s "
                  f"(target >= 3x), peak {peak_bytes(r) / 1e9:.2f} GB (target < {TARGET['peak_gb']} GB)")
        if r.get("heap_in_use_peak_bytes") is None and mode != "released" and os.environ.get("LD_PRELOAD"):
            print(f"[{short(size)} {mode}] memory: malloc is not glibc's here (LD_PRELOAD="
                  f"{os.environ['LD_PRELOAD']}), so the heap in use is not read")
        elif r.get("heap_in_use_peak_bytes") is not None:
            split = r.get("base_rss_split_kib", {})
            gb = lambda v: f"{v / 1e9:.2f} GB"  # noqa: E731
            base, heap0, heap1 = r["base_rss_kib"] * 1024, r["base_heap_in_use_bytes"], r["heap_in_use_peak_bytes"]
            print(f"[{short(size)} {mode}] memory: {gb(base)} resident after building "
                  f"({gb(split.get('RssFile', 0) * 1024)} file-backed: the libraries), of it {gb(heap0)} glibc heap "
                  f"in use; heap in use peaks at {gb(heap1)} in one more (sampled) step; so of the {gb(peak_bytes(r))} "
                  f"peak RSS about {gb(peak_bytes(r) - (base - heap0) - heap1)} is memory glibc keeps mapped "
                  f"but not in use at that moment")
            ti = r.get("torch_import")
            if ti:
                build = f"a CUDA {ti['cuda']} build" if ti["cuda"] else "a CPU build"
                print(f"[{short(size)} {mode}] of the {gb(base)} after building, {gb(ti['rss_kib'] * 1024)} was "
                      f"resident after `import torch` alone (torch {ti['version']}, {build}"
                      + (", on a machine without a GPU: its CUDA libraries are loaded all the same)"
                         if ti["cuda"] and "cuda_peak_bytes" not in r else ")"))
        p = r.get("profile")
        if p:
            top = ", ".join(f"{e['op']} {e['share']:.0%}" for e in p["top"])
            print(f"[{short(size)} {mode}] profile of one step ({p['total_self_ms'] / 1e3:.2f} s self CPU): "
                  f"convs {p['conv_share']:.0%}, outside convs {1 - p['conv_share']:.0%} (dtype/layout copies "
                  f"{p['copy_share']:.0%}, reflection pad {p['pad_share']:.0%}, norms {p['norm_share']:.0%}); "
                  f"top 8 by self CPU: {top}")
            # the standalone convolution in the step's own precision and layout where it was measured so
            ref = f"{r['precision']} {r['layout']}"
            ref = ref if ref in (conv or {}) else "fp32 contiguous"
            rate = conv.get(ref, {}).get("tflop_per_s") if conv else None
            if p.get("convs"):
                print(f"[{short(size)} {mode}] the step's convolutions by time (inclusive ms of the profiled step; "
                      f"the same run's standalone 3x3 convolution: "
                      + (f"{rate * 1e3:.0f} GFLOP/s {ref}" if rate else "not measured") + "):")
                for g in p["convs"][:12]:
                    kind = "transposed " if g["transposed"] else ""
                    vs = f", {g['gflop_per_s'] / (rate * 1e3):.2f}x standalone" if rate else ""
                    print(f"    {g['direction']:<17} {kind}in {tuple(g['input'])} w {tuple(g['weight'])} stride "
                          f"{tuple(g['stride'])}: {g['calls']} calls, {g['ms']:.0f} ms "
                          f"({g['ms'] / p['total_self_ms']:.0%}), {g['gflop']:.1f} GFLOP, "
                          f"{g['gflop_per_s']:.0f} GFLOP/s{vs}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="+", default=None, type=parse_size,
                    help="SIZE:CHANNELS:BATCH[:key=val,...] with MDI net options or recipe=PATH (its method "
                         "section); no options = full-size nets (ngf=nef=ndf=64, 9+9 blocks, 3-layer D); default: "
                         f"{' '.join(DEFAULT_SIZES)}")
    ap.add_argument("--modes", nargs="+", default=list(CHECKPOINT), choices=list(CHECKPOINT),
                    help="fast_ckpt_norms / _convs / _blocks / _nets = fast + method.checkpoint: norms / convs / "
                         "blocks / nets")
    ap.add_argument("--steps", type=int, default=None, help="timed steps (default 5 at size >= 64, else 10)")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--device", default="auto", choices=["cpu", "cuda", "auto"])
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: the usable cores)")
    ap.add_argument("--profile", action="store_true", help="profile one step per config (top 8 ops by self CPU)")
    ap.add_argument("--released-code", default=None, metavar="PATH",
                    help="a checkout of the released MDII code (sejong-rcv/MDII, outside this repository): its "
                         "training step is timed in the same run (benchmarks/released_mdii.py) at 128x128, batch 1, "
                         "and each fast mode at 128:3:1 is compared with it")
    ap.add_argument("--isa", default=None, choices=list(ISA_ENV),
                    help="run every process with oneDNN, PyTorch's kernels and MKL limited to this instruction set "
                         "(avx2: as on an AVX2-only CPU, where `auto` is fp32; avx512: AVX-512 without bf16); an "
                         "emulation on a newer x86 CPU, not that CPU")
    ap.add_argument("--convolution", nargs="+", default=["direct"], choices=["direct", "winograd"],
                    help="train.convolution of the fast modes: how their 3x3 stride-1 convolutions compute in fp32 "
                         "on the CPU (winograd: F(4x4, 3x3), domadapt.nets.winograd); each fast mode runs with each "
                         "one given; released stays direct")
    ap.add_argument("--json", default=None, help="write every number to this file")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    args.threads = args.threads or len(os.sched_getaffinity(0))
    if args.worker:
        return worker_main(args)
    args.sizes = args.sizes or [parse_size(text) for text in DEFAULT_SIZES]
    if args.isa:  # before torch starts here; every worker and the released code's process inherit it
        os.environ.update(ISA_ENV[args.isa])
    import torch
    from domadapt.hardware import cpu_summary
    from domadapt.train.precision import cpu_has_native_bf16
    header = {"torch": torch.__version__, "threads": args.threads, "cpu": cpu_summary(),
              "native bf16": cpu_has_native_bf16(), "device": args.device,
              "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else "none",
              "isa limit": " ".join(f"{k}={v}" for k, v in ISA_ENV[args.isa].items()) if args.isa else "none",
              "convolution (fast modes)": " ".join(args.convolution),
              "load avg before": round(os.getloadavg()[0], 2)}
    print(" | ".join(f"{k}: {v}" for k, v in header.items()), flush=True)
    conv = spawn(args, {"kind": "conv"})
    released = None
    if args.released_code:
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        from released_mdii import run_released, summary
        t0 = time.perf_counter()
        released = run_released(args.released_code, size=128, steps=args.steps or 5, warmup=args.warmup,
                                threads=args.threads)
        print(f"  ran the released MDII code in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
        print(summary(released), flush=True)
    results = []
    for cfg in args.sizes:
        for mode in args.modes:
            for algorithm in args.convolution if mode.startswith("fast") else ["direct"]:
                t0 = time.perf_counter()
                results.append(spawn(args, {"kind": "step", "cfg": {**cfg, "convolution": algorithm}, "mode": mode}))
                print(f"  ran {cfg['spec']} {mode} ({algorithm}) in {time.perf_counter() - t0:.0f} s",
                      file=sys.stderr, flush=True)
    header["load avg after"] = round(os.getloadavg()[0], 2)  # timings assume an otherwise idle machine
    print(f"load average (1 min) after the run: {header['load avg after']}")
    report(header, conv if "error" not in conv else {}, results)
    if released and "error" not in released:
        for r in results:
            if "error" not in r and r["size"] == "128:3:1":
                print(f"[128:3:1] {label(r)} vs the released MDII code (measured in this run): "
                      f"{r['pairs_per_s'] / released['pairs_per_s']:.2f}x pairs/s ({r['pairs_per_s']:.3f} against "
                      f"{released['pairs_per_s']:.3f}), peak RSS {peak_bytes(r) / 1e9:.2f} GB against "
                      f"{released['peak_rss_kib'] * 1024 / 1e9:.2f} GB, "
                      f"{r['gflop_per_step'] / released['gflop_per_step']:.2f}x its FLOPs")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"header": header, "conv": conv, "results": results, "released_code": released,
                       "quoted_reference": REFERENCE, "quoted_target": TARGET}, fh, indent=2)


if __name__ == "__main__":
    main()
