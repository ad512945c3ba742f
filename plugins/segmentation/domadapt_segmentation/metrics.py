"""Segmentation metrics from one confusion matrix accumulated over a whole test set.

:func:`confusion_matrix` counts (true, predicted) pixel pairs of a batch with one ``bincount``; the matrices of all
batches are summed (:class:`ConfusionAccumulator`) and :func:`segmentation_scores` turns the total into per-class
IoU, accuracy, recall and precision, their means and the pixel accuracy. Rows are ground truth, columns prediction:
``cm[t, p]`` counts pixels of true class ``t`` predicted as ``p``. Class 0 is *unlabeled* (MFNet's ids:
:data:`MFNET_CLASSES`).

Two conventions are in use on the MFNet dataset, and their figures are not comparable. Both are read off the
official code: ``mfnet`` from haqishen/MFNet-pytorch (``util/util.py`` ``calculate_result``, printed by
``test.py``), ``rtfnet`` from yuxiangsun/RTFNet (``util/util.py`` ``compute_results``, printed by ``run_demo.py``
and written by ``train.py``'s ``testing``). ``TP_c = cm[c, c]``, ``row_c`` the truth pixels of ``c``, ``col_c``
the pixels predicted as ``c``; K classes, 0 = unlabeled.

===================== ============================================= ==============================================
                      ``mfnet`` (default)                           ``rtfnet``
===================== ============================================= ==============================================
per-class accuracy    column-normalised: ``TP_c / col_c`` over all  row-normalised: ``TP_c / row_c`` over all
                      rows, i.e. a *precision* (a truth-unlabeled   columns, i.e. the *recall* (a truth-c pixel
                      pixel predicted c lowers it)                  predicted unlabeled lowers it)
IoU, c >= 1           ``TP / (row_c[1:] + col_c[1:] - TP)``: a      ``TP / (row_c + col_c - TP)``: both count
                      truth-c pixel predicted unlabeled is *not* a
                      false negative, a truth-unlabeled pixel
                      predicted c is *not* a false positive
IoU of unlabeled      not computed; it enters the mean as 0         computed like any class
class avg. accuracy   mean over all K classes, unlabeled included   mean over all K classes, unlabeled included
mIoU                  ``sum(IoU[1:]) / K`` (the unlabeled slot      mean over all K classes, unlabeled included
                      counts as a 0)
pixel accuracy        ``sum(TP[1:]) / sum(row[1:])``: truth-        not in the official code; here ``trace /
                      unlabeled pixels left out, labelled pixels    total`` over every pixel (unlabeled is a
                      predicted unlabeled count as wrong            class there)
0/0 (official code)   a class never predicted: accuracy 0 and IoU   0/0 is NaN; ``run_demo.py`` prints both
                      0 (NaN for unlabeled's accuracy); IoU 0/0     ``np.mean`` (a NaN makes the mean NaN) and
                      (predicted only on unlabeled truth) NaN;      ``np.mean(np.nan_to_num(x))`` (NaN as 0, still
                      the means always divide by K                  divided by K); ``train.py`` writes the latter
===================== ============================================= ==============================================

So the MFNet code's per-class "accuracy" is the same ratio as RTFNet's per-class *precision*; RTFNet's README notes
that its Acc and IoU differ from MFNet's and that it counts the unlabeled class. Both return here ``recall``
(``TP_c / row_c``) and ``precision`` (``TP_c / col_c``) per class as well, whatever the convention; ``accuracy`` and
the class average are the convention's choice (``accuracy_is`` says which).

Classes absent from the ground truth. A ratio whose denominator is empty is ``None`` when the class has no
ground-truth pixel (nothing to measure), and ``0.0`` when it has some (none of them was recognised, e.g. a class
never predicted under ``mfnet``: the official code's 0 too). With ``absent="skip"`` (the default) a ``None`` is
left out of its mean, and the ``*_ids`` / ``*_divisor`` entries say what was averaged; with ``absent="zero"`` it
counts as 0 over all K classes, which reproduces the printed figures of the MFNet code and RTFNet's
``nan_to_num`` average (up to their NaN edge cases above). On the full MFNet test set every class is present and
the two agree. Deviations from the official code, in cases that do not arise on that test set: RTFNet's precision
of a present class never predicted is NaN there and 0 here; MFNet's unlabeled accuracy when nothing is predicted
unlabeled is NaN there and 0 here.

The MDI paper (Han et al., ICRA 2020, Table II): per-class accuracy for all nine classes *unlabeled included*,
"class avg." and mIoU, in percent; its text says it follows the MFNet paper's procedure. The MDI code
(sejong-rcv/MDII) holds no segmentation evaluation, so the convention is not stated there. The table is consistent
with ``mfnet`` and not with ``rtfnet``: its class averages are the plain mean of its nine columns (source-only
MFNet: (93.2 + 7.2 + 8.5) / 9 = 12.1), and in its source-only MFNet row (accuracy 0 from bike on, mIoU 5.4) the
``rtfnet`` bound IoU <= recall would cap the unlabeled IoU at 9 x 5.4 = 48.6 %, while a 93.2 % unlabeled recall
makes it at least 93.2 % x the unlabeled share of the pixels: only possible if unlabeled covered at most 52 % of
them, whereas everything outside the eight object classes (road, sky, buildings) is unlabeled and covers most of
every MFNet image. Under ``mfnet`` the row is possible, since its IoU ignores the unlabeled row and column that its
accuracy counts. ``mfnet`` is therefore the default.

Fractions are in [0, 1]; :func:`json_scores` gives percent, as the tables print.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import torch

from domadapt.plugin import DataError, RecipeError

__all__ = [
    "CONVENTIONS", "DEFAULT_CONVENTION", "MFNET_CLASSES", "ConfusionAccumulator", "ConventionError", "MaskError",
    "confusion_matrix", "json_scores", "segmentation_scores",
]

MFNET_CLASSES = ("unlabeled", "car", "person", "bike", "curve", "car_stop", "guardrail", "color_cone", "bump")
CONVENTIONS = ("mfnet", "rtfnet")
DEFAULT_CONVENTION = "mfnet"
_ABSENT = ("skip", "zero")
_RATIOS = ("iou", "accuracy", "recall", "precision")


class MaskError(DataError, ValueError):
    """A mask or confusion matrix is unusable: ids outside 0..K-1, shapes that disagree, a non-integer dtype.

    A :class:`ValueError` for library callers and a :class:`~domadapt.errors.DataError` for the CLI's one-line
    report.
    """


class ConventionError(RecipeError, ValueError):
    """An unknown metric convention or absent-class policy."""


# ----------------------------------------------------------------------------------------------- confusion matrix

def _ids(x: Any, what: str) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))
    if t.dtype == torch.bool or t.is_floating_point() or t.is_complex():
        raise MaskError(f"{what} must hold integer class ids, got dtype {t.dtype} (take the argmax of the logits "
                        f"first)")
    return t


def confusion_matrix(pred: torch.Tensor, truth: torch.Tensor, num_classes: int) -> torch.Tensor:
    """Count (true, predicted) pixel pairs.

    Args:
        pred: predicted class ids, any shape (e.g. (N, H, W)); a tensor (any device) or an array.
        truth: ground-truth class ids, the same shape.
        num_classes: K; every id must lie in 0..K-1.

    Returns:
        int64 tensor (K, K) on the CPU: ``[t, p]`` counts pixels of true class ``t`` predicted as ``p``. The
        counting runs on ``truth``'s device.

    Raises:
        MaskError (a ValueError): shapes that differ, a non-integer dtype, or an id outside 0..K-1 (named with the
            number of pixels that hold a bad id).
    """
    if isinstance(num_classes, bool) or not isinstance(num_classes, (int, np.integer)) or num_classes < 1:
        raise MaskError(f"num_classes is {num_classes!r}; expected a positive integer")
    k = int(num_classes)
    p, t = _ids(pred, "prediction"), _ids(truth, "ground truth")
    if p.shape != t.shape:
        raise MaskError(f"prediction shape {tuple(p.shape)} and ground-truth shape {tuple(t.shape)} differ; "
                        f"expected one predicted id per labelled pixel")
    if t.numel() == 0:
        return torch.zeros((k, k), dtype=torch.int64)
    t = t.reshape(-1).long()
    p = p.reshape(-1).to(t.device).long()
    for name, v in (("ground-truth", t), ("predicted", p)):
        lo, hi = torch.aminmax(v)
        lo, hi = int(lo), int(hi)
        if lo < 0 or hi >= k:
            bad = lo if lo < 0 else hi
            count = int(((v < 0) | (v >= k)).sum())
            raise MaskError(f"{name} class id {bad} is outside 0..{k - 1} (num_classes={k}; {count} pixels hold "
                            f"ids outside that range)")
    # One pass over the pixels: flat (true, predicted) index, counted.
    counts = torch.bincount(t * k + p, minlength=k * k)
    return counts.reshape(k, k).cpu()


class ConfusionAccumulator:
    """The sum of the confusion matrices of every batch of a test set.

    >>> acc = ConfusionAccumulator(9)
    >>> for logits, masks in batches:            # doctest: +SKIP
    ...     acc.update(logits.argmax(1), masks)
    >>> acc.scores()["miou"]                     # doctest: +SKIP
    """

    def __init__(self, num_classes: int):
        if isinstance(num_classes, bool) or not isinstance(num_classes, (int, np.integer)) or num_classes < 1:
            raise MaskError(f"num_classes is {num_classes!r}; expected a positive integer")
        self.num_classes = int(num_classes)
        self._matrix = torch.zeros((self.num_classes, self.num_classes), dtype=torch.int64)

    def update(self, pred: torch.Tensor, truth: torch.Tensor) -> "ConfusionAccumulator":
        """Add one batch (any shapes, the same for both); returns self."""
        self._matrix += confusion_matrix(pred, truth, self.num_classes)
        return self

    def merge(self, other: "ConfusionAccumulator | torch.Tensor | np.ndarray") -> "ConfusionAccumulator":
        """Add another accumulator's (or a (K, K) matrix's) counts, e.g. from another worker; returns self."""
        m = other.matrix if isinstance(other, ConfusionAccumulator) else _matrix(other)
        if tuple(m.shape) != (self.num_classes, self.num_classes):
            raise MaskError(f"cannot merge a {tuple(m.shape)} confusion matrix into a {self.num_classes}-class one")
        self._matrix += torch.as_tensor(np.rint(m.numpy()) if m.is_floating_point() else m, dtype=torch.int64)
        return self

    def reset(self) -> None:
        self._matrix.zero_()

    @property
    def matrix(self) -> torch.Tensor:
        """A copy of the accumulated int64 (K, K) matrix, rows truth, columns prediction."""
        return self._matrix.clone()

    @property
    def pixels(self) -> int:
        return int(self._matrix.sum())

    def scores(self, convention: str = DEFAULT_CONVENTION, class_names: Sequence[str] | None = None,
               absent: str = "skip") -> dict[str, Any]:
        """:func:`segmentation_scores` of the accumulated matrix."""
        return segmentation_scores(self._matrix, convention, class_names, absent)


# ----------------------------------------------------------------------------------------------- scores

def _matrix(cm: Any) -> torch.Tensor:
    m = cm.detach().cpu() if isinstance(cm, torch.Tensor) else torch.as_tensor(np.asarray(cm))
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] < 1:
        raise MaskError(f"a confusion matrix must be square (K, K); got shape {tuple(m.shape)}")
    if m.dtype == torch.bool or m.is_complex():
        raise MaskError(f"a confusion matrix holds pixel counts, got dtype {m.dtype}")
    f = m.double()
    if not torch.isfinite(f).all() or bool((f < 0).any()):
        raise MaskError("a confusion matrix holds pixel counts; it has negative, NaN or infinite entries")
    return m


def _ratio(num: np.ndarray, den: np.ndarray, present: np.ndarray) -> list[float | None]:
    out: list[float | None] = []
    for n, d, has in zip(num.tolist(), den.tolist(), present.tolist()):
        out.append(n / d if d > 0 else (0.0 if has else None))
    return out


def _mean(values: Sequence[float | None], ids: Sequence[int], absent: str,
          zero_slots: int = 0) -> tuple[float | None, list[int], int]:
    """Mean of ``values[ids]``; ``zero_slots`` extra zeros in the divisor (MFNet's unlabeled IoU)."""
    if absent == "zero":
        used = list(ids)
        total = sum(values[i] or 0.0 for i in used)
    else:
        used = [i for i in ids if values[i] is not None]
        total = sum(values[i] for i in used)  # type: ignore[misc]
    divisor = len(used) + zero_slots
    return (total / divisor if used else None), used, divisor


def segmentation_scores(cm: Any, convention: str = DEFAULT_CONVENTION, class_names: Sequence[str] | None = None,
                        absent: str = "skip") -> dict[str, Any]:
    """Per-class and mean figures of an accumulated confusion matrix under one convention (module docstring).

    Args:
        cm: (K, K) pixel counts, rows truth, columns prediction (a tensor or an array); class 0 is unlabeled.
        convention: ``"mfnet"`` (default; MFNet-pytorch's ``calculate_result``) or ``"rtfnet"`` (RTFNet's
            ``compute_results``).
        class_names: K names; :data:`MFNET_CLASSES` when K is 9, else ``class_0`` … by default.
        absent: ``"skip"``: a per-class ``None`` is left out of its mean; ``"zero"``: it counts as 0 (the official
            scripts' printed means).

    Returns:
        A dict of plain Python values, fractions in [0, 1] (``None`` where undefined):

        * ``convention``, ``absent``, ``class_names``, ``accuracy_is`` (``"precision"`` for mfnet, ``"recall"``
          for rtfnet);
        * per class, lists of K: ``iou``, ``accuracy`` (the convention's), ``recall`` (``TP / row``),
          ``precision`` (``TP / column``); under mfnet ``iou[0]`` is ``None`` (never computed);
        * ``class_average_accuracy`` with ``class_average_ids`` (the classes averaged) and ``class_average_divisor``;
        * ``miou`` with ``miou_ids`` and ``miou_divisor`` (under mfnet one more than the ids: the
          unlabeled slot, a 0, as the MFNet code averages);
        * ``pixel_accuracy`` with ``pixel_accuracy_ids`` (the truth classes whose pixels it counts);
        * ``absent_ids`` (classes with no ground-truth pixel), ``pixels`` (all pixels counted).

    Raises:
        ConventionError (a ValueError): an unknown ``convention`` or ``absent``.
        MaskError (a ValueError): a matrix that is not square, has negative entries, or too few classes;
            ``class_names`` of the wrong length.
    """
    if convention not in CONVENTIONS:
        raise ConventionError(f"unknown metric convention {convention!r}; accepted: {', '.join(CONVENTIONS)}")
    if absent not in _ABSENT:
        raise ConventionError(f"unknown absent-class policy {absent!r}; accepted: {', '.join(_ABSENT)}")
    m = _matrix(cm).double().numpy()
    k = m.shape[0]
    if convention == "mfnet" and k < 2:
        raise MaskError(f"the mfnet convention needs the unlabeled class 0 and at least one other; got K={k}")
    if class_names is None:
        names = list(MFNET_CLASSES) if k == len(MFNET_CLASSES) else [f"class_{i}" for i in range(k)]
    else:
        names = [str(n) for n in class_names]
        if len(names) != k:
            raise MaskError(f"{len(names)} class names for a {k}-class confusion matrix")

    tp = np.diag(m)
    rows, cols = m.sum(axis=1), m.sum(axis=0)
    present = rows > 0
    recall = _ratio(tp, rows, present)
    precision = _ratio(tp, cols, present)
    everything = list(range(k))

    if convention == "mfnet":
        # Unlabeled predictions are no false negatives and unlabeled truth no false positives for the IoU.
        iou_den = m[:, 1:].sum(axis=1) + m[1:, :].sum(axis=0) - tp
        iou = [None] + _ratio(tp[1:], iou_den[1:], present[1:])
        accuracy, accuracy_is = precision, "precision"
        miou, iou_ids, iou_div = _mean(iou, range(1, k), absent, zero_slots=1)
        labelled = float(rows[1:].sum())
        pixel_acc = float(tp[1:].sum()) / labelled if labelled > 0 else None
        pixel_ids = list(range(1, k))
    else:
        iou = _ratio(tp, rows + cols - tp, present)
        accuracy, accuracy_is = recall, "recall"
        miou, iou_ids, iou_div = _mean(iou, everything, absent)
        total = float(m.sum())
        pixel_acc = float(tp.sum()) / total if total > 0 else None
        pixel_ids = everything
    avg, avg_ids, avg_div = _mean(accuracy, everything, absent)

    return {
        "convention": convention,
        "absent": absent,
        "class_names": names,
        "accuracy_is": accuracy_is,
        "iou": iou,
        "accuracy": list(accuracy),
        "recall": recall,
        "precision": precision,
        "class_average_accuracy": avg,
        "class_average_ids": avg_ids,
        "class_average_divisor": avg_div,
        "miou": miou,
        "miou_ids": iou_ids,
        "miou_divisor": iou_div,
        "pixel_accuracy": pixel_acc,
        "pixel_accuracy_ids": pixel_ids,
        "absent_ids": [i for i in everything if not present[i]],
        "pixels": int(round(float(m.sum()))),
    }


_FIGURES = ("iou", "accuracy", "recall", "precision", "class_average_accuracy", "miou", "pixel_accuracy")


def json_scores(scores: dict[str, Any], percent: bool = True, ndigits: int | None = None) -> dict[str, Any]:
    """:func:`segmentation_scores`' dict ready for ``json.dumps``: figures in percent (as the papers' tables print).

    Every ratio (per-class lists and the means) is multiplied by 100 when ``percent`` (``unit`` says which) and
    rounded to ``ndigits`` when given; ``None``, NaN and infinities become ``None``; numpy and torch scalars become
    Python numbers. A ``per_class`` mapping ``{name: {"iou": …, "accuracy": …, "recall": …, "precision": …}}`` is
    added for readers that look classes up by name.
    """
    scale = 100.0 if percent else 1.0

    def num(v: Any) -> float | None:
        if v is None:
            return None
        v = float(v) * scale
        if not math.isfinite(v):
            return None
        return round(v, ndigits) if ndigits is not None else v

    def plain(v: Any) -> Any:
        if isinstance(v, torch.Tensor):
            v = v.tolist()
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {str(a): plain(b) for a, b in v.items()}
        return v

    out: dict[str, Any] = {}
    for key, value in scores.items():
        if key in _FIGURES:
            out[key] = [num(v) for v in value] if isinstance(value, (list, tuple)) else num(value)
        else:
            out[key] = plain(value)
    out["unit"] = "percent" if percent else "fraction"
    names = out.get("class_names")
    if names is not None:
        out["per_class"] = {name: {r: out[r][i] for r in _RATIOS if r in out} for i, name in enumerate(names)}
    return out
