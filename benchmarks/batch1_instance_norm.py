"""What PyTorch's batch-1 channels-last instance-norm gradient bug does to training.

Trains the embedded default recipe (``recipes/digits_embedded.yaml``) at batch 1, the paper's batch, with
``channels_last: true`` as the recipe has it, twice from the same seed: once with domadapt's
:class:`domadapt.nets.InstanceNorm2d`, once with its ``forward`` replaced by the stock ``nn.InstanceNorm2d``'s
(which returns wrong input gradients at batch 1 when the gradient reaching it is channels-last; see
``docs/fidelity.md``). Prints the mean of each logged loss over the last quarter of the steps, per variant.

    python benchmarks/batch1_instance_norm.py                 # 400 steps each, about 4 minutes each on 2 cores
    python benchmarks/batch1_instance_norm.py --steps 100

Each variant runs in its own subprocess, one after the other; run directories go to a temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VARIANTS = ("domadapt", "stock")


def worker(variant: str, steps: int, run_dir: Path) -> dict:
    import torch

    import domadapt.nets.cyclegan as cyclegan
    from domadapt.api import prepare_run_dir
    from domadapt.recipe import load_recipe
    from domadapt.train.trainer import Trainer

    if variant == "stock":
        cyclegan.InstanceNorm2d.forward = torch.nn.InstanceNorm2d.forward
    recipe = load_recipe(ROOT / "recipes" / "digits_embedded.yaml", [
        "train.batch_size=1", "train.epochs=1", "train.decay_epochs=0", f"train.steps_per_epoch={steps}",
        "train.log_every=10", f"train.checkpoint_every={steps}", f"train.sample_every={steps}"])
    prepare_run_dir(run_dir, recipe)
    t0 = time.perf_counter()
    Trainer(recipe, run_dir, show_progress=False).fit()
    seconds = time.perf_counter() - t0
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    tail = [r for r in records if r["step"] > steps * 3 // 4]
    keys = [k for k in tail[0] if k not in ("step", "epoch", "lr", "pairs_per_s")]
    return {"variant": variant, "seconds": seconds, "steps_averaged": [tail[0]["step"], tail[-1]["step"]],
            "mean": {k: statistics.mean(r[k] for r in tail) for k in keys}}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--worker", choices=VARIANTS, help=argparse.SUPPRESS)
    ap.add_argument("--run-dir", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    from domadapt.hardware import cpu_summary

    print(f"cpu: {cpu_summary()}", flush=True)  # every figure below was measured on it
    if args.worker:
        print(json.dumps(worker(args.worker, args.steps, Path(args.run_dir))))
        return
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for variant in VARIANTS:
            cmd = [sys.executable, __file__, "--worker", variant, "--steps", str(args.steps),
                   "--run-dir", os.path.join(tmp, variant)]
            out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
            if out.returncode:
                sys.exit(f"{variant} run failed:\n{out.stderr[-2000:]}")
            results.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(f"  {variant}: {results[-1]['seconds']:.0f} s", file=sys.stderr, flush=True)
    keys = list(results[0]["mean"])
    first, last = results[0]["steps_averaged"]
    print(f"batch 1, channels_last, {args.steps} steps; mean of the logged losses over steps {first}-{last}")
    print(f"{'loss':<16}" + "".join(f"{r['variant']:>12}" for r in results))
    for k in keys:
        print(f"{k:<16}" + "".join(f"{r['mean'][k]:>12.3f}" for r in results))


if __name__ == "__main__":
    main()
