"""Devices and numeric precision: where to run, and which autocast to run under.

``precision: bf16`` uses bfloat16 autocast on either device (on CPU it pays off where the processor has AMX or
AVX-512 BF16 — about 4x the fp32 convolution rate on such machines); ``fp16`` is CUDA automatic mixed precision
with loss scaling; ``auto`` picks bf16 where the hardware supports it natively (CUDA: fp16 otherwise; CPU: fp32
otherwise).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field

import torch

from ..errors import RecipeError
from ..hardware import cpu_info, native_bf16, skip_unusable_triton

__all__ = ["Precision", "resolve_device", "resolve_precision", "cpu_has_native_bf16", "skip_unusable_triton",
           "describe_device"]


def cpu_has_native_bf16() -> bool:
    """True where the CPU computes bf16 in hardware (AMX-BF16 or AVX-512 BF16); see
    :func:`domadapt.hardware.native_bf16` for the reason in words."""
    return native_bf16().available


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto`` -> CUDA when available, else CPU.

    Raises:
        RecipeError: when ``cuda`` is asked for and none is available.
    """
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise RecipeError("'cuda' was asked for but no CUDA device is available; use 'cpu' or 'auto'",
                              "train.device")
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


def describe_device(device: torch.device) -> str:
    """``cpu (AMD EPYC, AVX2)`` or ``cuda:0 (NVIDIA H100 80GB HBM3)``: the device and what it is, for the line a
    run logs before it computes; where oneDNN is limited, the limit too: ``cpu (AMD EPYC, AVX2,
    ONEDNN_MAX_CPU_ISA=AVX2)``."""
    if device.type == "cpu":
        info = cpu_info()
        return f"cpu ({info.model}, {info.kind}" + (f", {info.limit})" if info.limit else ")")
    if device.type == "cuda":
        return f"{device} ({torch.cuda.get_device_name(device)})"
    return str(device)


@dataclass(frozen=True)
class Precision:
    """The resolved precision of a run: ``dtype`` is None for fp32; ``reason`` says why it was chosen."""

    name: str
    device_type: str
    dtype: torch.dtype | None
    reason: str = field(default="", compare=False)

    @property
    def uses_scaler(self) -> bool:
        return self.dtype == torch.float16

    def describe(self) -> str:
        """``precision fp32 (auto: …)``: the name and why it was chosen."""
        return f"precision {self.name} ({self.reason})" if self.reason else f"precision {self.name}"

    def autocast(self):
        if self.dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.device_type, dtype=self.dtype)


def resolve_precision(name: str, device: torch.device) -> Precision:
    """Turn the recipe's ``train.precision`` into a :class:`Precision` for ``device``, with the reason in words.

    ``bf16`` asked for on a CPU without native bf16 runs (autocast converts in software there, so it is slower
    than fp32 but computes the same kind of numbers as on a CPU with AMX); the reason says so.

    Raises:
        RecipeError: for fp16 on CPU.
    """
    kind = device.type
    if name == "auto":
        if kind == "cuda":
            if torch.cuda.is_bf16_supported():
                return Precision("bf16", kind, torch.bfloat16, "auto: this GPU computes bf16")
            return Precision("fp16", kind, torch.float16, "auto: this GPU has no bf16; fp16 with loss scaling")
        native = native_bf16()
        if native:
            return Precision("bf16", kind, torch.bfloat16, f"auto: {native.reason}")
        return Precision("fp32", kind, None, f"auto: {native.reason}")
    if name == "fp32":
        return Precision("fp32", kind, None, "train.precision: fp32")
    if name == "bf16":
        if kind == "cpu" and not native_bf16():
            return Precision("bf16", kind, torch.bfloat16,
                             f"train.precision: bf16, but {native_bf16().reason}: bf16 autocast runs in software "
                             f"here, far slower than fp32 ('auto' picks fp32 on this CPU)")
        return Precision("bf16", kind, torch.bfloat16, "train.precision: bf16")
    if kind != "cuda":
        raise RecipeError("fp16 mixed precision needs CUDA; on CPU use 'bf16' or 'fp32'", "train.precision")
    return Precision("fp16", kind, torch.float16, "train.precision: fp16, with loss scaling")
