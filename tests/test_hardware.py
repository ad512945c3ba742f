"""What the machine offers the fast paths: the CPU description, the capability probes against running the
operations themselves, the precision chosen and its reason, and the fast-path line that ``fit`` logs."""

from __future__ import annotations

import platform

import pytest
import torch

from domadapt import hardware
from domadapt.api import fit
from domadapt.hardware import RELEVANT_FLAGS, Capability, CPUInfo, cpu_info, cpu_summary, fused_conv, native_bf16
from domadapt.recipe import parse_recipe
from domadapt.testing import tiny_recipe_data
from domadapt.train import precision as P
from domadapt.train.precision import resolve_precision

CPU = torch.device("cpu")


def test_cpu_info_reads_the_model_and_only_the_relevant_flags():
    info = cpu_info()
    assert info.model and info.arch == (platform.machine() or "unknown")
    assert info.flags <= set(RELEVANT_FLAGS)
    try:
        text = open("/proc/cpuinfo").read()
    except OSError:
        pytest.skip("no /proc/cpuinfo on this system")
    listed = set(next(line for line in text.splitlines() if line.lower().startswith(("flags", "features")))
                 .split(":", 1)[1].split())
    assert info.flags == {f for f in RELEVANT_FLAGS if f in listed}
    assert info.torch_capability == torch.backends.cpu.get_cpu_capability()


def test_cpu_summary_names_the_model_and_which_flags_are_missing(monkeypatch):
    assert cpu_summary().startswith(cpu_info().model)
    monkeypatch.setattr(hardware, "cpu_info", lambda: CPUInfo("Test CPU 9000", "x86_64", frozenset({"avx2"}), "AVX2"))
    assert hardware.cpu_summary() == ("Test CPU 9000 (x86_64): avx2; no avx512f, avx512_bf16, amx_bf16 | torch "
                                      "kernels AVX2")


@pytest.mark.parametrize("flags,kind", [({"avx2"}, "AVX2"), ({"avx2", "avx512f"}, "AVX-512"),
                                        ({"avx2", "avx512f", "avx512_bf16"}, "AVX-512 BF16"),
                                        ({"avx2", "avx512f", "avx512_bf16", "amx_bf16"}, "AMX"), (set(), "aarch64")])
def test_cpu_kind(flags, kind):
    assert CPUInfo("c", "aarch64" if not flags else "x86_64", frozenset(flags), "DEFAULT").kind == kind


def test_native_bf16_follows_the_flags():
    info = cpu_info()
    assert native_bf16().available == (info.has("amx_bf16") or info.has("avx512_bf16") or
                                       (not info.flags and bool(native_bf16())))
    assert info.model in native_bf16().reason


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16], ids=["fp32", "bf16"])
def test_fused_conv_answer_is_what_running_the_op_does(dtype):
    # The probe's answer against the operation on a real-sized input in both layouts.
    cap = fused_conv(dtype)
    assert isinstance(cap, Capability) and cap.name.endswith(f"({str(dtype)[6:]})")
    op = hardware.fused_conv_op()
    if op is None:
        assert not cap.available
        return
    x = torch.randn(2, 16, 12, 20, dtype=dtype).contiguous(memory_format=torch.channels_last)
    w = torch.randn(8, 16, 3, 3, dtype=dtype)
    try:
        y = op(x, w, torch.zeros(8, dtype=dtype), [1, 1], [1, 1], [1, 1], 1, "relu", [], "")
        ran = True
    except RuntimeError:
        ran = False
    assert ran == cap.available, cap.reason
    if ran:
        ref = torch.relu(torch.nn.functional.conv2d(x.float(), w.float(), padding=1))
        assert torch.allclose(y.float(), ref, rtol=0.02, atol=0.02 * ref.abs().max().item())
    else:
        assert "oneDNN refuses it" in cap.reason and cpu_info().model in cap.reason


def test_auto_precision_is_bf16_exactly_where_the_cpu_has_it():
    p = resolve_precision("auto", CPU)
    assert p.name == ("bf16" if native_bf16() else "fp32")
    assert p.reason == f"auto: {native_bf16().reason}"


def test_bf16_asked_for_without_native_bf16_runs_and_says_it_is_slow(monkeypatch):
    monkeypatch.setattr(P, "native_bf16",
                        lambda: Capability("native bf16", False, "this CPU (Test) has no native bf16"))
    p = resolve_precision("bf16", CPU)
    assert p.dtype == torch.bfloat16
    assert "this CPU (Test) has no native bf16" in p.reason and "slower than fp32" in p.reason
    assert resolve_precision("auto", CPU).name == "fp32"
    monkeypatch.setattr(P, "native_bf16", lambda: Capability("native bf16", True, "this CPU (Test) has amx_bf16"))
    assert resolve_precision("bf16", CPU).reason == "train.precision: bf16"
    assert resolve_precision("auto", CPU).reason == "auto: this CPU (Test) has amx_bf16"


def _tiny(precision: str, **train) -> dict:
    data = tiny_recipe_data()
    data["train"].update({"epochs": 1, "decay_epochs": 0, "steps_per_epoch": 2, "device": "cpu",
                          "precision": precision, "report": False, **train})
    data.pop("task", None)
    return data


@pytest.mark.parametrize("precision", ["auto", "fp32", "bf16"])
def test_fit_says_once_which_precision_and_fast_paths_it_took(tmp_path, precision):
    lines: list[str] = []
    result = fit(parse_recipe(_tiny(precision, channels_last=True, flush_denormal=True)), tmp_path / precision,
                 show_progress=False, log=lines.append)
    said = [line for line in lines if "precision " in line]
    assert len(said) == 1, lines
    chosen = resolve_precision(precision, CPU)
    assert said[0].startswith(f"cpu ({cpu_info().model}, {cpu_info().kind}): precision {chosen.name} "
                              f"({chosen.reason})")
    assert "channels_last on (train.channels_last)" in said[0] and "fused Adam" in said[0]
    assert ("subnormals flushed to zero" in said[0]) == torch.set_flush_denormal(True)
    torch.set_flush_denormal(False)
    assert result.train_seconds > 0


@pytest.fixture
def fresh_probes():
    """cpu_info and native_bf16 are read once per process: clear them around a test that changes what they read."""
    def clear():
        hardware.cpu_info.cache_clear()
        hardware.native_bf16.cache_clear()
    clear()
    yield
    clear()


@pytest.fixture
def bf16_cpu(monkeypatch, fresh_probes):
    """A CPU with AVX-512 BF16 (no AMX), whatever this machine is."""
    flags = {"avx2", "avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512_bf16", "sse4_2"}
    monkeypatch.setattr(hardware, "_read_cpuinfo", lambda: ("Test EPYC", set(flags)))
    for var in ("ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA"):
        monkeypatch.delenv(var, raising=False)


def test_onednn_isa_limit_removes_the_flags_above_it(monkeypatch, bf16_cpu):
    assert cpu_info().kind == "AVX-512 BF16" and not cpu_info().limit and native_bf16()
    assert P.describe_device(CPU) == "cpu (Test EPYC, AVX-512 BF16)"
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "avx2")
    hardware.cpu_info.cache_clear()
    hardware.native_bf16.cache_clear()
    info = cpu_info()
    assert info.kind == "AVX2" and info.flags == {"avx2"} and info.limit == "ONEDNN_MAX_CPU_ISA=AVX2"
    assert info.masked == {"avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512_bf16"}
    cap = native_bf16()
    assert not cap and cap.reason == ("this CPU (Test EPYC) has avx512_bf16, but ONEDNN_MAX_CPU_ISA=AVX2 keeps oneDNN "
                                      "from using it")
    assert resolve_precision("auto", CPU).name == "fp32"
    assert "(ONEDNN_MAX_CPU_ISA=AVX2: avx512f, avx512_bf16 not used)" in cpu_summary()
    assert P.describe_device(CPU) == "cpu (Test EPYC, AVX2, ONEDNN_MAX_CPU_ISA=AVX2)"


@pytest.mark.parametrize("var,value,kind", [("DNNL_MAX_CPU_ISA", "AVX512_CORE", "AVX-512"),
                                            ("ONEDNN_MAX_CPU_ISA", "avx512_core_bf16", "AVX-512 BF16"),
                                            ("ONEDNN_MAX_CPU_ISA", "DEFAULT", "AVX-512 BF16"),
                                            ("ONEDNN_MAX_CPU_ISA", "AVX10_1_512_AMX", "AVX-512 BF16"),
                                            ("ONEDNN_MAX_CPU_ISA", "SSE41", "x86_64")])
def test_each_onednn_level_keeps_what_it_allows(monkeypatch, bf16_cpu, var, value, kind):
    monkeypatch.setattr(hardware.platform, "machine", lambda: "x86_64")
    monkeypatch.setenv(var, value)
    assert cpu_info().kind == kind
    assert bool(native_bf16()) == (kind == "AVX-512 BF16")


def test_an_unknown_onednn_level_is_refused_naming_it(monkeypatch, bf16_cpu):
    from domadapt.errors import DomadaptError
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "avx3")
    with pytest.raises(DomadaptError, match=r"ONEDNN_MAX_CPU_ISA='avx3' is not an instruction set oneDNN knows"):
        cpu_info()


def test_fit_refuses_an_unknown_onednn_level_in_one_line(tmp_path, monkeypatch, fresh_probes):
    import yaml
    from typer.testing import CliRunner

    from domadapt.cli import app
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "avx3")
    recipe = tmp_path / "r.yaml"
    recipe.write_text(yaml.safe_dump(_tiny("auto")))
    res = CliRunner().invoke(app, ["fit", str(recipe), "--out", str(tmp_path / "run"), "--quiet"])
    assert res.exit_code != 0 and "Traceback" not in res.output
    assert "ONEDNN_MAX_CPU_ISA='avx3' is not an instruction set oneDNN knows" in res.output
    assert not (tmp_path / "run" / "checkpoints").exists()
