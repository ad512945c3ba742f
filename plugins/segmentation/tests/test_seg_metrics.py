"""Segmentation metrics against worked examples computed by hand, under both conventions (MFNet's and RTFNet's)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from domadapt.errors import DataError
from domadapt_segmentation.metrics import (
    MFNET_CLASSES, ConfusionAccumulator, ConventionError, MaskError, confusion_matrix, json_scores,
    segmentation_scores,
)

# Four classes: 0 unlabeled, 1 car, 2 person, 3 bike. Rows truth, columns prediction. Bike is absent from the
# truth and never predicted; 4 car and 6 person pixels are predicted unlabeled; 5 + 3 unlabeled pixels are
# predicted car / person.
#
#              pred: unl  car  per  bike   row
CM = np.array([[50,   5,   3,   0],     # 58  unlabeled
               [4,   20,   2,   0],     # 26  car
               [6,    3,  10,   0],     # 19  person
               [0,    0,   0,   0]])    # 0   bike
#        column:  60   28   15    0       103 pixels
#
# mfnet (by hand):
#   accuracy = TP / column (all rows):  unl 50/60 = 5/6, car 20/28 = 5/7, person 10/15 = 2/3, bike None.
#   class avg (skip): (5/6 + 5/7 + 2/3) / 3 = (35 + 30 + 28) / 42 / 3 = 93/126 = 31/42; zero: 93/42 / 4 = 93/168.
#   IoU without the unlabeled column in the row sum and the unlabeled row in the column sum (so the 4 car pixels
#   predicted unlabeled are no false negatives and the 5 unlabeled pixels predicted car no false positives):
#     car    20 / ((20 + 2 + 0) + (20 + 3 + 0) - 20) = 20 / 25 = 4/5
#     person 10 / ((3 + 10 + 0) + (2 + 10 + 0) - 10) = 10 / 15 = 2/3
#     bike   0/0 -> None; unlabeled: not computed (None), a 0 in the mean.
#   mIoU (skip): (4/5 + 2/3) / (2 + 1) = 22/15 / 3 = 22/45; zero: 22/15 / 4 = 11/30.
#   pixel accuracy: (20 + 10) / (26 + 19) = 30/45 = 2/3 (unlabeled truth left out).
# rtfnet (by hand):
#   accuracy = recall = TP / row: unl 50/58 = 25/29, car 20/26 = 10/13, person 10/19, bike None.
#   class avg (skip): (25/29 + 10/13 + 10/19) / 3 = (6175 + 5510 + 3770) / 7163 / 3 = 15455/21489.
#   IoU = TP / (row + column - TP): unl 50/(58+60-50) = 25/34, car 20/(26+28-20) = 10/17, person 10/(19+15-10)
#   = 5/12, bike None. mIoU (skip): (25/34 + 20/34 + 5/12) / 3 = (270 + 85) / 204 / 3 = 355/612; zero: 355/816.
#   pixel accuracy: (50 + 20 + 10) / 103 = 80/103.
# Both: precision = TP / column = 5/6, 5/7, 2/3, None; recall = 25/29, 10/13, 10/19, None.

NAMES = ["unlabeled", "car", "person", "bike"]


def _close(got, want):
    assert len(got) == len(want)
    for g, w in zip(got, want):
        if w is None:
            assert g is None
        else:
            assert g == pytest.approx(w)


def test_mfnet_convention_worked_example():
    s = segmentation_scores(torch.as_tensor(CM), "mfnet", class_names=NAMES)
    assert s["convention"] == "mfnet" and s["accuracy_is"] == "precision" and s["class_names"] == NAMES
    _close(s["accuracy"], [5 / 6, 5 / 7, 2 / 3, None])
    _close(s["precision"], [5 / 6, 5 / 7, 2 / 3, None])
    _close(s["recall"], [25 / 29, 10 / 13, 10 / 19, None])
    _close(s["iou"], [None, 4 / 5, 2 / 3, None])
    assert s["class_average_accuracy"] == pytest.approx(31 / 42)
    assert s["class_average_ids"] == [0, 1, 2] and s["class_average_divisor"] == 3
    assert s["miou"] == pytest.approx(22 / 45)
    assert s["miou_ids"] == [1, 2] and s["miou_divisor"] == 3  # the unlabeled slot counts as a 0
    assert s["pixel_accuracy"] == pytest.approx(2 / 3) and s["pixel_accuracy_ids"] == [1, 2, 3]
    assert s["absent_ids"] == [3] and s["pixels"] == 103


def test_rtfnet_convention_worked_example():
    s = segmentation_scores(CM, "rtfnet", class_names=NAMES)
    assert s["accuracy_is"] == "recall"
    _close(s["accuracy"], [25 / 29, 10 / 13, 10 / 19, None])
    _close(s["precision"], [5 / 6, 5 / 7, 2 / 3, None])
    _close(s["iou"], [25 / 34, 10 / 17, 5 / 12, None])
    assert s["class_average_accuracy"] == pytest.approx(15455 / 21489)
    assert s["miou"] == pytest.approx(355 / 612)
    assert s["miou_ids"] == [0, 1, 2] and s["miou_divisor"] == 3
    assert s["pixel_accuracy"] == pytest.approx(80 / 103) and s["pixel_accuracy_ids"] == [0, 1, 2, 3]


def test_absent_zero_divides_by_every_class_as_the_official_scripts_print():
    m = segmentation_scores(CM, "mfnet", absent="zero")
    assert m["class_average_accuracy"] == pytest.approx(93 / 168) and m["class_average_divisor"] == 4
    assert m["miou"] == pytest.approx(11 / 30) and m["miou_ids"] == [1, 2, 3] and m["miou_divisor"] == 4
    r = segmentation_scores(CM, "rtfnet", absent="zero")
    assert r["miou"] == pytest.approx(355 / 816) and r["miou_divisor"] == 4
    # The per-class figures do not depend on the policy.
    assert m["iou"] == segmentation_scores(CM, "mfnet")["iou"]


# Three classes: 0 unlabeled, 1 car, 2 person. Car is in the truth but never predicted (all 3 of its pixels are
# predicted unlabeled); person is absent from the truth but predicted on 2 unlabeled pixels.
#
#               pred: unl car per   row
EDGE = np.array([[10,  0,  2],    # 12
                 [3,   0,  0],    # 3
                 [0,   0,  0]])   # 0
#        column:   13   0   2
# mfnet: accuracy unl 10/13; car: nothing predicted but present -> 0 (the MFNet code's 0 too); person 0/2 = 0.
#   IoU car: (0 + 0 - 0) = 0/0 but car is present -> 0; person: (0 + 0 - 0) = 0/0 and absent -> None.
#   mIoU (skip): 0 / (1 + 1) = 0; class avg (skip): (10/13 + 0 + 0) / 3 = 10/39; pixel accuracy 0 / 3 = 0.
# rtfnet: recall unl 10/12 = 5/6, car 0/3 = 0, person None (no truth pixel).
#   IoU unl 10/(12+13-10) = 2/3, car 0/(3+0-0) = 0, person 0/(0+2-0) = 0 (all false positives).
#   mIoU (2/3 + 0 + 0) / 3 = 2/9; class avg (skip) (5/6 + 0) / 2 = 5/12, (zero) 5/18.


def test_classes_never_predicted_or_absent_from_the_truth():
    m = segmentation_scores(EDGE, "mfnet")
    _close(m["accuracy"], [10 / 13, 0.0, 0.0])
    _close(m["iou"], [None, 0.0, None])
    assert m["miou"] == 0.0 and m["miou_ids"] == [1] and m["miou_divisor"] == 2
    assert m["class_average_accuracy"] == pytest.approx(10 / 39)
    assert m["pixel_accuracy"] == 0.0 and m["absent_ids"] == [2]
    r = segmentation_scores(EDGE, "rtfnet")
    _close(r["recall"], [5 / 6, 0.0, None])
    _close(r["iou"], [2 / 3, 0.0, 0.0])
    assert r["miou"] == pytest.approx(2 / 9)
    assert r["class_average_accuracy"] == pytest.approx(5 / 12) and r["class_average_ids"] == [0, 1]
    assert segmentation_scores(EDGE, "rtfnet", absent="zero")["class_average_accuracy"] == pytest.approx(5 / 18)


def test_empty_matrix_gives_none_everywhere():
    for convention in ("mfnet", "rtfnet"):
        s = segmentation_scores(np.zeros((9, 9), int), convention)
        assert s["miou"] is None and s["class_average_accuracy"] is None and s["pixel_accuracy"] is None
        assert all(v is None for v in s["iou"]) and s["class_names"] == list(MFNET_CLASSES)


def test_scores_refuse_bad_arguments():
    with pytest.raises(ConventionError, match="unknown metric convention 'sklearn'; accepted: mfnet, rtfnet"):
        segmentation_scores(CM, "sklearn")
    with pytest.raises(ValueError, match="accepted: skip, zero"):
        segmentation_scores(CM, absent="nan")
    with pytest.raises(MaskError, match="square"):
        segmentation_scores(np.zeros((3, 4)))
    with pytest.raises(MaskError, match="2 class names for a 4-class"):
        segmentation_scores(CM, class_names=["a", "b"])
    with pytest.raises(MaskError, match="negative"):
        segmentation_scores(-np.eye(3))


def test_confusion_matrix_counts_truth_rows_prediction_columns():
    truth = torch.tensor([[0, 1, 1], [2, 2, 0]])
    pred = torch.tensor([[0, 1, 0], [2, 1, 1]])
    cm = confusion_matrix(pred, truth, 3)
    assert cm.dtype == torch.int64
    # (t, p) pairs: (0,0) (1,1) (1,0) (2,2) (2,1) (0,1)
    assert cm.tolist() == [[1, 1, 0], [1, 1, 0], [0, 1, 1]]
    # Any shape, numpy and uint8 too.
    assert confusion_matrix(pred.numpy().astype(np.uint8).reshape(-1), truth.reshape(-1), 3).tolist() == cm.tolist()
    assert confusion_matrix(torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long), 3).sum() == 0


def test_confusion_matrix_refuses_bad_ids_and_shapes():
    truth = torch.tensor([[0, 1], [9, 2]])
    with pytest.raises(ValueError, match=r"ground-truth class id 9 is outside 0\.\.8 \(num_classes=9; 1 pixels"):
        confusion_matrix(torch.zeros(2, 2, dtype=torch.long), truth, 9)
    with pytest.raises(MaskError, match="predicted class id -1 is outside 0..8"):
        confusion_matrix(torch.tensor([[0, -1], [0, 0]]), torch.zeros(2, 2, dtype=torch.long), 9)
    with pytest.raises(MaskError, match=r"prediction shape \(2, 3\) and ground-truth shape \(2, 2\) differ"):
        confusion_matrix(torch.zeros(2, 3, dtype=torch.long), torch.zeros(2, 2, dtype=torch.long), 9)
    with pytest.raises(MaskError, match="integer class ids, got dtype torch.float32"):
        confusion_matrix(torch.zeros(2, 2), torch.zeros(2, 2, dtype=torch.long), 9)
    with pytest.raises(MaskError, match="positive integer"):
        confusion_matrix(torch.zeros(2), torch.zeros(2), 0)
    assert issubclass(MaskError, DataError)  # one readable line from the CLI


def test_batches_summed_equal_one_matrix_and_accumulators_merge():
    g = torch.Generator().manual_seed(0)
    truth = torch.randint(0, 9, (4, 48, 64), generator=g)
    pred = torch.randint(0, 9, (4, 48, 64), generator=g)
    whole = confusion_matrix(pred, truth, 9)
    assert int(whole.sum()) == 4 * 48 * 64
    a, b = ConfusionAccumulator(9), ConfusionAccumulator(9)
    a.update(pred[:1], truth[:1]).update(pred[1:2], truth[1:2])
    b.update(pred[2:], truth[2:])
    assert torch.equal(a.merge(b).matrix, whole) and a.pixels == whole.sum()
    assert a.scores("rtfnet") == segmentation_scores(whole, "rtfnet")
    a.merge(whole.numpy())
    assert torch.equal(a.matrix, 2 * whole)
    a.matrix.zero_()  # a copy: the accumulator is untouched
    assert a.pixels == 2 * whole.sum()
    with pytest.raises(MaskError, match="cannot merge a \\(3, 3\\)"):
        a.merge(np.zeros((3, 3)))
    a.reset()
    assert a.pixels == 0


def test_json_scores_in_percent():
    s = segmentation_scores(CM, "mfnet", class_names=NAMES)
    j = json_scores(s, ndigits=2)
    json.dumps(j, allow_nan=False)
    assert j["unit"] == "percent"
    assert j["miou"] == 48.89 and j["class_average_accuracy"] == 73.81 and j["pixel_accuracy"] == 66.67
    assert j["iou"] == [None, 80.0, 66.67, None]
    assert j["per_class"]["car"] == {"iou": 80.0, "accuracy": 71.43, "recall": 76.92, "precision": 71.43}
    assert j["miou_ids"] == [1, 2] and j["class_names"] == NAMES
    f = json_scores(s, percent=False)
    assert f["unit"] == "fraction" and f["miou"] == pytest.approx(22 / 45)
