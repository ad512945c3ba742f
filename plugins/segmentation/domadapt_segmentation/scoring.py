"""Scoring a trained head on a target split: the split's confusion matrix, per-image figures and the predictions kept
for the overlays, the head run as its inference copy where ``fast_inference`` asks; and the line that says how the
heads are scored on this machine.
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Any

import torch

from domadapt.plugin import DataError, TaskEnv, fused_conv

from . import metrics as M
from .blocks import _SegmentationNet, fused_conv_available
from .head_fit import head_precision
from .inference import prepare_for_inference
from .inputs import head_batches, image_names, target_masks

if TYPE_CHECKING:
    from .task import SegmentationTask


def inference_path(cfg: SegmentationTask.Config, env: TaskEnv) -> str:
    """The line ``run`` logs once: how this package's heads are scored here, and why."""
    precision = head_precision(cfg, env)
    bf16 = precision is not None and precision.dtype == torch.bfloat16
    dtype = torch.bfloat16 if bf16 else torch.float32
    layout = ", channels_last" if precision is not None else ""
    head = (f"segmentation heads scored as prepared copies (batch norm folded, {'bf16' if bf16 else 'fp32'}"
            f"{layout})")
    if torch.device(env.device).type != "cpu":
        return head
    if fused_conv_available(dtype):
        return f"{head} with fused oneDNN convolutions"
    return f"{head} with plain convolutions: {fused_conv(dtype).reason}"


@torch.no_grad()
def score_head(cfg: SegmentationTask.Config, env: TaskEnv, protocol: str, head: torch.nn.Module, dataset: Any,
               where: str, num_classes: int, keep: set[int]
               ) -> tuple[torch.Tensor, list[dict], dict[int, torch.Tensor]]:
    """The split's confusion matrix, per-image figures, and the predictions of the images in ``keep``."""
    device = torch.device(env.device)
    precision = head_precision(cfg, env)
    layout = torch.channels_last if precision is not None else torch.contiguous_format
    autocast = precision.autocast if precision is not None else contextlib.nullcontext
    if cfg.fast_inference and isinstance(head, _SegmentationNet):
        bf16 = precision is not None and precision.dtype == torch.bfloat16
        head = prepare_for_inference(head, dtype=torch.bfloat16 if bf16 else None,
                                     channels_last=precision is not None)
        if bf16:
            autocast = contextlib.nullcontext  # the prepared copy computes in bf16 itself
    total = torch.zeros(num_classes, num_classes, dtype=torch.long)
    per_image: list[dict] = []
    kept: dict[int, torch.Tensor] = {}
    start = 0
    for x, t in head_batches(cfg, env, protocol, dataset, "B"):
        truth = target_masks(t, where)
        with autocast():
            logits = head(x.to(device).contiguous(memory_format=layout))
        pred = logits.argmax(1).cpu()
        names = image_names(dataset, start, x.shape[0])
        for j in range(x.shape[0]):
            i = start + j
            try:
                cm = M.confusion_matrix(pred[j], truth[j], num_classes)
            except ValueError as exc:
                raise DataError(f"{where}, image {names[j]!r}: {exc}") from None
            total += cm
            s = M.json_scores(M.segmentation_scores(cm, cfg.convention))  # percent
            per_image.append({"name": names[j], "pixel_accuracy": s["pixel_accuracy"],
                              "mIoU": s["miou"], "iou": s["iou"]})
            if i in keep:
                kept[i] = pred[j].to(torch.uint8)
        start += x.shape[0]
    return total, per_image, kept
