"""The core's head-training helper (domadapt.head_training): the caller's random state kept, the finite-loss check
naming the head, the optimisers, precision and the progress bar."""

from __future__ import annotations

import pytest
import torch

from domadapt.errors import TrainingError
from domadapt.head_training import HeadTraining


class Bar:
    def __init__(self, calls):
        self.calls = calls

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.calls.append("closed")

    def advance(self):
        self.calls.append("advance")


def _fit(run: HeadTraining, steps: int = 3) -> torch.nn.Linear:
    head = torch.nn.Linear(4, 2)
    run.optimizer(head.parameters(), "adam", 0.01)
    for epoch in range(steps):
        x = torch.randn(8, 4)
        run.step(torch.nn.functional.cross_entropy(head(x), torch.randint(0, 2, (8,))), epoch + 1)
    return head


def test_the_callers_random_state_is_kept_and_the_head_is_seeded():
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    with HeadTraining("probe head", 3, "cpu", seed=7) as run:
        first = _fit(run).weight.detach().clone()
    assert torch.equal(torch.rand(3), expected)  # as though the head had never trained
    with HeadTraining("probe head", 3, "cpu", seed=7) as run:
        assert torch.equal(_fit(run).weight, first)  # the same seed, the same head
    with HeadTraining("probe head", 3, "cpu", seed=8) as run:
        assert not torch.equal(_fit(run).weight, first)


def test_without_isolation_the_draws_are_the_callers():
    torch.manual_seed(5)
    with HeadTraining("probe head", 1, "cpu", isolate_rng=False):
        torch.rand(1)
    after = torch.rand(3)
    torch.manual_seed(5)
    torch.rand(1)
    assert torch.equal(torch.rand(3), after)


def test_a_loss_that_is_not_finite_names_the_head_the_epoch_and_the_key():
    with HeadTraining("segmentation head (adapted)", 1, "cpu", lr_key="task.lr") as run:
        head = torch.nn.Linear(2, 1)
        run.optimizer(head.parameters(), "sgd", 0.5)
        with pytest.raises(TrainingError) as info:
            run.step(head(torch.ones(1, 2)).sum() * float("nan"), 4)
    assert str(info.value) == "segmentation head (adapted): loss became nan in epoch 4; try a smaller task.lr (now 0.5)"


def test_optimisers_schedule_and_progress():
    calls = []
    with HeadTraining("h", 3, "cpu", progress=lambda title, total: (calls.append((title, total)), Bar(calls))[1],
                      title="h (seed 2)") as run:
        head = torch.nn.Linear(4, 2)
        assert isinstance(run.optimizer(head.parameters(), "sgd", 0.1, momentum=0.5), torch.optim.SGD)
        run.set_lr(0.05)
        assert [g["lr"] for g in run.opt.param_groups] == [0.05]
        adam = run.optimizer(head.parameters(), "adam", 0.01, fused=False)
        assert isinstance(adam, torch.optim.Adam) and not adam.defaults.get("fused")
        assert run.optimizer(head.parameters(), "adam", 0.01).defaults["fused"]  # the fused kernel on CPU
        run.step(head(torch.ones(1, 4)).sum(), 1)
        assert run.layout == torch.contiguous_format and run.scaler.is_enabled() is False
    assert calls == [("h (seed 2)", 3), "advance", "closed"]
