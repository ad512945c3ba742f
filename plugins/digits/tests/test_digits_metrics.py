"""Metrics against a worked example computed by hand."""

import json
import math

import pytest
import torch

from domadapt_digits.metrics import accuracy, confusion_matrix, json_floats, per_class_accuracy

# Six samples, four classes; class 3 never occurs.
TARGET = torch.tensor([0, 0, 1, 1, 1, 2])
PRED = torch.tensor([0, 1, 1, 1, 0, 2])


def test_confusion_matrix_rows_are_true_classes():
    cm = confusion_matrix(PRED, TARGET, 4)
    assert cm.dtype == torch.long
    # true 0: one right, one taken for 1; true 1: two right, one taken for 0; true 2: right; true 3: none.
    assert cm.tolist() == [[1, 1, 0, 0], [1, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]]
    assert int(cm.sum()) == 6


def test_accuracy_and_per_class():
    cm = confusion_matrix(PRED, TARGET, 4)
    assert accuracy(cm) == pytest.approx(4 / 6)
    pc = per_class_accuracy(cm)
    assert pc[:3].tolist() == pytest.approx([1 / 2, 2 / 3, 1.0])
    assert math.isnan(pc[3])
    as_json = json_floats(pc, 100.0)
    assert as_json[:3] == pytest.approx([50.0, 200 / 3, 100.0]) and as_json[3] is None
    json.dumps(as_json, allow_nan=False)  # valid JSON: no NaN token


def test_empty_matrix_accuracy_is_nan():
    assert math.isnan(accuracy(torch.zeros(3, 3, dtype=torch.long)))


@pytest.mark.parametrize("pred, target, match", [
    (torch.tensor([0, 4]), torch.tensor([0, 1]), "prediction class 4"),
    (torch.tensor([0, 1]), torch.tensor([-1, 1]), "target class -1"),
    (torch.tensor([0, 1, 2]), torch.tensor([0, 1]), "3 predictions but 2 targets"),
])
def test_confusion_matrix_rejects_bad_input(pred, target, match):
    with pytest.raises(ValueError, match=match):
        confusion_matrix(pred, target, 4)
