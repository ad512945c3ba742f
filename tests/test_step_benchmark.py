"""benchmarks/train_step.py and benchmarks/released_mdii.py run, and refuse a released checkout they cannot use."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from released_mdii import run_released  # noqa: E402


def test_released_code_inside_the_repository_or_incomplete_is_refused(tmp_path):
    inside = run_released(str(ROOT / "domadapt"))
    assert "inside this repository" in inside["error"]
    empty = run_released(str(tmp_path))
    assert "does not hold the released MDII code" in empty["error"] and str(tmp_path) in empty["error"]


def test_the_heap_in_use_is_glibc_s_and_not_read_under_another_allocator(monkeypatch):
    import train_step

    if train_step._mallinfo2() is None:
        pytest.skip("no glibc mallinfo2 here")
    used = train_step.heap_in_use()
    if os.environ.get("LD_PRELOAD") and used is None:
        pytest.skip("another allocator is preloaded here")
    assert used > 1 << 20  # this process's arenas: the interpreter and torch allocate through glibc

    class Fake:  # glibc's counters in a process whose malloc a preloaded allocator serves: next to nothing
        arena, hblkhd, uordblks = 135168, 0, 4096

    monkeypatch.setattr(train_step, "_mallinfo2", lambda: lambda: Fake())
    assert train_step.heap_in_use() is None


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


def test_conv_flops_from_profiled_shapes_against_a_hand_count():
    from train_step import conv_flops
    # 3x3, 64 -> 64, on a (2, 64, 130, 130) padded input: 2 * 2 * 64 * 128 * 128 * 64 * 9 FLOPs forward
    fwd = 2 * 2 * 64 * 128 * 128 * 64 * 9
    args = [None, None, None, [1, 1], [0, 0], [1, 1], False, [0, 0], 1]
    assert conv_flops("aten::convolution", [[2, 64, 130, 130], [64, 64, 3, 3]], args) == ("fwd", fwd)
    back = [None, None, None, [0], [1, 1], [0, 0], [1, 1], False, [0, 0], 1]
    shapes = [[2, 64, 128, 128], [2, 64, 130, 130], [64, 64, 3, 3]]
    assert conv_flops("aten::convolution_backward", shapes, back + [[True, True, False]]) == \
        ("grad input+weight", 2 * fwd)
    assert conv_flops("aten::convolution_backward", shapes, back + [[False, True, True]]) == ("grad weight", fwd)
    assert conv_flops("aten::convolution_backward", shapes, back + [[False, False, True]]) is None
    # transposed 256 -> 128, stride 2, on (1, 256, 32, 32): each input pixel meets 128 * 3 * 3 weights
    up = [None, None, None, [2, 2], [1, 1], [1, 1], True, [1, 1], 1]
    assert conv_flops("aten::convolution", [[1, 256, 32, 32], [256, 128, 3, 3]], up) == \
        ("fwd", 2 * 256 * 32 * 32 * 128 * 9)
    # stride 2 with padding 1: (64 + 2 - 2 - 1) // 2 + 1 = 32 outputs a side
    down = [None, None, None, [2, 2], [1, 1], [1, 1], False, [0, 0], 1]
    assert conv_flops("aten::convolution", [[1, 64, 64, 64], [128, 64, 3, 3]], down) == \
        ("fwd", 2 * 128 * 32 * 32 * 64 * 9)
    assert conv_flops("aten::relu", [[1]], []) is None


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="AVX2 is an x86 instruction set")
def test_isa_avx2_runs_the_workers_as_on_an_avx2_only_cpu_and_profiles_the_convolutions(tmp_path):
    out = tmp_path / "step.json"
    size = "16:1:2:ngf=4,nef=4,ndf=4,n_blocks=1,invariant_blocks=1,n_layers_d=1"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "train_step.py"), "--sizes", size, "--modes",
                           "fast", "--steps", "1", "--warmup", "0", "--threads", "1", "--isa", "avx2", "--profile",
                           "--json", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(out.read_text())
    assert "ONEDNN_MAX_CPU_ISA=AVX2" in data["header"]["isa limit"]
    (r,) = data["results"]
    assert r["precision"] == "fp32"  # no native bf16 under the limit, whatever this CPU has
    assert "ONEDNN_MAX_CPU_ISA=AVX2" in r["cpu"] and "torch kernels AVX512" not in r["cpu"]
    convs = r["profile"]["convs"]
    assert convs and {c["direction"] for c in convs} >= {"fwd"}
    assert all(c["calls"] > 0 and c["gflop"] > 0 for c in convs)
    assert "the step's convolutions by time" in proc.stdout


def test_each_fast_mode_runs_with_each_convolution_algorithm_and_winograd_computes_less(tmp_path):
    out = tmp_path / "step.json"
    size = "16:1:2:ngf=4,nef=4,ndf=4,n_blocks=1,invariant_blocks=1,n_layers_d=1"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "train_step.py"), "--sizes", size, "--modes",
                           "released", "fast", "--steps", "1", "--warmup", "0", "--threads", "1", "--isa", "avx2",
                           "--convolution", "direct", "winograd", "--json", str(out)],
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, "DOMADAPT_KERNEL_CACHE": str(tmp_path / "kernels")})
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads(out.read_text())["results"]
    assert [(r["mode"], r["convolution"]) for r in results] == [
        ("released", "direct"), ("fast", "direct"), ("fast", "winograd")]  # released stays direct
    released, direct, wino = results
    assert wino["precision"] == "fp32" and wino["convolution_asked"] == "winograd"
    # the Winograd step's matrix products: fewer FLOPs than the direct convolutions they replace
    assert wino["gflop_per_step"] < direct["gflop_per_step"]
    assert "fast (winograd)" in proc.stdout
