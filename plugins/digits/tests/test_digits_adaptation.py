"""The classification task's head adaptation protocols (task.adaptation) on the tiny bar stand-ins."""

import pytest
import torch
from test_digits_task import BarDataset, Routed, make_env, make_task

from domadapt.config import build
from domadapt.data.base import TensorImages
from domadapt.errors import RecipeError
from domadapt_digits.task import ClassificationTask


class UnlabelledTrainBars(BarDataset):
    """Bars whose train split has no labels (-1): a head adaptation protocol must never need them."""

    def load(self, split):
        data = super().load(split)
        if split == "train":
            return TensorImages(data.images, torch.full_like(data.labels, -1))
        return data


def test_head_adaptation_rows_are_named_by_method_and_never_read_target_labels():
    target = UnlabelledTrainBars(BarDataset.Config(thick=True, seed=5))
    task = make_task(protocols=["source_only", "head_adaptation", "adapted_head_adaptation"],
                     adaptation=[{"name": "dann"}, {"name": "se"}])
    result = task.run(make_env(target=target))
    assert list(result.rows) == ["source_only", "dann", "se", "adapted+dann", "adapted+se"]
    assert result.row_titles["se"] == "se (head adaptation)" and result.row_titles["adapted+se"] == "adapted + se"
    for row in ("dann", "se", "adapted+dann"):
        d = result.details[row]
        assert 0.0 <= d["accuracy"] <= 100.0 and d["test_size"] == 40 and d["train_size"] == 40
        assert [e["epoch"] for e in d["adaptation_log"]] == [1, 2]
    assert result.details["se"]["adaptation"] == "se"
    assert "mask_rate" in result.details["se"]["adaptation_log"][0]


def test_source_test_accuracy_is_scored_by_the_methods_source_predictor(monkeypatch):
    from domadapt.adaptations.dann import DANN

    class Always(torch.nn.Module):  # predicts class `label` for every image
        def __init__(self, label):
            super().__init__()
            self.label = label

        def forward(self, x):
            return torch.nn.functional.one_hot(torch.full((len(x),), self.label), 10).float()

    env = make_env()
    labels = env.source.load("test").labels
    task = make_task(protocols=["head_adaptation"], adaptation={"name": "dann"})
    plain = task.run(env).details["dann"]
    assert plain["source_test_accuracy"] > 50.0  # the default: the scored head, trained on the source
    label = int(labels[0])
    monkeypatch.setattr(DANN, "source_predictor", lambda self, head: Always(label))
    routed = make_task(protocols=["head_adaptation"], adaptation={"name": "dann"}).run(make_env()).details["dann"]
    assert routed["source_test_accuracy"] == pytest.approx(float((labels == label).double().mean()) * 100.0)
    assert routed["accuracy"] == plain["accuracy"]  # the target test split is still scored by the predictor


def test_adapted_head_adaptation_trains_on_the_methods_encodings_of_both_domains():
    method = Routed(channels=2)
    make_task(protocols=["adapted_head_adaptation"], adaptation={"name": "dann"}).run(make_env(method=method))
    # source train and test (A), target test and target train (B): the adapting head sees encodings only
    assert method.domains.count("A") == 2 and method.domains.count("B") == 2


def test_head_adaptation_is_reproducible_and_seeded_per_head():
    def run(seed):
        task = make_task(protocols=["head_adaptation"], adaptation={"name": "dann"}, repeats=2)
        return task.run(make_env(seed=seed)).details["dann"]

    a, b = run(3), run(3)
    assert [h["accuracy"] for h in a["heads"]] == [h["accuracy"] for h in b["heads"]]
    assert [h["seed"] for h in a["heads"]] == [3, 4]
    assert a["heads"][0]["adaptation_log"] == b["heads"][0]["adaptation_log"]


@pytest.mark.parametrize("options, match", [
    ({"protocols": ["head_adaptation"]}, "adapts the head with task.adaptation, which is empty"),
    ({"protocols": ["source_only"], "adaptation": {"name": "dann"}},
     "adaptation names 'dann' but protocols .* have neither"),
    ({"protocols": ["head_adaptation"], "adaptation": {"name": "danm"}}, "danm"),
    ({"protocols": ["head_adaptation"], "adaptation": {"name": "se", "teacher_alpha": 2.0}}, "teacher_alpha"),
])
def test_bad_adaptation_options_are_one_line_recipe_errors(options, match):
    with pytest.raises(RecipeError, match=match) as info:
        build(ClassificationTask.Config, options, "task")
    assert "\n" not in str(info.value)
