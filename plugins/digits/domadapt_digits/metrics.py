"""Classification metrics from a confusion matrix.

The confusion matrix has true classes as rows and predicted classes as columns, so row ``k`` sums to the number
of test samples of class ``k``. Accuracies are fractions in [0, 1]; the task reports them in percent, as the
domain-adaptation papers do (e.g. French et al., ICLR 2018, Table 1).
"""

from __future__ import annotations

import math
from typing import Any

import torch

__all__ = ["confusion_matrix", "accuracy", "per_class_accuracy", "json_floats"]


def confusion_matrix(pred: torch.Tensor, target: torch.Tensor, num_classes: int) -> torch.Tensor:
    """Count (true, predicted) pairs.

    Args:
        pred: predicted classes, shape (N,).
        target: true classes, shape (N,).
        num_classes: number of classes K; every value must lie in [0, K).

    Returns:
        A LongTensor (K, K): entry ``[t, p]`` counts samples of true class ``t`` predicted as ``p``.

    Raises:
        ValueError: on shapes that differ or are not 1-D, or a class outside [0, K).
    """
    if isinstance(num_classes, bool) or not isinstance(num_classes, int) or num_classes < 1:
        raise ValueError(f"num_classes is {num_classes!r}; expected a positive integer")
    pred, target = torch.as_tensor(pred).long().flatten().cpu(), torch.as_tensor(target).long().flatten().cpu()
    if pred.shape != target.shape:
        raise ValueError(f"{pred.numel()} predictions but {target.numel()} targets; expected one per sample")
    for name, values in (("prediction", pred), ("target", target)):
        bad = values[(values < 0) | (values >= num_classes)]
        if bad.numel():
            raise ValueError(f"{name} class {int(bad[0])} is outside [0, {num_classes}) "
                             f"(num_classes={num_classes})")
    # One bincount over flat (true, predicted) indices instead of a Python loop over samples.
    counts = torch.bincount(target * num_classes + pred, minlength=num_classes * num_classes)
    return counts.reshape(num_classes, num_classes)


def accuracy(cm: torch.Tensor) -> float:
    """Overall accuracy: the diagonal over all samples; ``nan`` for an empty matrix."""
    total = int(cm.sum())
    return float(cm.diagonal().sum()) / total if total else math.nan


def per_class_accuracy(cm: torch.Tensor) -> torch.Tensor:
    """Recall of each class: diagonal over row sums, float64 (K,); ``nan`` for a class with no samples.

    ``nan`` (rather than 0) keeps "no samples" apart from "all wrong"; :func:`json_floats` turns it into ``None``
    for JSON, which has no NaN.
    """
    rows = cm.sum(dim=1).double()
    out = torch.full_like(rows, math.nan)
    has = rows > 0
    out[has] = cm.diagonal().double()[has] / rows[has]
    return out


def json_floats(values: Any, scale: float = 1.0) -> Any:
    """A tensor or nested list of numbers as plain Python floats times ``scale``, with nan/inf as ``None``."""
    if isinstance(values, torch.Tensor):
        values = values.tolist()
    if isinstance(values, (list, tuple)):
        return [json_floats(v, scale) for v in values]
    value = float(values) * scale
    return value if math.isfinite(value) else None
