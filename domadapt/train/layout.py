"""The memory layout a run trains in, chosen by measuring it (``train.channels_last: auto``).

Which layout is faster depends on the processor, the precision and the nets, not on a rule: on a 2-core CPU with
AMX, bf16 channels-last convolutions are the fast path; on a 2-core AMD EPYC with AVX2 only (fp32) the MDI step
at 128 x 128 takes 7.1 s channels-last and 5.4 s contiguous, because oneDNN's fp32 weight gradient of a 64-channel
3 x 3 convolution at 128 x 128 runs at 39 GFLOP/s channels-last against 123 contiguous (its forward pass is the
other way round: 147 against 99). So ``auto`` times the run's own generator update, forward and backward, in both
layouts before the first step and trains in the faster one.

The measurement runs the method itself with the recipe's losses, on random inputs of the run's shapes, and puts
its tensors back afterwards (a copy would add a second set of weights to the run's peak memory); gradients are
computed for the method's generator parameters only (a loss's own trainable parameters are left alone) and
dropped; the global random generators (torch's, NumPy's, Python's) and each loss's own state (image pools and
their generators) are restored afterwards, so what the run computes does not depend on whether it measured. The choice is written in the run's checkpoints: a resumed run and ``domadapt eval`` take it from there
rather than measuring again.
"""

from __future__ import annotations

import copy
import statistics
import time
from dataclasses import dataclass, field

import torch
from torch import nn

from .checkpoint import rng_state, set_rng_state
from .precision import Precision
from .steps import GeneratorStep

__all__ = ["LayoutChoice", "measure_channels_last", "to_layout"]


@dataclass(frozen=True)
class LayoutChoice:
    """The layout a run trains in: ``channels_last`` and why (``reason``: the recipe, a measurement or the
    checkpoint); ``seconds`` holds the measured seconds per generator update of each layout, when measured."""

    channels_last: bool
    reason: str
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return "channels_last" if self.channels_last else "contiguous"

    def describe(self) -> str:
        return f"{self.name} ({self.reason})"


def to_layout(x: torch.Tensor, channels_last: bool) -> torch.Tensor:
    """``x`` in the layout (4-D tensors; others as they are)."""
    if x.dim() != 4:
        return x
    return x.contiguous(memory_format=torch.channels_last if channels_last else torch.contiguous_format)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def measure_channels_last(method: nn.Module, losses: list, shapes: tuple[tuple[int, ...], tuple[int, ...]],
                          device: torch.device, precision: Precision, repeats: int = 2,
                          domains: tuple[str, str] = ("A", "B")) -> LayoutChoice:
    """Time the generator update (every loss's generator terms, forward and backward) of ``method`` in both
    layouts and choose the faster.

    Args:
        method: the run's method, on ``device``; afterwards its tensors are the ones it had (same layout, same
            values, no gradients).
        losses: the run's ``(name, weight, loss)`` list; their generator terms are what is timed.
        shapes: the input batch shape of each domain, ``(N, C, H, W)``.
        device: where the run computes.
        precision: the run's resolved precision (its autocast is timed).
        repeats: timed updates per layout after one untimed warm-up each; the layouts alternate.
        domains: the domain names the method's context is given.

    Returns:
        A :class:`LayoutChoice` with the median seconds of each layout.
    """

    kept = [(loss, copy.deepcopy(loss.extra_state_dict())) for _, _, loss in losses]  # image pools, generators
    rng = rng_state()  # torch's (CUDA's too), NumPy's and Python's: a loss may draw from any of them
    # The method itself is timed (a copy would add its weights to the run's peak memory): its tensors and the
    # values of its buffers (batch norm's running statistics) are put back afterwards.
    tensors = {t: t.data for t in [*method.parameters(), *method.buffers()]}
    values = {b: b.detach().clone() for b in method.buffers()}
    was_training = method.training
    step = GeneratorStep(method, losses)
    step.check_reads = False  # the run's own first step checks what each loss reads
    params = [p for p in step.nets.parameters() if p.requires_grad]
    seconds: dict[bool, list[float]] = {False: [], True: []}
    try:
        method.train()
        gen = torch.Generator().manual_seed(0)
        inputs = [(torch.rand(shape, generator=gen) * 2 - 1).to(device) for shape in shapes]
        for i in range(repeats + 1):
            for channels_last in (False, True):
                method.to(memory_format=torch.channels_last if channels_last else torch.contiguous_format)
                x_a, x_b = (to_layout(x, channels_last) for x in inputs)
                _sync(device)
                t0 = time.perf_counter()
                with precision.autocast():
                    total, _, _ = step(x_a, x_b, domains)
                if params and total.requires_grad:
                    torch.autograd.backward(total, inputs=params)
                _sync(device)
                if i:  # the first round warms up both layouts
                    seconds[channels_last].append(time.perf_counter() - t0)
                del total
                for p in params:
                    p.grad = None
    finally:
        with torch.no_grad():
            for t, data in tensors.items():
                t.data = data
            for b, value in values.items():
                b.copy_(value)
        for p in params:
            p.grad = None
        method.train(was_training)
        set_rng_state(rng)
        for loss, state in kept:
            loss.load_extra_state_dict(state)
    median = {k: statistics.median(v) for k, v in seconds.items()}
    faster = median[True] < median[False]
    reason = (f"measured: {median[True]:.3g} s channels_last, {median[False]:.3g} s contiguous per generator "
              f"update")
    return LayoutChoice(faster, reason, {"channels_last": median[True], "contiguous": median[False]})
