"""One command that checks the engine's accelerator paths on this machine and prints what it measured.

Made for a GPU machine that is available for a few minutes: every check is small, each prints one PASS / FAIL
line with its numbers, and the throughput table of ``train_step.py`` comes last. The same checks run on CPU
(``--device cpu``; fp16 is then skipped and DDP uses gloo), which is how the script itself is tested.

    python benchmarks/device_check.py                   # CUDA when available, else CPU
    python benchmarks/device_check.py --skip-benchmark  # the checks only

Checks:

1. ``norm``: domadapt's channels_last instance norm (per-sample batch norm) against ``F.instance_norm`` on
   contiguous tensors, in fp32, outputs and input gradients, batches 1 and 3, both gradient layouts.
2. ``norms``: ``method.checkpoint: norms`` (a residual block keeping two maps, ``domadapt.nets.residual``)
   against the stock block: output, input and filter gradients, in fp32 in both layouts and under autocast in
   bf16 (and fp16 on CUDA).
3. ``precision:<name>``: a whole tiny MDI run through ``domadapt.api.fit`` (the trainer: autocast, GradScaler
   for fp16, fused Adam, channels_last, checkpoints) for every precision the device has; the first logged step's
   losses against the fp32 channels-first run, within the test suite's stated tolerance for bf16 (5 % relative,
   0.02 absolute; the generator total and triplet terms 10 %) and the same for fp16. Later steps are not
   compared: a different rounding sends adversarial training down a different path.
4. ``ddp``: ``torchrun`` with two processes on two GPUs (or one process on one GPU; NCCL either way; gloo on
   CPU) trains the tiny recipe and writes its checkpoint.
5. ``benchmark``: ``benchmarks/train_step.py`` at 128x128x3 batch 1 (the paper's setting) and 32x32x1 batch 16,
   ``released`` against ``fast``.

Exit status 0 when every check passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
import torch.nn.functional as F
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from domadapt.api import fit, prepare_run_dir  # noqa: E402
from domadapt.nets import InstanceNorm2d, ResnetBlock, set_checkpointing  # noqa: E402
from domadapt.recipe import parse_recipe  # noqa: E402
from domadapt.testing import tiny_recipe_data  # noqa: E402
from domadapt.hardware import cpu_summary  # noqa: E402
from domadapt.train.precision import cpu_has_native_bf16, resolve_device, skip_unusable_triton  # noqa: E402

RESULTS: list[tuple[str, bool, str]] = []


def report(name: str, ok: bool, detail: str) -> None:
    RESULTS.append((name, ok, detail))
    print(f"{'PASS' if ok else 'FAIL'} {name}: {detail}", flush=True)


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.detach().double(), b.detach().double()
    return float((a - b).norm() / b.norm().clamp_min(1e-30))


def check_norm(device: torch.device) -> None:
    g = torch.Generator().manual_seed(0)
    worst = 0.0
    for batch in (1, 3):
        x = torch.randn(batch, 16, 12, 12, generator=g).to(device)
        up = torch.randn(batch, 16, 12, 12, generator=g).to(device)
        ref_x = x.clone().requires_grad_(True)
        ref = F.instance_norm(ref_x, eps=1e-5)
        ref.backward(up)
        for grad_layout in (torch.channels_last, torch.contiguous_format):
            cl_x = x.contiguous(memory_format=torch.channels_last).requires_grad_(True)
            out = InstanceNorm2d(16)(cl_x)
            out.backward(up.contiguous(memory_format=grad_layout))
            worst = max(worst, rel(out, ref), rel(cl_x.grad, ref_x.grad))
    report("norm", worst < 1e-4, f"channels_last instance norm vs F.instance_norm, worst relative error "
                                 f"{worst:.2e} over outputs and input gradients (tolerance 1e-4)")


def check_lean_blocks(device: torch.device) -> None:
    """``method.checkpoint: norms`` on the device: a residual block's output and the gradients of its input and
    filters against the stock block's, in fp32 in both layouts and under each autocast dtype of the device."""
    import copy

    g = torch.Generator().manual_seed(0)
    stock = ResnetBlock(16).to(device)
    lean = copy.deepcopy(stock)
    set_checkpointing(lean, "norms")
    x = torch.randn(2, 16, 12, 12, generator=g).to(device)
    up = torch.randn(2, 16, 12, 12, generator=g).to(device)
    dtypes = [None, torch.bfloat16] + ([torch.float16] if device.type == "cuda" else [])
    worst = {}
    for fmt in (torch.contiguous_format, torch.channels_last):
        for dtype in dtypes:
            got = []
            for net in (stock, lean):
                net.zero_grad(set_to_none=True)
                xi = x.clone(memory_format=fmt).requires_grad_(True)
                with torch.autocast(device.type, dtype=dtype or torch.bfloat16, enabled=dtype is not None):
                    y = net(xi)
                y.float().backward(up)
                filters = [m.weight.grad for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
                got.append([y, xi.grad, *filters])
            name = "fp32" if dtype is None else str(dtype).replace("torch.", "")
            err = max(rel(a, b) for a, b in zip(got[1], got[0]))
            worst[name] = max(worst.get(name, 0.0), err)
    bounds = {"fp32": 1e-5, "bfloat16": 3e-2, "float16": 5e-3}
    ok = all(err < bounds[name] for name, err in worst.items())
    report("norms", ok, "residual block with two maps kept vs the stock block, worst relative error (output, input "
                        "and filter gradients, both layouts): " + ", ".join(
                            f"{name} {err:.2e} (tolerance {bounds[name]:g})" for name, err in worst.items()))


def _tiny(device: torch.device, precision: str, channels_last: bool) -> dict:
    data = tiny_recipe_data(method={"name": "mdi", "ngf": 8, "nef": 8, "ndf": 8, "n_blocks": 2,
                                    "invariant_blocks": 3, "n_layers_d": 2})
    data["train"] = {**data["train"], "device": device.type, "precision": precision,
                     "channels_last": channels_last, "epochs": 1, "decay_epochs": 0}
    return data


def _first_step(data: dict, run: Path) -> tuple[dict, float]:
    t0 = time.perf_counter()
    fit(parse_recipe(data), run, show_progress=False)
    first = json.loads((run / "metrics.jsonl").read_text().splitlines()[0])
    return first, time.perf_counter() - t0


def check_precisions(device: torch.device, work: Path) -> None:
    ref, _ = _first_step(_tiny(device, "fp32", False), work / "fp32_contiguous")
    names = ["fp32", "bf16"] + (["fp16"] if device.type == "cuda" else [])
    if device.type == "cuda" and not torch.cuda.is_bf16_supported():
        names.remove("bf16")
    if device.type == "cpu" and not cpu_has_native_bf16():
        print("note: this CPU has no native bf16; bf16 runs emulated (slow, still checked)")
    for name in names:
        run = work / f"{name}_channels_last"
        try:
            got, seconds = _first_step(_tiny(device, name, True), run)
        except Exception as exc:  # a failure here is the finding; report it and go on
            report(f"precision:{name}", False, f"{type(exc).__name__}: {exc}")
            continue
        tol_rel, tol_abs = (1e-4, 1e-5) if name == "fp32" else (0.05, 0.02)
        bad = []
        for key, value in ref.items():
            if key in ("step", "epoch", "lr", "pairs_per_s"):
                continue
            loose = 2.0 if (key.startswith("triplet") or key == "G_total") and name != "fp32" else 1.0
            if abs(got[key] - value) > loose * (tol_rel * abs(value) + tol_abs):
                bad.append(f"{key} {got[key]:.5f} vs {value:.5f}")
        ckpt = (run / "checkpoints" / "last.pt").exists()
        report(f"precision:{name}", not bad and ckpt,
               f"first step's losses vs fp32 channels-first within {tol_rel:g} rel / {tol_abs:g} abs"
               f"{' (triplet and total x2)' if name != 'fp32' else ''}: "
               f"{'all within' if not bad else '; '.join(bad)}; checkpoint written: {ckpt}; {seconds:.1f} s")


def check_ddp(device: torch.device, work: Path) -> None:
    procs = min(2, torch.cuda.device_count()) if device.type == "cuda" else 2
    data = _tiny(device, "auto" if device.type == "cuda" else "fp32", True)
    data["losses"]["adversarial"] = {"weight": 1.0, "pool_size": 0}
    data["train"]["batch_size"] = 1
    recipe = work / "ddp.yaml"
    recipe.write_text(yaml.safe_dump(data))
    run = work / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={procs}", "--master_addr=127.0.0.1",
           "--master_port=29517", "-m", "domadapt", "fit", str(recipe), "--out", str(run), "--quiet"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    ok = proc.returncode == 0 and (run / "checkpoints" / "last.pt").exists()
    backend = "nccl" if device.type == "cuda" else "gloo"
    tail = "" if ok else " | " + (proc.stderr.strip().splitlines() or ["(no stderr)"])[-1]
    report("ddp", ok, f"torchrun, {procs} process(es), {backend}: exit {proc.returncode} in "
                      f"{time.perf_counter() - t0:.1f} s{tail}")


def _tiny_fdn(device: torch.device, precision: str, channels_last: bool) -> dict:
    shapes = {"name": "synthetic_shapes", "size": 128, "count": 4}
    return {"name": "fdn_check", "seed": 0,
            "data": {"domains": {f"d{i}": {**shapes, "domain": "AB"[i % 2], "seed": i} for i in range(3)},
                     "image_size": 128, "channels": 3, "augment": [{"name": "flip"}, {"name": "perspective"}]},
            "method": {"name": "fdn", "base": 8, "place_channels": 8, "appearance_dim": 4},
            "losses": {"reconstruction": {"weight": 1.0}, "appearance_compat": {"weight": 0.003},
                       "place_domain": {"weight": 0.01}},
            "train": {"epochs": 1, "decay_epochs": 0, "batch_size": 2, "steps_per_epoch": 2, "device": device.type,
                      "precision": precision, "channels_last": channels_last, "log_every": 1, "sample_every": 0,
                      "beta1": 0.9, "weight_decay": 1e-5, "discriminator": {"lr": 1e-4}}}


def check_fdn(device: torch.device, work: Path) -> None:
    """FDN over three domains: the fast path's first step against fp32 channels-first, and its checkpoint."""
    ref, _ = _first_step(_tiny_fdn(device, "fp32", False), work / "fdn_fp32")
    run = work / "fdn_fast"
    got, seconds = _first_step(_tiny_fdn(device, "auto", True), run)
    keys = ("reconstruction_all", "appearance_compat_all", "place_domain_all", "D_app", "D_place")
    bad = [f"{k} {got[k]:.5f} vs {ref[k]:.5f}" for k in keys if abs(got[k] - ref[k]) > 0.05 * abs(ref[k]) + 0.02]
    ckpt = (run / "checkpoints" / "last.pt").exists()
    report("fdn", not bad and ckpt, f"3 domains, precision auto + channels_last, first step vs fp32 within 5 % + "
                                    f"0.02: {'all within' if not bad else '; '.join(bad)}; checkpoint written: "
                                    f"{ckpt}; {seconds:.1f} s")


def check_resume(device: torch.device, work: Path) -> None:
    """Stop a run on the device, resume it through its next checkpoints (image pools restored from a checkpoint
    read on the CPU must join the device), and compare with the uninterrupted run; then the memory estimate."""
    from domadapt.train.checkpoint import load_checkpoint
    from domadapt.train.memory import available_memory, estimate_step_memory
    from domadapt.train.trainer import Trainer

    data = _tiny(device, "fp32", False)
    data["train"] = {**data["train"], "epochs": 2, "decay_epochs": 1, "checkpoint_every": 2}
    t0 = time.perf_counter()
    try:
        fit(parse_recipe(data), work / "resume_full", show_progress=False)
        part = work / "resume_part"
        prepare_run_dir(part, parse_recipe(data))
        Trainer(parse_recipe(data), part, show_progress=False, stop_at_step=5).fit()
        Trainer(parse_recipe(data), part, resume=True, show_progress=False).fit()
    except Exception as exc:
        report("resume", False, f"{type(exc).__name__}: {exc}")
        return
    a = load_checkpoint(work / "resume_full" / "checkpoints" / "last.pt")["method"]
    b = load_checkpoint(part / "checkpoints" / "last.pt")["method"]
    worst = max(rel(a[k].float(), b[k].float()) for k in a if a[k].is_floating_point())
    last = load_checkpoint(part / "checkpoints" / "last.pt")["step"]
    report("resume", worst < 1e-4, f"stopped at step 5, resumed to step {last} with pools on {device.type}: "
                                   f"largest relative weight difference vs the uninterrupted run {worst:.2e}; "
                                   f"{time.perf_counter() - t0:.1f} s")
    est = estimate_step_memory(parse_recipe(_tiny(device, "auto", True)))
    free, what = available_memory(device)
    report("memory", free is not None, f"tiny step estimated {est.describe()}; {free / 2 ** 30 if free else 0:.1f} "
                                       f"GiB {what}")


def run_benchmark(device: torch.device, sizes: list[str]) -> None:
    cmd = [sys.executable, str(ROOT / "benchmarks" / "train_step.py"), "--device", device.type, "--sizes", *sizes,
           "--modes", "released", "fast"]
    print("$", " ".join(cmd[1:]), flush=True)
    proc = subprocess.run(cmd, text=True, timeout=540)
    report("benchmark", proc.returncode == 0, f"train_step.py exit {proc.returncode}")
    cmd = [sys.executable, str(ROOT / "benchmarks" / "fdn.py"), "--device", device.type, "--steps", "5"]
    print("$", " ".join(cmd[1:]), flush=True)
    proc = subprocess.run(cmd, text=True, timeout=300)
    report("benchmark:fdn", proc.returncode == 0, f"fdn.py exit {proc.returncode}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", choices=["auto", "cuda", "cpu"], default="auto")
    ap.add_argument("--skip-benchmark", action="store_true")
    ap.add_argument("--sizes", nargs="+", default=["128:3:1", "32:1:16:recipe=recipes/digits_embedded.yaml"],
                    help="train_step.py sizes for the benchmark")
    args = ap.parse_args()
    device = resolve_device(args.device)
    skip_unusable_triton()
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    print(f"torch {torch.__version__} | device {device} ({name}) | cpu {cpu_summary()} | cuda {torch.version.cuda} | "
          f"cudnn {torch.backends.cudnn.version() if device.type == 'cuda' else '-'}", flush=True)
    with tempfile.TemporaryDirectory(prefix="domadapt_device_check_") as tmp:
        work = Path(tmp)
        checks = {"norm": lambda: check_norm(device), "norms": lambda: check_lean_blocks(device),
                  "precision": lambda: check_precisions(device, work),
                  "ddp": lambda: check_ddp(device, work), "fdn": lambda: check_fdn(device, work),
                  "resume": lambda: check_resume(device, work)}
        for check_name, check in checks.items():
            try:
                check()
            except Exception as exc:  # an unexpected failure is a finding too: report it, run the rest
                report(check_name, False, f"{type(exc).__name__}: {exc}")
    if not args.skip_benchmark:
        run_benchmark(device, args.sizes)
    failed = [n for n, ok, _ in RESULTS if not ok]
    print(f"{len(RESULTS) - len(failed)} of {len(RESULTS)} checks passed" + (f"; failed: {', '.join(failed)}"
                                                                           if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
