#!/usr/bin/env python
"""Training-step time of the released MDII code (Han et al., ICRA 2020, github sejong-rcv/MDII), on the CPU.

    python benchmarks/released_mdii.py --code /tmp/mdii_src                  # 128x128, batch 1, 2 + 5 steps
    python benchmarks/released_mdii.py --code /tmp/mdii_src --steps 2 --warmup 1 --json out.json

    from released_mdii import run_released   # with benchmarks/ on sys.path (benchmarks/train_step.py)
    res = run_released("/tmp/mdii_src")       # the worker's dict, or {"error": ..., "stderr_tail": ...}

What it measures: the released ``MDIIGANModel`` (``models/MDII_gan_model.py``) itself, built the way its
``train.py`` builds it (its ``TrainOptions`` parser, ``create_model``, ``model.setup(opt)``: schedulers, network
summary) and stepped the way ``train.py`` steps it: ``set_input`` with a batch, then ``optimize_parameters``
(forward through E, G_A, G_B with the identity and cycle passes, generator + encoder backward with D frozen and its
Adam step, then both discriminators' backward on image-pool fakes and their Adam step). Only
``optimize_parameters`` is timed (``time.perf_counter``): ``--warmup`` steps first, then ``--steps`` timed steps;
``set_input`` is called before each, outside the timer (on the CPU it is a no-op ``.to``). Inputs are random
tensors in [-1, 1] from a seeded ``torch.Generator`` (no data loading, no images). The model runs in a fresh
subprocess of this file (``--worker``), so ``peak_rss_kib`` (``ru_maxrss``, read right after the timed steps) is
the released code's own; ``base_rss_kib`` is the RSS right after the model, its optimisers and schedulers were
built. ``gflop_per_step`` comes from one more step under ``torch.utils.flop_counter.FlopCounterMode`` after the
timing and the memory reading (convolutions and matrix products, forward and backward, 2 per multiply-add).
``pairs_per_s`` is batch / mean s per step. The seeds are those of the released ``train.py`` (torch, NumPy and
``random`` all 12; ``random`` drives the image pools). The timings assume an otherwise idle machine: the result
carries the 1-minute load average before and after the steps (``load_avg_1min``) to show when it was not.

Options: the released ``run/train.sh`` is its paper command. It trains ``--model MDII_gan`` with the ReLU encoder
head (``--aef relu``), the encoder-consistency plus triplet loss on the encoder's middle features
(``--loss_type En+SF``), no style (Gram) loss (``--gamma_identity 0``), no dropout, the encoder features of the
real images rather than of the identity passes (``--no_AA_BB``), experiment name ``MDII`` and visdom on port 8888;
it sets ``--gpu_ids 0`` and a KAIST ``--dataroot``. The README's train command gives the same model (it leaves out
the flags that equal the defaults). Those flags are passed as they are, except: ``--gpu_ids -1`` (CPU),
``--display_id 0`` (no visdom; nothing here builds the visualiser anyway), ``--crop_size SIZE`` (128 is its
default, the network input) with ``--load_size`` at its default ratio (160 for 128; it only sizes the dataset
loader's resize, which is not built), ``--batch_size 1``, ``--input_nc 3 --output_nc 3`` (all defaults, passed to
be explicit), ``--dataroot`` a placeholder (required by the parser, read only by the dataset) and
``--checkpoints_dir`` a temporary folder (see below). Everything else keeps the released defaults:
``resnet_9blocks`` generators (ngf 64) fed by a one-channel ``encoder_9blocks`` encoder (nef 64, no downsampling,
instance norm), 70x70 PatchGAN discriminators (ndf 64, 3 layers), lsgan, lambda_A = lambda_B = 10, lambda_identity
0.5, beta 1, alpha 0.1, delta 0.1 (SSIM), triplet margin 1, image pools of 50, Adam lr 2e-4, betas (0.5, 0.999).
``En+SF`` has no ``M``, so the batch has no ``A_n`` / ``B_n`` negatives (they are added if the loss type has one).
The worker reports every option that differs from the parser's default, and the flags it passed.

Runtime accommodations (all in the worker process; the checkout is never modified):

* The checkout's folder goes first on ``sys.path``, since its packages are top-level ``models``, ``options``,
  ``util`` and ``data``; the worker checks that they were imported from there.
* ``TrainOptions().parse()`` reads ``sys.argv``: the worker sets ``sys.argv`` to ``train.py`` plus the flags above
  while it parses.
* ``parse()`` writes ``train_opt.txt`` under ``checkpoints_dir/name``: ``--checkpoints_dir`` is a temporary
  folder, removed at the end, so nothing is written into the checkout or the working directory.
* Its requirements include ``visdom`` and ``dominate`` (used by ``util/visualizer.py`` and ``util/html.py``, which
  this path does not import): where one is missing, an empty ``types.ModuleType`` stands in for it in
  ``sys.modules`` of the worker only; nothing is installed. The result lists the stubs.
* The released code prints its options and network summary to stdout; the worker sends them to stderr, so its
  stdout is the one ``@@RESULT {json}`` line (the stderr tail comes back in the error dict if the worker fails).
* Nothing else was needed with the torch here (the code asks for torch 1.0.1): it has no unconditional
  ``.cuda()`` on this path (its ``init_net`` and ``BaseModel`` pick the CPU when ``gpu_ids`` is empty).

The checkout must lie outside this repository, fetched, never committed (``--code`` inside it is refused): e.g.
``git clone https://github.com/sejong-rcv/MDII /tmp/mdii_src`` or ``git archive HEAD | tar -x -C /tmp/mdii_src`` of
a fetched copy. Its commit is reported where ``git -C PATH rev-parse HEAD`` answers for a ``PATH/.git``, else null.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import types

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from train_step import MARK, rss_kib  # noqa: E402  (the step benchmark's result line and RSS reading)

HERE = os.path.dirname(os.path.abspath(__file__))
REPO_ROOT = os.path.dirname(HERE)
# run/train.sh of the released code, except --gpu_ids (0 there) and --dataroot (./CVPRW_kaist there)
PAPER_FLAGS = ["--no_AA_BB", "--aef", "relu", "--name", "MDII", "--display_port", "8888", "--loss_type", "En+SF",
               "--gamma_identity", "0", "--no_dropout", "--model", "MDII_gan"]
RELEASED_PACKAGES = ("models", "options", "util", "data")
OPTIONAL_DEPS = ("visdom", "dominate")  # in its requirements.txt; imported only by its visualiser / HTML writer


def git_commit(code: str) -> str | None:
    if not os.path.exists(os.path.join(code, ".git")):
        return None
    try:
        out = subprocess.run(["git", "-C", code, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return (out.stdout.strip() or None) if out.returncode == 0 else None


def check_code(code: str) -> str | None:
    """Why ``code`` cannot be used, or None."""
    path = os.path.realpath(code)
    if os.path.commonpath([path, os.path.realpath(REPO_ROOT)]) == os.path.realpath(REPO_ROOT):
        return f"{code} is inside this repository: the released code must be fetched outside it"
    missing = [d for d in RELEASED_PACKAGES if not os.path.isdir(os.path.join(path, d))]
    if missing or not os.path.isfile(os.path.join(path, "models", "MDII_gan_model.py")):
        return f"{code} does not hold the released MDII code (missing: {missing or ['models/MDII_gan_model.py']})"
    return None


def flags_for(size: int, tmp: str) -> list[str]:
    return PAPER_FLAGS + ["--gpu_ids", "-1", "--display_id", "0", "--crop_size", str(size),
                          "--load_size", str(round(size * 160 / 128)), "--batch_size", "1",
                          "--input_nc", "3", "--output_nc", "3", "--dataroot", os.path.join(tmp, "no_data"),
                          "--checkpoints_dir", os.path.join(tmp, "checkpoints")]


# --------------------------------------------------------------------------------------------- worker
def stub_missing(names: tuple[str, ...]) -> list[str]:
    """Empty stand-ins in sys.modules for the released code's optional display packages that are not installed
    (never installed here; the benchmarked path does not use them)."""
    import importlib.util
    stubbed = []
    for name in names:
        if name not in sys.modules and importlib.util.find_spec(name) is None:
            sys.modules[name] = types.ModuleType(name)
            stubbed.append(name)
    return stubbed


def worker(code: str, size: int, steps: int, warmup: int, threads: int) -> dict:
    import random

    import numpy as np
    import torch
    torch.set_num_threads(threads)
    code = os.path.realpath(code)
    stubbed = stub_missing(OPTIONAL_DEPS)
    sys.path.insert(0, code)
    tmp = tempfile.mkdtemp(prefix="released_mdii_")
    flags = flags_for(size, tmp)
    try:
        with contextlib.redirect_stdout(sys.stderr):  # its option table and network summary
            from models import create_model
            from options.train_options import TrainOptions
            for name in RELEASED_PACKAGES:
                mod = sys.modules.get(name)
                if mod is not None and not os.path.realpath(mod.__file__).startswith(code + os.sep):
                    raise RuntimeError(f"package {name!r} came from {mod.__file__}, not from {code}")
            torch.manual_seed(12)  # the released train.py's seeds
            np.random.seed(12)
            random.seed(12)
            parser_obj = TrainOptions()
            saved_argv, sys.argv = sys.argv, ["train.py", *flags]
            try:
                opt = parser_obj.parse()
            finally:
                sys.argv = saved_argv
            model = create_model(opt)
            model.setup(opt)
        base_rss = rss_kib()
        # the parser's effective defaults (argparse converts string defaults such as load_iter's '0')
        defaults = vars(parser_obj.parser.parse_args(["--dataroot", opt.dataroot]))
        options = {k: v for k, v in sorted(vars(opt).items()) if k in defaults and v != defaults[k]}
        gen = torch.Generator().manual_seed(0)
        batch = opt.batch_size
        shape = (batch, opt.input_nc, opt.crop_size, opt.crop_size)

        def make_input() -> dict:
            data = {"A": torch.rand(shape, generator=gen) * 2 - 1, "B": torch.rand(shape, generator=gen) * 2 - 1,
                    "A_paths": [f"random_A_{i}.png" for i in range(batch)],
                    "B_paths": [f"random_B_{i}.png" for i in range(batch)]}
            if "M" in opt.loss_type:  # the negatives its unaligned dataset adds for the metric losses
                data["A_n"] = torch.rand(shape, generator=gen) * 2 - 1
                data["B_n"] = torch.rand(shape, generator=gen) * 2 - 1
            return data

        times = []
        load_before = os.getloadavg()[0]
        for i in range(warmup + steps):
            model.set_input(make_input())
            t0 = time.perf_counter()
            model.optimize_parameters()
            dt = time.perf_counter() - t0
            if i >= warmup:
                times.append(dt)
            print(f"  step {i + 1}/{warmup + steps}{' (warm-up)' if i < warmup else ''}: {dt:.2f} s",
                  file=sys.stderr, flush=True)
        peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        load_after = os.getloadavg()[0]
        from torch.utils.flop_counter import FlopCounterMode
        model.set_input(make_input())
        with FlopCounterMode(display=False) as counter:
            model.optimize_parameters()
        mean_s = statistics.fmean(times)
        return {"median_s": statistics.median(times), "mean_s": mean_s, "times": times,
                "pairs_per_s": batch / mean_s, "peak_rss_kib": peak_rss, "base_rss_kib": base_rss,
                "gflop_per_step": counter.get_total_flops() / 1e9, "batch": batch, "size": opt.crop_size,
                "steps": steps, "warmup": warmup, "threads": threads,
                "options": {k: v for k, v in options.items() if k not in ("dataroot", "checkpoints_dir")},
                "flags": [f.replace(tmp, "<tmp>") for f in flags], "stubbed_modules": stubbed,
                "load_avg_1min": [round(load_before, 2), round(load_after, 2)],  # other processes' load
                "commit": git_commit(code), "torch": torch.__version__}
    finally:
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)


# --------------------------------------------------------------------------------------------- parent
def run_released(code: str, size: int = 128, steps: int = 5, warmup: int = 2, threads: int | None = None) -> dict:
    """Time the released MDII training step in a fresh subprocess; the worker's dict, or one with "error"."""
    why = check_code(code)
    if why:
        return {"error": why}
    threads = threads or len(os.sched_getaffinity(0))
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--code", os.path.realpath(code),
           "--size", str(size), "--steps", str(steps), "--warmup", str(warmup), "--threads", str(threads)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(MARK)]
    if proc.returncode or not lines:
        return {"error": f"worker exited with {proc.returncode}", "stderr_tail": proc.stderr[-4000:],
                "stdout_tail": proc.stdout[-1000:]}
    return json.loads(lines[-1][len(MARK):])


def summary(res: dict) -> str:
    if "error" in res:
        return f"released MDII: ERROR {res['error']}\n{res.get('stderr_tail', '')}"
    opts = " ".join(f"{k}={v}" for k, v in res["options"].items())
    return (f"released MDII (commit {res['commit'] or 'unknown'}, torch {res['torch']}, {res['threads']} threads): "
            f"{res['size']}x{res['size']} batch {res['batch']}, {res['steps']} timed steps after {res['warmup']}\n"
            f"  {res['pairs_per_s']:.3f} pairs/s | s/step median {res['median_s']:.2f}, mean {res['mean_s']:.2f} | "
            f"{res['gflop_per_step']:.1f} GFLOP/step | peak RSS {res['peak_rss_kib'] / 2**20:.2f} GiB "
            f"(after build {res['base_rss_kib'] / 2**20:.2f} GiB)\n"
            f"  load average (1 min) before / after the steps: {res['load_avg_1min']}\n"
            f"  non-default options: {opts}\n"
            f"  stubbed modules: {', '.join(res['stubbed_modules']) or 'none'}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--code", required=True, help="folder with the released code (models/, options/, util/, data/)")
    ap.add_argument("--size", type=int, default=128, help="crop size (the network input), square")
    ap.add_argument("--steps", type=int, default=5, help="timed steps")
    ap.add_argument("--warmup", type=int, default=2, help="untimed steps first")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: the usable cores)")
    ap.add_argument("--json", default=None, help="write the result to this file")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        res = worker(args.code, args.size, args.steps, args.warmup, args.threads)
        print(MARK + json.dumps(res), flush=True)
        return
    res = run_released(args.code, args.size, args.steps, args.warmup, args.threads)
    print(summary(res))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    if "error" in res:
        sys.exit(1)


if __name__ == "__main__":
    main()
