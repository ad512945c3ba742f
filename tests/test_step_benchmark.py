"""benchmarks/train_step.py and benchmarks/released_mdii.py run, and refuse a released checkout they cannot use."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from released_mdii import run_released  # noqa: E402


def test_released_code_inside_the_repository_or_incomplete_is_refused(tmp_path):
    inside = run_released(str(ROOT / "domadapt"))
    assert "inside this repository" in inside["error"]
    empty = run_released(str(tmp_path))
    assert "does not hold the released MDII code" in empty["error"] and str(tmp_path) in empty["error"]


def test_the_step_benchmark_measures_the_auto_layout_at_a_tiny_size(tmp_path):
    out = tmp_path / "step.json"
    size = "16:1:2:ngf=4,nef=4,ndf=4,n_blocks=1,invariant_blocks=1,n_layers_d=1"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "train_step.py"), "--sizes", size, "--modes",
                           "released", "fast", "fast_ckpt_convs", "--steps", "1", "--warmup", "0", "--threads", "1",
                           "--json", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = {r["mode"]: r for r in json.loads(out.read_text())["results"]}
    assert set(results) == {"released", "fast", "fast_ckpt_convs"}
    assert all("error" not in r and r["pairs_per_s"] > 0 for r in results.values())
    assert results["released"]["layout"] == "contiguous" and "layout_measured_s" not in results["released"]
    for mode in ("fast", "fast_ckpt_convs"):
        seconds = results[mode]["layout_measured_s"]
        faster = "channels_last" if seconds["channels_last"] < seconds["contiguous"] else "contiguous"
        assert results[mode]["layout"] == faster
    # convs recomputes no convolution: the FLOPs of the step without checkpointing
    assert results["fast_ckpt_convs"]["gflop_per_step"] == results["fast"]["gflop_per_step"]
    # what `import torch` alone left resident, and which build, in the worker that measured the step
    import torch
    for r in results.values():
        ti = r["torch_import"]
        assert ti["version"] == torch.__version__ and ti["cuda"] == torch.version.cuda
        assert 0 < ti["rss_kib"] <= r["base_rss_kib"]
