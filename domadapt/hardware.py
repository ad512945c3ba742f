"""What this machine offers the fast paths, probed once per process.

Every hardware-specific path of domadapt asks here before it runs: bf16 computed natively by the CPU (AMX-BF16 or
AVX-512 BF16), oneDNN's fused convolution + activation primitive in a given dtype (on CPUs without AVX-512 BW / VL /
DQ or AVX-NE-CONVERT, oneDNN refuses it in bf16 and fp16 although plain bf16 convolutions run). Each answer is a
:class:`Capability`: whether the path is available and, in words, why or why not, so that the caller can fall back
to the plain path and say so, or refuse in one line naming what is missing.

Probes run the operation itself on a tiny tensor (the CPU flags say what the processor has, not what the installed
build of oneDNN accepts) and are cached, so asking again costs a dictionary lookup. :func:`cpu_info` and
:func:`cpu_summary` describe the processor for benchmark headers and reports.

oneDNN's own limit on the instructions it uses, ``ONEDNN_MAX_CPU_ISA`` (or its older name ``DNNL_MAX_CPU_ISA``),
is honoured: a flag above the limit counts as absent, so ``precision: auto`` does not pick bf16 where oneDNN is
told not to compute it natively. With ``ATEN_CPU_CAPABILITY`` (PyTorch's own kernels) and
``MKL_ENABLE_INSTRUCTIONS`` (MKL's GEMMs) set to the same level, a newer x86 CPU runs as one of that level would,
which is how ``benchmarks/train_step.py --isa avx2`` measures the AVX2-only path on a machine that is not one.
"""

from __future__ import annotations

import functools
import os
import platform
import sys
from dataclasses import dataclass
from pathlib import Path

import torch

from .errors import SettingError

__all__ = ["Capability", "CPUInfo", "cpu_info", "cpu_summary", "native_bf16", "fused_conv", "fused_conv_op",
           "ISA_LIMITS", "isa_limit", "RELEVANT_FLAGS", "skip_unusable_triton"]

# The CPU flags that decide a fast path, in the order a summary lists them.
RELEVANT_FLAGS = ("avx2", "avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512_bf16", "avx512_fp16",
                  "avx_ne_convert", "amx_bf16", "amx_fp16")


@dataclass(frozen=True)
class Capability:
    """Whether a fast path is available here; ``reason`` says why (or why not) in a phrase."""

    name: str
    available: bool
    reason: str

    def __bool__(self) -> bool:
        return self.available


# oneDNN's ISA names (ONEDNN_MAX_CPU_ISA) -> the flags of RELEVANT_FLAGS that the level still allows. A level not
# listed here (DEFAULT, ALL, the AVX10 / AMX levels and any newer one) limits none of them.
_AVX512 = ("avx2", "avx512f", "avx512bw", "avx512vl", "avx512dq")
ISA_LIMITS: dict[str, tuple[str, ...]] = {
    "SSE41": (), "AVX": (), "AVX2": ("avx2",), "AVX2_VNNI": ("avx2",), "AVX2_VNNI_2": ("avx2", "avx_ne_convert"),
    "AVX512_CORE": _AVX512, "AVX512_CORE_VNNI": _AVX512, "AVX512_CORE_BF16": _AVX512 + ("avx512_bf16",),
    "AVX512_CORE_FP16": _AVX512 + ("avx512_bf16", "avx512_fp16", "avx_ne_convert"),
    "AVX10_1_512": _AVX512 + ("avx512_bf16", "avx512_fp16", "avx_ne_convert"),
}


def isa_limit() -> tuple[str, str] | None:
    """The limit that ``ONEDNN_MAX_CPU_ISA`` (or ``DNNL_MAX_CPU_ISA``) sets on oneDNN, as (variable, level in upper
    case), or None where neither is set or the level limits none of :data:`RELEVANT_FLAGS`.

    Raises :class:`~domadapt.errors.SettingError`, naming the variable and its value, for a level oneDNN does not
    know: a misspelt level must not go unnoticed and leave a measurement at a level other than the one asked for."""
    for var in ("ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA"):
        value = os.environ.get(var, "").strip()
        if not value:
            continue
        level = value.upper()
        if level in ISA_LIMITS:
            return var, level
        if level in ("DEFAULT", "ALL") or level.startswith(("AVX10_", "AVX512_CORE_AMX")):
            return None
        raise SettingError(f"{var}={value!r} is not an instruction set oneDNN knows: use one of "
                           f"{', '.join(sorted(ISA_LIMITS))}, or DEFAULT")
    return None


@dataclass(frozen=True)
class CPUInfo:
    """The processor: its model name, architecture, the flags of :data:`RELEVANT_FLAGS` it has, and the SIMD level
    PyTorch's own kernels dispatch to (``torch.backends.cpu.get_cpu_capability()``: ``AVX2``, ``AVX512``, …).

    Where oneDNN is limited (:func:`isa_limit`), ``flags`` holds only those the limit allows, ``limit`` names it
    (``ONEDNN_MAX_CPU_ISA=AVX2``) and ``masked`` lists the flags that the processor has but the limit removed."""

    model: str
    arch: str
    flags: frozenset[str]
    torch_capability: str
    limit: str = ""
    masked: frozenset[str] = frozenset()

    def has(self, flag: str) -> bool:
        return flag in self.flags

    @property
    def kind(self) -> str:
        """The kind of CPU as the fast paths see it: ``AMX``, ``AVX-512 BF16``, ``AVX-512``, ``AVX2`` or the
        architecture's name."""
        if self.has("amx_bf16"):
            return "AMX"
        if self.has("avx512_bf16"):
            return "AVX-512 BF16"
        if self.has("avx512f"):
            return "AVX-512"
        if self.has("avx2"):
            return "AVX2"
        return self.arch


def _read_cpuinfo() -> tuple[str, set[str]]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "", set()
    model, flags = "", set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip().lower()
        if key in ("model name", "hardware", "cpu model") and not model:
            model = value.strip()
        elif key in ("flags", "features") and not flags:
            flags = set(value.split())
    return model, flags


@functools.lru_cache(maxsize=1)
def cpu_info() -> CPUInfo:
    """The processor of this machine (read once from ``/proc/cpuinfo``; elsewhere from :mod:`platform`)."""
    model, flags = _read_cpuinfo()
    if not flags:  # not Linux: what torch's own CPU checks say
        checks = {"avx2": "_is_avx2_supported", "avx512f": "_is_avx512_supported",
                  "avx512_bf16": "_is_avx512_bf16_supported", "amx_bf16": "_is_amx_tile_supported"}
        for flag, name in checks.items():
            try:
                if getattr(torch.cpu, name)():
                    flags.add(flag)
            except (AttributeError, RuntimeError):
                pass
    try:
        capability = torch.backends.cpu.get_cpu_capability()
    except (AttributeError, RuntimeError):
        capability = "unknown"
    present = frozenset(f for f in RELEVANT_FLAGS if f in flags)
    limit, masked = "", frozenset()
    found = isa_limit()
    if found is not None:
        var, level = found
        limit = f"{var}={level}"
        masked = present - set(ISA_LIMITS[level])
        present = present - masked
    return CPUInfo(model or platform.processor() or "unknown CPU", platform.machine() or "unknown", present,
                   capability, limit, masked)


def cpu_summary() -> str:
    """One line for a benchmark's header or a report: the model, the relevant flags present and absent, and the
    SIMD level of PyTorch's kernels, e.g. ``AMD EPYC (x86_64): avx2; no avx512f, avx512_bf16, amx_bf16 | torch
    kernels AVX2``."""
    info = cpu_info()
    shown = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")
    present = [f for f in shown if info.has(f)]
    absent = [f for f in shown if not info.has(f)]
    flags = ", ".join(present) if present else "none of " + ", ".join(shown)
    if present and absent:
        flags += "; no " + ", ".join(absent)
    if info.limit:
        hidden = [f for f in shown if f in info.masked]
        flags += f" ({info.limit}" + (f": {', '.join(hidden)} not used" if hidden else "") + ")"
    return f"{info.model} ({info.arch}): {flags} | torch kernels {info.torch_capability}"


@functools.lru_cache(maxsize=1)
def native_bf16() -> Capability:
    """Whether the CPU computes bf16 in hardware (AMX-BF16 or AVX-512 BF16): where it does not, bf16 autocast still
    runs, converting in software, and is slower than fp32."""
    info = cpu_info()
    for flag in ("amx_bf16", "avx512_bf16"):
        if info.has(flag):
            return Capability("native bf16", True, f"this CPU ({info.model}) has {flag}")
    hidden = [f for f in ("amx_bf16", "avx512_bf16") if f in info.masked]
    if hidden:
        return Capability("native bf16", False, f"this CPU ({info.model}) has {hidden[0]}, but {info.limit} keeps "
                                                f"oneDNN from using it")
    if not info.flags and info.arch in ("x86_64", "AMD64"):  # flags unreadable: ask oneDNN
        try:
            if torch.ops.mkldnn._is_mkldnn_bf16_supported():
                return Capability("native bf16", True, "oneDNN reports bf16 support")
        except (AttributeError, RuntimeError):
            pass
    return Capability("native bf16", False, f"this CPU ({info.model}) has no native bf16 (neither amx_bf16 nor "
                                            f"avx512_bf16)")


def fused_conv_op():
    """oneDNN's convolution with a fused activation, ``torch.ops.mkldnn._convolution_pointwise.default``, or None
    where this build of PyTorch lacks it; whether it runs in a given dtype on this CPU is :func:`fused_conv`'s
    answer."""
    if not torch.backends.mkldnn.is_available():
        return None
    try:
        return torch.ops.mkldnn._convolution_pointwise.default
    except (AttributeError, RuntimeError):
        return None


@functools.lru_cache(maxsize=None)
def fused_conv(dtype: torch.dtype = torch.float32) -> Capability:
    """Whether oneDNN's fused convolution + activation (``mkldnn._convolution_pointwise``, what ``torch.compile``
    lowers a CPU convolution and its activation to) runs here on CPU tensors of ``dtype``.

    The probe runs it on a 1 x 4 x 4 x 4 input: in bf16 and fp16 oneDNN refuses it on CPUs without AVX-512 BW / VL
    / DQ or AVX-NE-CONVERT (an AVX2-only AMD EPYC, for one), where the unfused convolution still runs.
    """
    name = f"fused oneDNN conv+activation ({str(dtype).removeprefix('torch.')})"
    op = fused_conv_op()
    if op is None:
        return Capability(name, False, "this build of PyTorch has no oneDNN fused convolution")
    x = torch.zeros(1, 4, 4, 4, dtype=dtype)
    w = torch.zeros(4, 4, 3, 3, dtype=dtype)
    try:
        op(x, w, torch.zeros(4, dtype=dtype), [1, 1], [1, 1], [1, 1], 1, "relu", [], "")
    except (RuntimeError, TypeError, NotImplementedError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return Capability(name, False, f"oneDNN refuses it on this CPU ({cpu_info().model}): {detail}")
    return Capability(name, True, f"oneDNN runs it on this CPU ({cpu_info().model})")


def skip_unusable_triton() -> bool:
    """Keep triton out of a process that has no GPU, where it cannot run; returns whether it was kept out.

    ``torch.optim`` imports ``torch._dynamo`` on an optimiser's first step, and ``torch._dynamo`` imports triton
    whenever the package is installed (the CUDA wheels install it): about 80-90 MB of resident memory in a CPU
    training run, for a compiler that only generates GPU kernels. Where no CUDA (or XPU) device is visible, this
    marks triton as absent before that import, exactly as on an installation without the package; PyTorch then
    reports ``has_triton() == False`` and its CPU paths, ``torch.compile`` included, are unchanged. It does nothing
    when triton or ``torch._dynamo`` is already imported, when a GPU is visible, or when the environment variable
    ``DOMADAPT_KEEP_TRITON=1`` is set. The trainer and the benchmark call it before the first optimiser step.
    """
    if os.environ.get("DOMADAPT_KEEP_TRITON", "") not in ("", "0"):
        return False
    if "triton" in sys.modules or "torch._dynamo" in sys.modules:
        return False
    xpu = getattr(torch, "xpu", None)
    if torch.cuda.is_available() or (xpu is not None and xpu.is_available()):
        return False
    sys.modules["triton"] = None  # `import triton` now raises ImportError, as where it is not installed
    return True
